"""Sweeping: take the hand broom off its wall hook, sweep six blocks into the zone, hang it back.

Eight stages, one progress unit each: ``pick_broom`` (primitive ``pick``, Stack-3's), six
``sweep_block_k`` (primitive ``sweep``: one more block into the zone) and ``hang_broom`` (primitive
``hang``).

The broom is one rigid body: a bristle bed under a wide wooden stock, and a square grip handle
raised on a post above the stock, running along the broom's x axis (the sweep direction; the
bristles' front face looks along +x). Its frame's origin is the middle of the grip, right above the
bed's centre, so a top-down grasp there (jaws closing across the handle, along the broom's y)
carries it level, and the gripper's pads stay above the blocks while the bristles push them. The
blocks move by contact only: nothing but the broom (or a clumsy gripper) moves them.

The wall hook is a board at the back of the table with two upturned prongs: the broom hangs on them
by the ends of its stock, head toward the board, the bristles between the prongs. The hook and the
zone (a marked rectangle at the front of the table) are mocap bodies, so their random poses travel
in snapshots. Episodes start with the broom on its hook.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sim import geometry
from sim.physics import WORLD_GROUP, Physics
from sim.scene import free_box_xml
from sim.tasks.base import LIFT_CLEARANCE, MIN_GRASP_HEIGHT, MISSED_GRASP_WIDTH, Stage, Task, failure_event

# --- the broom, in its own frame (origin: middle of the grip; x: sweep direction; z: up)
BRISTLE_HALF = (0.025, 0.035, 0.014)  # the bed that pushes the blocks: 5 x 7 cm, 2.8 cm tall
STOCK_HALF = (0.028, 0.065, 0.008)  # wider than the bed: its ends rest on the hook's prongs
POST_HALF = (0.007, 0.005, 0.009)  # narrower than the handle, so closing pads never reach it
HANDLE_HALF = (0.05, 0.009, 0.009)  # square section: graspable whichever side is up
HANDLE_CENTER_X = -0.03  # the grip runs 8 cm back from the head, 2 cm forward over it
HANDLE_Z = 0.0
# Pad-on-handle contacts are reported (not enforced) this far out, so a pad pressed flush on the
# handle does not flicker out of the contact list for a step while the broom swings round.
HANDLE_MARGIN = 0.001
POST_Z = HANDLE_Z - HANDLE_HALF[2] - POST_HALF[2]
STOCK_Z = POST_Z - POST_HALF[2] - STOCK_HALF[2]
BRISTLE_Z = STOCK_Z - STOCK_HALF[2] - BRISTLE_HALF[2]
GRIP_HEIGHT = -(BRISTLE_Z - BRISTLE_HALF[2])  # grip above the bristles' bottom: 7.1 cm
STOCK_BOTTOM_Z = STOCK_Z - STOCK_HALF[2]  # below the grip, the stock's underside (on the prongs)
BROOM_MASSES = {"bristles": 0.05, "stock": 0.035, "post": 0.004, "handle": 0.01}  # kg: a low, heavy head
BRISTLE_FRICTION = "0.5 0.005 0.0001"
BROOM_PRIORITY = 1  # the broom's and the blocks' friction rule over the table's default 1.0
# --- the blocks
N_BLOCKS = 6
BLOCK_HALF = 0.012
BLOCK_MASS = 0.012
BLOCK_FRICTION = "0.4 0.005 0.0001"  # low enough that a block pushed at its middle slides, never tips
BLOCK_RGBA = ("0.85 0.2 0.15 1", "0.95 0.6 0.1 1", "0.9 0.85 0.15 1", "0.25 0.65 0.3 1", "0.2 0.4 0.85 1",
              "0.6 0.3 0.75 1")
BLOCK_SPAWN = ((-0.12, -0.2), (0.05, 0.2))  # xy box, in the middle of the table
MIN_BLOCK_SEPARATION = 0.055
BLOCK_REST_Z = BLOCK_HALF + 0.006  # a block's centre below this rests on the table (not on a block)
# --- the zone (front of the table, toward the camera)
ZONE_HALF = (0.075, 0.11)
ZONE_SPAWN = ((0.19, -0.08), (0.22, 0.08))
# --- the wall hook (back of the table); prongs run along the hook's +x from the board's face
BOARD_HALF = (0.01, 0.11, 0.11)
PRONG_Y = 0.05  # |y| of the two prongs: under the stock's ends, outside the bristles
PRONG_RADIUS = 0.005
PRONG_LENGTH = 0.09
PRONG_Z = 0.14  # prong axis height: a broom at hover height over the blocks passes under
TIP_HEIGHT = 0.016  # upturned tips: the stock cannot slide off the prongs' ends
# Stiff prong contacts (their priority outranks the broom's): with the default soft ones a broom
# dropped a few centimetres onto the thin prongs sinks past their axes and falls through.
PRONG_CONTACT = 'priority="2" solref="0.004 1" solimp="0.95 0.99 0.001"'
CRADLE_X = PRONG_LENGTH / 2  # where the stock's centre hangs, in front of the board's face
HOOK_SPAWN = ((-0.335, -0.12), (-0.325, 0.12))  # the board's face
HANG_YAW = math.pi  # hung, the broom's head faces the board (its x axis along the hook's -x)
HANG_MIN_BOTTOM = 0.05  # hung: the broom's lowest point at least this high (it is off the table)
# --- gripper and motion
GRIPPER_SPAWN = ((-0.05, -0.05, 0.17), (0.05, 0.05, 0.24))
GRIPPER_SPAWN_YAW = 0.4
TRAVEL_HEIGHT = 0.26  # TCP height that carries the broom's bristles over the prongs' tips
HELD_WIDTH_SLACK = 0.008  # fingers this much wider than the handle and touching it still hold it
CONTROL_HZ = 10.0
SHOOTER_CONSECUTIVE_OK = 8
ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth")

_ASSETS_XML = """
    <material name="bristles" rgba="0.55 0.38 0.2 1"/>
    <material name="broom_wood" rgba="0.78 0.55 0.3 1"/>
    <material name="broom_grip" rgba="0.2 0.45 0.3 1"/>
    <material name="hook_board" rgba="0.85 0.85 0.82 1"/>
    <material name="hook_metal" rgba="0.6 0.6 0.65 1" specular="0.8"/>
