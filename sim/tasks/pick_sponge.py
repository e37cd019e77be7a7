"""Pick Sponge: grasp a deformable sponge and hold it up (one ``pick`` stage, shared with Stack-3).

The sponge is a MuJoCo flex (``<flexcomp type="grid" dim="3" dof="trilinear">``): 36 collision
vertices driven by 8 corner nodes, each node a point mass on three slide joints, held in shape by a
soft strain equality constraint (``<edge equality="strain">``), so it squashes under the pads and
sags when held off-centre. Flex elasticity (``<elasticity>``) would need a different integrator for
the whole scene in MuJoCo 4; the strain constraint is stable at the shared 2 ms step.

``Sponge`` holds the geometry helpers (centre, pose, extents, placement) that Sponge Wiping reuses.
Contact with the flex is reported under the group ``"sponge"`` (see ``Physics.flex_key``).
"""

from __future__ import annotations

import math
from typing import ClassVar

import mujoco
import numpy as np

from sim import geometry
from sim.physics import Physics
from sim.tasks.base import LIFT_CLEARANCE, MIN_GRASP_HEIGHT, Stage, Task

SPONGE_SIZE = (0.08, 0.05, 0.03)  # full extents x (long), y (short, between the jaws), z, metres
SPONGE_COUNT = (4, 3, 3)  # collision vertices per side
SPONGE_MASS = 0.03
# Against the table, the bowl and the tray the sponge's friction rules (its priority outranks theirs);
# against the pads (same priority) the larger friction, the pads' 1.0, and (solmix ~ 0) the pads'
# stiff solref/solimp. So rubber pads pressed on its top can drag it across the table.
SPONGE_FRICTION = "0.5 0.02 0.0005"  # foam on wood, glaze, plastic
SPONGE_PRIORITY = 1
SPONGE_SOLMIX = 1e-4
SPONGE_STRAIN_SOLREF = "0.006 1"  # softness of the shape-keeping constraint: squeezed, 5 cm -> ~4 cm
SPONGE_STRAIN_SOLIMP = "0.9 0.95 0.001"
SPONGE_RGBA = "0.95 0.82 0.2 1"
SPONGE_SPAWN_HALF = 0.12  # the sponge spawns in a 24 x 24 cm square at the table centre
GRIPPER_SPAWN = ((-0.05, -0.05, 0.17), (0.05, 0.05, 0.24))
GRIPPER_SPAWN_YAW = 0.4
LEVEL_SINE = 0.5  # an edge within 30 degrees of level can be closed on from above
HOLD_SECONDS = 0.5  # lifted and grasped this long counts as picked
TRAVEL_HEIGHT = 0.16
CONTROL_HZ = 10.0
SHOOTER_CONSECUTIVE_OK = 8


def sponge_xml(name: str = "sponge", pos: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str:
    """The flexcomp; ``pos`` is the sponge's bottom centre in its spawn pose."""
    sx, sy, sz = SPONGE_SIZE
    cx, cy, cz = SPONGE_COUNT
    spacing = f"{sx / (cx - 1):.5f} {sy / (cy - 1):.5f} {sz / (cz - 1):.5f}"
    return f"""
    <flexcomp name="{name}" type="grid" count="{cx} {cy} {cz}" spacing="{spacing}" pos="{pos[0]} {pos[1]} {pos[2] + sz / 2}"
              radius="0.001" rgba="{SPONGE_RGBA}" dim="3" mass="{SPONGE_MASS}" dof="trilinear">
      <edge equality="strain" solref="{SPONGE_STRAIN_SOLREF}" solimp="{SPONGE_STRAIN_SOLIMP}"/>
      <contact condim="4" friction="{SPONGE_FRICTION}" priority="{SPONGE_PRIORITY}" solmix="{SPONGE_SOLMIX}"
               selfcollide="none"/>
    </flexcomp>"""


def flex_id(model: mujoco.MjModel, name: str) -> int:
    flex = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, name)
    if flex < 0:
        raise ValueError(f"no flex named {name!r}")
    return flex


