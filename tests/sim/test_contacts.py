"""Contacts that must stay physical: a pad pressing the tape roll onto the table, and the roll rolling on it."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.env import Env
from sim.spec import MAX_WIDTH
from sim.tasks.drawer import TAPE_RADIUS


def _drive(env, target: np.ndarray, width: float, steps: int, watch) -> None:
    action = env.hold_action()
    action[:3], action[3:6], action[6] = target, 0.0, width
    for _ in range(steps):
        env.step(action)
        watch()


def test_a_pad_pressing_the_tape_on_the_table_neither_sinks_nor_flings_it():
    # One open pad comes down on the roll's rim and the jaws close: before the table got the pads'
    # stiffness, a press like this sank the 50 g roll 2 cm into the table, and one from a perturbed start shot
    # it off at ~3 m/s when the pads closed.
    env = Env("drawer", cameras=())
    env.reset(seed=0)
    p, task = env.physics, env.task
    tape_body, table = p.body_id("tape"), p.model.geom("table").id
    tape_geoms = set(p.body_geoms(tape_body))
    start = task.object_position("tape").copy()
    worst = {"sink": 0.0, "speed": 0.0, "pad_touched": False}

    def watch() -> None:
        for c in p.data.contact[:p.data.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if pair & tape_geoms and table in pair:
                worst["sink"] = max(worst["sink"], -float(c.dist))
        if task.object_position("tape")[2] > 0.0:  # on the table (a roll that rolls off then just falls)
            worst["speed"] = max(worst["speed"], float(np.linalg.norm(p.data.cvel[tape_body][3:])))
        worst["pad_touched"] |= any(p.pad_contacts(task.group["tape"]))

    pad_over_tape = start - np.array([MAX_WIDTH / 2 + 0.006, 0.0, 0.0])  # the +x pad's centre over the roll
    _drive(env, pad_over_tape + [0.0, 0.0, 0.1], MAX_WIDTH, 30, watch)
    _drive(env, pad_over_tape + [0.0, 0.0, 0.0], MAX_WIDTH, 30, watch)
    _drive(env, pad_over_tape + [0.0, 0.0, 0.0], 0.0, 20, watch)
    assert worst["pad_touched"], "the scenario no longer presses a pad on the roll"
    assert worst["sink"] < 0.003, f"the roll sank {worst['sink'] * 1000:.1f} mm into the table"
    assert worst["speed"] < 2.5, f"the roll was flung at {worst['speed']:.2f} m/s"


def test_a_tipped_tape_roll_rolls_to_a_stop_on_the_table():
    env = Env("drawer", cameras=())
    env.reset(seed=0)
    p = env.physics
    on_side = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])  # its axis along world x
    p.set_free_body_pose("tape", np.array([0.2, -0.1, TAPE_RADIUS + 0.0005]), on_side)
    dof = p.model.jnt_dofadr[p.model.joint("tape").id]
    speed = 0.3
    p.data.qvel[dof:dof + 6] = (0.0, speed, 0.0, 0.0, 0.0, -speed / TAPE_RADIUS)  # rolling along +y
    mujoco.mj_forward(p.model, p.data)
    start = env.task.object_position("tape").copy()
    for _ in range(2000):  # 4 s
        mujoco.mj_step(p.model, p.data)
    travelled = env.task.object_position("tape") - start
    assert abs(travelled[2]) < 0.005, "the roll left the table"
    assert 0.05 < travelled[1] < 0.3
    assert np.linalg.norm(p.data.cvel[p.body_id("tape")][3:]) < 0.01, "still rolling after 4 s"
