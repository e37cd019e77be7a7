"""The one place that defines what an action and an observation are.

Action (UMI handheld-gripper action space): a 7-D float32 vector

    [x, y, z, rx, ry, rz, width]

* ``x, y, z`` -- absolute end-effector (EE) position target in the world frame, metres. The world
  origin is the centre of the table top; +z is up, the front camera looks along -x.
* ``rx, ry, rz`` -- absolute EE orientation target as a rotation vector (axis * angle, radians) in the
  world frame. The zero rotation vector is the canonical top-down pose: fingers pointing straight down
  (-z), jaws closing along world x. A top-down grasp rotated by yaw ``psi`` is ``[0, 0, psi]``.
* ``width`` -- commanded opening between the finger pads, metres (0 = closed).

The EE frame sits between the finger tips (the "tool centre point"). Targets are tracked by a
position controller that moves the gripper toward them at bounded speed (``MAX_LINEAR_SPEED``,
``MAX_ANGULAR_SPEED``) within one control period, so a far target is approached over several steps.

Observation (see ``sim.env.Env``)::

    {"cameras": {"front": uint8[H, W, 3], "wrist": uint8[H, W, 3]},   # {} when rendering is off
     "state":   {"proprio": float32[PROPRIO_DIM], "objects": float32[task.objects_dim]}}

``proprio`` is laid out as ``PROPRIO_NAMES``.
"""

from __future__ import annotations

import numpy as np

ACTION_NAMES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz", "width")
ACTION_DIM = len(ACTION_NAMES)

# Reachable workspace above the 0.8 x 0.8 m table; z is measured from the table top.
WORKSPACE_LOW = np.array([-0.35, -0.35, 0.0], dtype=np.float32)
WORKSPACE_HIGH = np.array([0.35, 0.35, 0.5], dtype=np.float32)
MAX_ROTVEC_ANGLE = float(np.pi)  # per component; a rotation vector's norm above pi is redundant
MAX_WIDTH = 0.08  # finger pads fully open, metres

ACTION_LOW = np.concatenate([WORKSPACE_LOW, np.full(3, -MAX_ROTVEC_ANGLE), [0.0]]).astype(np.float32)
ACTION_HIGH = np.concatenate([WORKSPACE_HIGH, np.full(3, MAX_ROTVEC_ANGLE), [MAX_WIDTH]]).astype(np.float32)

# A float32 round-trip must not turn an in-range float64 bound into an out-of-range one.
_LOW_TOL = ACTION_LOW.astype(np.float64) - 1e-6
_HIGH_TOL = ACTION_HIGH.astype(np.float64) + 1e-6

MAX_LINEAR_SPEED = 0.6  # m/s the EE target may move; keeps a 10 Hz absolute target from teleporting
MAX_ANGULAR_SPEED = 4.0  # rad/s

PROPRIO_NAMES: tuple[str, ...] = (
    "ee_x", "ee_y", "ee_z", "ee_rx", "ee_ry", "ee_rz", "width", "left_finger_contact", "right_finger_contact",
)
PROPRIO_DIM = len(PROPRIO_NAMES)

CAMERA_NAMES: tuple[str, ...] = ("front", "wrist")
DEFAULT_RESOLUTION = 96
DEFAULT_CONTROL_HZ = 10.0
PHYSICS_TIMESTEP = 0.002  # 500 Hz
MIN_CONTROL_HZ, MAX_CONTROL_HZ = 10.0, 20.0


def validate_action(action: object) -> np.ndarray:
    """Return ``action`` as a float32 (7,) array, or raise ``ValueError`` naming what is wrong.

    Rejects: anything not convertible to a float array, a wrong shape, NaN/inf entries, and entries
    outside ``[ACTION_LOW, ACTION_HIGH]`` (no silent clipping: a policy emitting out-of-range actions
    has a bug the caller should see).
    """
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"action must be numeric, got {type(action).__name__}: {err}") from None
    # fast path (every step of every rollout): one combined check, errors explained below
    if array.shape == (ACTION_DIM,) and bool(((array >= _LOW_TOL) & (array <= _HIGH_TOL)).all()):
        return np.clip(array, ACTION_LOW, ACTION_HIGH).astype(np.float32)
    if array.shape != (ACTION_DIM,):
        raise ValueError(f"action must have shape ({ACTION_DIM},) {list(ACTION_NAMES)}, got shape {array.shape}")
    bad = ~np.isfinite(array)
    if bad.any():
        names = [ACTION_NAMES[i] for i in np.flatnonzero(bad)]
        raise ValueError(f"action has non-finite entries (NaN/inf) in {names}: {array.tolist()}")
    out = (array < _LOW_TOL) | (array > _HIGH_TOL)
    if out.any():
        parts = [
            f"{ACTION_NAMES[i]}={array[i]:.4g} not in [{ACTION_LOW[i]:.4g}, {ACTION_HIGH[i]:.4g}]"
            for i in np.flatnonzero(out)
        ]
        raise ValueError("action out of range: " + "; ".join(parts))
    return np.clip(array, ACTION_LOW, ACTION_HIGH).astype(np.float32)