"""

_CONTACT_XML = """
  <contact>
    <!-- the hook's board stands on the table and never moves -->
    <exclude body1="world" body2="hook"/>
  </contact>
"""


def _box(name: str, half: tuple[float, float, float], pos: tuple[float, float, float], extra: str) -> str:
    size = " ".join(f"{v:.4f}" for v in half)
    xyz = " ".join(f"{v:.4f}" for v in pos)
    return f'<geom name="{name}" type="box" size="{size}" pos="{xyz}" {extra}/>'


def _broom_xml() -> str:
    m, prio = BROOM_MASSES, f'priority="{BROOM_PRIORITY}"'
    return f"""
    <body name="broom" pos="0 0 {GRIP_HEIGHT}">
      <freejoint name="broom"/>
      {_box("broom_bristles", BRISTLE_HALF, (0, 0, BRISTLE_Z),
            f'mass="{m["bristles"]}" material="bristles" friction="{BRISTLE_FRICTION}" {prio}')}
      {_box("broom_stock", STOCK_HALF, (0, 0, STOCK_Z), f'mass="{m["stock"]}" material="broom_wood" {prio}')}
      {_box("broom_post", POST_HALF, (0, 0, POST_Z), f'mass="{m["post"]}" material="broom_wood" {prio}')}
      {_box("broom_handle", HANDLE_HALF, (HANDLE_CENTER_X, 0, HANDLE_Z),
            f'mass="{m["handle"]}" material="broom_grip" friction="1 0.02 0.001" margin="{HANDLE_MARGIN}" '
            f'gap="{HANDLE_MARGIN}"')}
    </body>"""


def _block_xml(i: int) -> str:
    return free_box_xml(f"block{i}", BLOCK_HALF, BLOCK_MASS,
                        f'rgba="{BLOCK_RGBA[i]}" friction="{BLOCK_FRICTION}" priority="{BROOM_PRIORITY}" condim="4"',
                        pos=(0.0, 0.05 * i, BLOCK_HALF))


def _hook_xml() -> str:
    bx, _, bz = BOARD_HALF
    prongs = []
    for side, y in (("left", PRONG_Y), ("right", -PRONG_Y)):
        prongs.append(
            f'<geom name="prong_{side}" type="capsule" fromto="0 {y} {PRONG_Z} {PRONG_LENGTH} {y} {PRONG_Z}" '
            f'size="{PRONG_RADIUS}" material="hook_metal" {PRONG_CONTACT}/>'
            f'<geom name="tip_{side}" type="capsule" fromto="{PRONG_LENGTH} {y} {PRONG_Z} {PRONG_LENGTH} {y} '
            f'{PRONG_Z + TIP_HEIGHT}" size="{PRONG_RADIUS}" material="hook_metal" {PRONG_CONTACT}/>')
    return f"""
    <body name="hook" pos="-0.3 0 0" mocap="true">
      {_box("hook_board", BOARD_HALF, (-bx, 0, bz), 'material="hook_board"')}
      {"".join(prongs)}
    </body>"""


def _zone_xml() -> str:
    hx, hy = ZONE_HALF
    # visual only: a painted rectangle, nothing collides with it
    return f"""
    <body name="zone" pos="0.2 0 0" mocap="true">
      <geom name="zone" type="box" size="{hx} {hy} 0.0004" pos="0 0 0.0004" rgba="0.35 0.6 0.95 0.55"
            contype="0" conaffinity="0"/>
    </body>"""


class Sweeping(Task):
    name: ClassVar[str] = "sweeping"
    instruction: ClassVar[str] = (
        "take the broom off its hook, sweep the six blocks into the blue zone, then hang the broom back on its hook")
    time_limit_s: ClassVar[float] = 90.0
    control_hz: ClassVar[float] = CONTROL_HZ
    shooter_consecutive_ok: ClassVar[int] = SHOOTER_CONSECUTIVE_OK
    stages: ClassVar[tuple[Stage, ...]] = (
        Stage("pick_broom", "pick", "pick up the broom", "broom"),
        *(Stage(f"sweep_block_{k + 1}", "sweep", f"sweep a {ORDINALS[k]} block into the blue zone with the broom",
                "broom", "zone") for k in range(N_BLOCKS)),
        Stage("hang_broom", "hang", "hang the broom back on its hook", "broom", "hook"),
    )
    objects_names: ClassVar[tuple[str, ...]] = (
        "broom_x", "broom_y", "broom_z", "broom_qw", "broom_qx", "broom_qy", "broom_qz", "broom_sinyaw", "broom_cosyaw",
        *(f"block{i}_{f}" for i in range(N_BLOCKS) for f in ("x", "y", "z")),
        "zone_x", "zone_y", "hook_x", "hook_y",
    )
    graspable: ClassVar[tuple[str, ...]] = ("broom",)
    blocks: ClassVar[tuple[str, ...]] = tuple(f"block{i}" for i in range(N_BLOCKS))

    def mjcf(self) -> tuple[str, str]:
        return _ASSETS_XML, _hook_xml() + _zone_xml() + _broom_xml() + "".join(_block_xml(i) for i in range(N_BLOCKS))

    def extra_mjcf(self) -> str:
        return _CONTACT_XML

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        groups = {"broom": physics.body_geoms(physics.body_id("broom")),
                  "hook": physics.body_geoms(physics.body_id("hook"))}
        groups.update({b: physics.body_geoms(physics.body_id(b)) for b in self.blocks})
        return groups

    def bind(self, physics: Physics) -> None:
        super().bind(physics)
        m = physics.model
        self._zone_mocap = int(m.body_mocapid[m.body("zone").id])
        self._hook_mocap = int(m.body_mocapid[m.body("hook").id])
        self._broom_geoms = np.array([m.geom(f"broom_{g}").id for g in ("bristles", "stock", "post", "handle")])
        self._broom_halves = np.array([BRISTLE_HALF, STOCK_HALF, POST_HALF, HANDLE_HALF])
        self._block_bodies = np.array([m.body(b).id for b in self.blocks])
        self._block_groups = [self.group[b] for b in self.blocks]

    # ------------------------------------------------------------ resets
    def initialize(self, rng: np.random.Generator) -> None:
        p, d = self.physics, self.physics.data
        d.mocap_pos[self._zone_mocap, :2] = rng.uniform(*ZONE_SPAWN)
        d.mocap_pos[self._hook_mocap, :2] = rng.uniform(*HOOK_SPAWN)
        positions: list[np.ndarray] = []
        while len(positions) < N_BLOCKS:
            xy = rng.uniform(*BLOCK_SPAWN)
            if all(np.linalg.norm(xy - q) >= MIN_BLOCK_SEPARATION for q in positions):
                positions.append(xy)
        for block, xy in zip(self.blocks, positions, strict=True):
            p.set_free_body_pose(block, np.array([xy[0], xy[1], BLOCK_HALF]), geometry.yaw_quat(rng.uniform(-np.pi, np.pi)))
        self.hang_broom(offset=rng.uniform(-0.004, 0.004, size=2), yaw_error=rng.uniform(-0.03, 0.03))
        low, high = GRIPPER_SPAWN
        yaw = rng.uniform(-GRIPPER_SPAWN_YAW, GRIPPER_SPAWN_YAW)
        p.set_gripper_pose(rng.uniform(low, high), geometry.yaw_quat(yaw), rng.uniform(0.06, 0.08))

    def hang_broom(self, offset: tuple[float, float] = (0.0, 0.0), yaw_error: float = 0.0) -> None:
        """Rest the broom on the hook's prongs (building states by hand); call ``physics.forward`` after."""
        pos = self.cradle_position() + np.array([offset[0], offset[1], -STOCK_BOTTOM_Z])
        self.physics.set_free_body_pose("broom", pos, geometry.yaw_quat(HANG_YAW + yaw_error))

    def place_broom(self, xy: np.ndarray, yaw: float) -> None:
        """Stand the broom on its bristles on the table (building states); ``physics.forward`` after."""
        self.physics.set_free_body_pose("broom", np.array([xy[0], xy[1], GRIP_HEIGHT]), geometry.yaw_quat(yaw))

    def objects_state(self) -> np.ndarray:
        d = self.physics.data
        broom = self.body("broom")
        yaw = self.object_yaw("broom")
        return np.concatenate([
            d.xpos[broom], d.xquat[broom], [math.sin(yaw), math.cos(yaw)], d.xpos[self._block_bodies].ravel(),
            d.mocap_pos[self._zone_mocap, :2], d.mocap_pos[self._hook_mocap, :2],
        ]).astype(np.float32)

    # ------------------------------------------------------------ geometry
    def zone_center(self) -> np.ndarray:
        return self.physics.data.mocap_pos[self._zone_mocap, :2].copy()

    def hook_position(self) -> np.ndarray:
        """The board's face at table height (the hook's frame origin)."""
        return self.physics.data.mocap_pos[self._hook_mocap].copy()

    def cradle_position(self) -> np.ndarray:
        """Where the middle of the stock's underside rests when hung: on the prongs, between board and tips."""
        return self.hook_position() + np.array([CRADLE_X, 0.0, PRONG_Z + PRONG_RADIUS])

    def block_positions(self) -> np.ndarray:
        return self.physics.data.xpos[self._block_bodies]

    def in_zone(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Per point of ``xy`` (n, 2): inside the zone shrunk by ``margin`` on every side."""
        rel = np.abs(np.asarray(xy)[..., :2] - self.zone_center())
        return (rel[..., 0] <= ZONE_HALF[0] - margin) & (rel[..., 1] <= ZONE_HALF[1] - margin)

    def blocks_in_zone(self) -> np.ndarray:
        """bool[N_BLOCKS]: the block's centre over the zone, resting on the table."""
        pos = self.block_positions()
        return self.in_zone(pos) & (pos[:, 2] < BLOCK_REST_Z) & (pos[:, 2] > 0.0)

    def broom_bottom(self) -> float:
        """Height of the broom's lowest point, whatever its pose (lowest corner of its boxes)."""
        d = self.physics.data
        mats = d.geom_xmat[self._broom_geoms].reshape(-1, 3, 3)
        reach = np.einsum("gj,gj->g", np.abs(mats[:, 2, :]), self._broom_halves)
        return float(np.min(d.geom_xpos[self._broom_geoms, 2] - reach))

    def bristle_bottom_center(self) -> np.ndarray:
        """Middle of the bristles' underside, world frame."""
        mat = geometry.quat_to_mat(self.object_quat("broom"))
        return self.object_position("broom") + mat @ np.array([0.0, 0.0, BRISTLE_Z - BRISTLE_HALF[2]])

    def broom_yaw(self) -> float:
        """Yaw of the broom's sweep direction (its x axis projected on the table)."""
        x = geometry.quat_to_mat(self.object_quat("broom"))[:, 0]
        return float(math.atan2(x[1], x[0]))

    # ------------------------------------------------------------ predicates
    def broom_held(self) -> bool:
        """Both pads on the broom, or the fingers still closed round the handle and touching it."""
        p = self.physics
        if p.is_grasped(self.group["broom"]):
            return True
        width = p.width()
        closed_round = MISSED_GRASP_WIDTH < width < 2 * HANDLE_HALF[1] + HELD_WIDTH_SLACK
        return closed_round and p.gripper_touching(self.group["broom"])

    def picked(self, name: str) -> bool:
        """The broom grasped by both pads, lifted clear of the table and touching nothing else."""
        p = self.physics
        group = self.group["broom"]
        return p.is_grasped(group) and self.broom_bottom() > LIFT_CLEARANCE and not p.supported(group)

    def broom_hung(self) -> bool:
        """On the hook: touching it and nothing else (not the table, a block or the gripper), off the table."""
        p, broom = self.physics, self.group["broom"]
        if not p.touching(broom, self.group["hook"]) or p.gripper_touching(broom):
            return False
        if p.touching(broom, WORLD_GROUP) or any(p.touching(broom, g) for g in self._block_groups):
            return False
        return self.broom_bottom() > HANG_MIN_BOTTOM

    def blocks_needed(self, stage: Stage) -> int:
        """How many blocks must be in the zone for ``stage`` (a sweep stage) to be achieved."""
        return self.stages.index(stage)

    def stage_predicates(self) -> list[bool]:
        # "picked up" holds from a lift until the broom leaves the hand (a sweep lowers it to the table)
        held = self.broom_held()
        if self.picked("broom"):
            self.tracker["lifted"] = True
        elif not held:
            self.tracker["lifted"] = False
        in_zone = self.blocks_in_zone()
        count = int(in_zone.sum())
        hung = self.broom_hung()
        self._now = {"in_zone": in_zone.tolist(), "hung": hung}  # reused by task_failures
        # a block in the zone implies the broom was picked up: predicates stay cumulative
        return [bool(self.tracker["lifted"]) or count >= 1, *(count >= k for k in range(1, N_BLOCKS + 1)),
                count == N_BLOCKS and hung]

    # ------------------------------------------------------------ expert geometry
    def object_half_height(self, name: str) -> float:
        return HANDLE_HALF[2]  # the grip's: the pick expert hovers over and lifts from it

    def grasp_width(self, name: str) -> float:
        return 2 * HANDLE_HALF[1]

    def grasp_height(self, name: str) -> float:
        return max(float(self.object_position(name)[2]) - 0.003, MIN_GRASP_HEIGHT)

    def object_yaw(self, name: str) -> float:
        return self.broom_yaw()

    def yaw_period(self, name: str) -> float:
        return np.pi

    def grasp_yaw(self, name: str, current_yaw: float) -> float:
        # the jaws (gripper x) close across the handle, along the broom's y
        return geometry.nearest_equivalent(self.broom_yaw() + np.pi / 2, current_yaw, np.pi)

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        raise ValueError(f"{self.name} has no place stage")

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    # ------------------------------------------------------------ failures
    def reset_task_tracker(self) -> None:
        self.tracker.update({"lifted": False, "in_zone": [False] * N_BLOCKS, "hung": self.broom_hung(),
                             "blocks_off": [False] * N_BLOCKS})

    def task_failures(self, step: int) -> list[dict[str, Any]]:
        p, tr, t = self.physics, self.tracker, self.physics.data.time
        events = []
        pos = self.block_positions()
        for i, block in enumerate(self.blocks):
            if pos[i, 2] < -0.05 and not tr["blocks_off"][i]:
                tr["blocks_off"][i] = True
                events.append(failure_event("object_dropped", step, t, f"{block} was knocked off the table"))
            if tr["in_zone"][i] and not self._now["in_zone"][i] and pos[i, 2] < BLOCK_REST_Z:
                events.append(failure_event("knocked_over", step, t, f"{block} was pushed back out of the zone"))
        tr["in_zone"] = self._now["in_zone"]
        broom = self.group["broom"]
        # a broom the gripper is taking off the hook is not falling off it
        if tr["hung"] and not p.touching(broom, self.group["hook"]) and not p.gripper_touching(broom):
            events.append(failure_event("knocked_over", step, t, "the broom fell off its hook"))
        tr["hung"] = self._now["hung"]
        return events