class Sponge:
    """Reads and places one flexcomp sponge: its 8 corner nodes carry the state."""

    def __init__(self, physics: Physics, name: str = "sponge") -> None:
        m = physics.model
        self.physics = physics
        self.flex = flex_id(m, name)
        self.vert = slice(int(m.flex_vertadr[self.flex]), int(m.flex_vertadr[self.flex] + m.flex_vertnum[self.flex]))
        nodes = sorted((b for b in range(m.nbody) if m.body(b).name.startswith(f"{name}_")), key=lambda b: m.body(b).name)
        if len(nodes) != 8:
            raise ValueError(f"sponge {name!r} should have 8 trilinear nodes, has {len(nodes)}")
        self.nodes = np.array(nodes)  # names sponge_i_j_k sort as i (x), j (y), k (z) corner bits
        self.bits = np.array([[int(c) for c in m.body(b).name.split("_")[-3:]] for b in nodes])
        self.rest = m.body_pos[self.nodes].copy()  # world positions at zero joint offsets
        self.qadr = np.array([int(m.jnt_qposadr[m.body_jntadr[b]]) for b in nodes])
        self.vadr = np.array([int(m.jnt_dofadr[m.body_jntadr[b]]) for b in nodes])
        self.geom_key = physics.flex_key(self.flex)

    def center(self) -> np.ndarray:
        return self.physics.data.xpos[self.nodes].mean(axis=0)

    def bottom(self) -> float:
        return float(self.physics.data.flexvert_xpos[self.vert, 2].min())

    def axes(self) -> np.ndarray:
        """Columns: the sponge's edge vectors along its local x, y, z (their lengths are its extents)."""
        x = self.physics.data.xpos[self.nodes]
        return np.stack([x[self.bits[:, i] == 1].mean(0) - x[self.bits[:, i] == 0].mean(0) for i in range(3)], axis=1)

    def quat(self) -> np.ndarray:
        a = self.axes()
        x = a[:, 0] / np.linalg.norm(a[:, 0])
        y = a[:, 1] - x * (x @ a[:, 1])
        y /= np.linalg.norm(y)
        mat = np.stack([x, y, np.cross(x, y)], axis=1)
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, mat.reshape(-1))
        return q

    def place(self, center_xy: np.ndarray, yaw: float, lift: float = 0.0) -> None:
        """Rest the sponge undeformed at ``center_xy`` turned by ``yaw`` (building states; ``forward`` after)."""
        d = self.physics.data
        local = self.rest - self.rest.mean(axis=0)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        target = local @ rot.T + np.array([center_xy[0], center_xy[1], SPONGE_SIZE[2] / 2 + lift])
        for i in range(3):
            d.qpos[self.qadr + i] = target[:, i] - self.rest[:, i]
            d.qvel[self.vadr + i] = 0.0


