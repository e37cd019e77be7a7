"""skillshot simulator: MuJoCo floating-gripper tasks, scripted experts, a Gymnasium env (no bus code).

Headless offscreen rendering needs an EGL context; it must be chosen before MuJoCo is imported.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
