"""skillshot simulator: MuJoCo floating-gripper tasks, scripted experts, a Gymnasium env (no bus code).

    from sim.env import Env
    env = Env("stack3")                      # or "drawer"; cameras=() for state-only rollouts
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.hold_action())
    env.privileged_state()                   # ground truth: stage predicates, progress, failure events

Headless offscreen rendering needs an EGL context, and MuJoCo picks its GL backend when it is first
imported: import ``sim`` (or set ``MUJOCO_GL=egl``) before importing ``mujoco`` yourself.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