class PickSponge(Task):
    name: ClassVar[str] = "pick_sponge"
    instruction: ClassVar[str] = "pick up the sponge"
    time_limit_s: ClassVar[float] = 20.0
    control_hz: ClassVar[float] = CONTROL_HZ
    shooter_consecutive_ok: ClassVar[int] = SHOOTER_CONSECUTIVE_OK
    stages: ClassVar[tuple[Stage, ...]] = (Stage("pick_sponge", "pick", "pick up the sponge", "sponge"),)
    objects_names: ClassVar[tuple[str, ...]] = (
        "sponge_x", "sponge_y", "sponge_z", "sponge_qw", "sponge_qx", "sponge_qy", "sponge_qz",
        "sponge_sin2yaw", "sponge_cos2yaw", "sponge_length", "sponge_width", "sponge_height",
    )
    graspable: ClassVar[tuple[str, ...]] = ("sponge",)
    # the pick expert may drag it clear of an obstacle (the pads grip it better than the table does)
    slide_targets: ClassVar[tuple[str, ...]] = ("sponge",)

    def mjcf(self) -> tuple[str, str]:
        return "", sponge_xml()

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        return {"sponge": frozenset({physics.flex_key(flex_id(physics.model, "sponge"))})}

    def bind(self, physics: Physics) -> None:
        super().bind(physics)
        self.sponge = Sponge(physics)

    def initialize(self, rng: np.random.Generator) -> None:
        self.sponge.place(rng.uniform(-SPONGE_SPAWN_HALF, SPONGE_SPAWN_HALF, size=2), rng.uniform(-np.pi, np.pi))
        self.spawn_gripper(rng)

    def spawn_gripper(self, rng: np.random.Generator) -> None:
        """Gripper above the table centre, open, at a random small yaw (as Stack-3's)."""
        p = self.physics
        low, high = GRIPPER_SPAWN
        p.set_gripper_pose(rng.uniform(low, high), geometry.yaw_quat(rng.uniform(-GRIPPER_SPAWN_YAW, GRIPPER_SPAWN_YAW)),
                           rng.uniform(0.06, 0.08))

    def objects_state(self) -> np.ndarray:
        """Laid out as a Stack-3 cube's: centre, wxyz quaternion, sin/cos of the yaw times its symmetry
        (2: the sponge looks the same every half turn); then the current extents (how squashed it is)."""
        axes = self.sponge.axes()
        yaw2 = 2.0 * float(np.arctan2(axes[1, 0], axes[0, 0]))
        extents = np.linalg.norm(axes, axis=0)
        return np.concatenate([self.sponge.center(), self.sponge.quat(), [np.sin(yaw2), np.cos(yaw2)],
                               extents]).astype(np.float32)

    # ------------------------------------------------------------ predicates
    def lifted_in_hand(self, name: str = "sponge") -> bool:
        """Grasped by both pads with the sponge's lowest vertex ``LIFT_CLEARANCE`` above the table."""
        return self.sponge.bottom() > LIFT_CLEARANCE and self.physics.is_grasped(self.group[name])

    def picked(self, name: str) -> bool:
        """Lifted in hand for ``HOLD_SECONDS`` of sim time without a break.

        The start of the current hold lives in the tracker; the check is idempotent at a given state,
        so experts may call it as often as they like.
        """
        tr, now = self.tracker, float(self.physics.data.time)
        if not self.lifted_in_hand(name):
            tr["hold_since"] = None
            return False
        if tr.get("hold_since") is None:
            tr["hold_since"] = now
        return now - tr["hold_since"] >= HOLD_SECONDS - 1e-9

    def stage_predicates(self) -> list[bool]:
        return [self.picked("sponge")]

    # ------------------------------------------------------------ expert geometry
    def object_position(self, name: str) -> np.ndarray:
        if name == "sponge":
            return self.sponge.center()
        return super().object_position(name)

    def object_quat(self, name: str) -> np.ndarray:
        return self.sponge.quat() if name == "sponge" else super().object_quat(name)

    def object_half_height(self, name: str) -> float:
        """Half the sponge's current vertical extent (it may lie flat, on its side or on its end)."""
        z = self.physics.data.flexvert_xpos[self.sponge.vert, 2]
        return float(z.max() - z.min()) / 2

    def grasp_height(self, name: str) -> float:
        """The sponge's centre, with the pad tips kept clear of whatever it rests on (table, bowl)."""
        return max(float(self.sponge.center()[2]) - 0.003, self.sponge.bottom() + MIN_GRASP_HEIGHT)

    def _jaw_axis(self) -> tuple[np.ndarray, float]:
        """(edge vector, length) the jaws close along: the shortest of the sponge's edges lying level.

        Flat on the table that is its width; stood on its end or side, its thickness or width.
        """
        axes = self.sponge.axes()
        lengths = np.linalg.norm(axes, axis=0)
        level = np.abs(axes[2]) / np.maximum(lengths, 1e-9) < LEVEL_SINE
        candidates = np.flatnonzero(level) if level.any() else np.arange(3)
        i = int(candidates[np.argmin(lengths[candidates])])
        return axes[:, i], float(lengths[i])

    def grasp_width(self, name: str) -> float:
        return self._jaw_axis()[1]

    def object_yaw(self, name: str) -> float:
        if name != "sponge":
            return super().object_yaw(name)
        x = self.sponge.axes()[:, 0]
        return float(np.arctan2(x[1], x[0]))

    def yaw_period(self, name: str) -> float:
        return np.pi

    def grasp_yaw(self, name: str, current_yaw: float) -> float:
        # the jaws (gripper x) close along the jaw axis
        axis = self._jaw_axis()[0]
        return geometry.nearest_equivalent(float(np.arctan2(axis[1], axis[0])), current_yaw, np.pi)

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        raise ValueError(f"{self.name} has no place stage")

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    # ------------------------------------------------------------ failures
    def reset_task_tracker(self) -> None:
        self.tracker["hold_since"] = None
