"""Drawer: open the drawer, place the roll of tape inside, close it (paper §5; three primitives).

The cabinet stands at the back of the table (+y) with its drawer opening toward -y; the drawer has
a bar handle the gripper grasps from above with its jaws closing along y. The tape is a short
cylinder lying flat on the table to one side of the drawer.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sim import geometry
from sim.physics import Physics
from sim.tasks.base import Stage, Task, failure_event

CABINET_POS = (0.0, 0.13)  # centre of the cabinet footprint
CABINET_HALF = (0.09, 0.07, 0.05)
DRAWER_CLOSED_CENTER_Y = 0.12  # drawer interior centre (y) when closed
DRAWER_INNER_HALF = (0.07, 0.06)  # interior half extents (x, y)
DRAWER_FLOOR_TOP = 0.018
DRAWER_WALL_TOP = 0.075
DRAWER_TRAVEL = 0.14  # slide range, metres
DRAWER_DAMPING = 8.0
DRAWER_FRICTIONLOSS = 0.6  # N: the drawer stays where it is left
HANDLE_Z = 0.05
HANDLE_OFFSET_Y = 0.115  # handle bar axis in front of the interior centre
HANDLE_RADIUS = 0.007
OPEN_THRESHOLD = 0.1  # drawer counts as open beyond this travel
CLOSED_THRESHOLD = 0.012
TAPE_RADIUS = 0.028
TAPE_HALF_HEIGHT = 0.012
TAPE_MASS = 0.05
# sliding, torsional, rolling (m); condim 6 so the rolling term acts: a roll tipped on its side and pushed
# at 0.3 m/s stops within ~20 cm (rolling freely, it went 1.3 m, off the table)
TAPE_FRICTION = "0.9 0.01 0.001"
TAPE_SPAWN_X = (0.14, 0.24)  # |x| range, on either side of the drawer
TAPE_SPAWN_Y = (-0.22, 0.0)
INITIAL_DRAWER_TRAVEL = (0.0, 0.01)
GRIPPER_SPAWN = ((-0.06, -0.12, 0.17), (0.06, -0.04, 0.24))
GRIPPER_SPAWN_YAW = 0.4
REST_TOLERANCE = 0.01  # m: the tape's bottom this close to the drawer floor counts as resting on it
TIPPED_ANGLE = 1.0  # rad: the tape lies on its side
JAM_SECONDS = 1.0
JAM_STRAIN = 0.01  # m between commanded and actual EE: the gripper is pushing against something
JAM_REACH = 0.04  # m from the handle within which a straining gripper counts as working the drawer
TRAVEL_HEIGHT = 0.16


def _drawer_xml() -> str:
    ix, iy = DRAWER_INNER_HALF
    wall_h = (DRAWER_WALL_TOP - 0.015) / 2
    wall_z = 0.015 + wall_h
    return f"""
    <body name="drawer" pos="{CABINET_POS[0]} {DRAWER_CLOSED_CENTER_Y} 0">
      <joint name="drawer" type="slide" axis="0 -1 0" range="0 {DRAWER_TRAVEL}" damping="{DRAWER_DAMPING}"
             frictionloss="{DRAWER_FRICTIONLOSS}"/>
      <geom name="drawer_floor" type="box" pos="0 0 0.015" size="{ix} {iy} 0.003" material="drawer" mass="0.3"/>
      <geom name="drawer_left" type="box" pos="{-ix - 0.003} 0 {wall_z}" size="0.003 {iy} {wall_h}" material="drawer"/>
      <geom name="drawer_right" type="box" pos="{ix + 0.003} 0 {wall_z}" size="0.003 {iy} {wall_h}" material="drawer"/>
      <geom name="drawer_back" type="box" pos="0 {iy + 0.003} {wall_z}" size="{ix + 0.006} 0.003 {wall_h}"
            material="drawer"/>
      <geom name="drawer_front" type="box" pos="0 {-iy - 0.006} 0.048" size="0.085 0.006 0.04" material="drawer"/>
      <geom name="handle_left" type="capsule" fromto="-0.035 {-iy - 0.012} {HANDLE_Z} -0.035 {-HANDLE_OFFSET_Y} {HANDLE_Z}"
            size="0.004" material="metal"/>
      <geom name="handle_right" type="capsule" fromto="0.035 {-iy - 0.012} {HANDLE_Z} 0.035 {-HANDLE_OFFSET_Y} {HANDLE_Z}"
            size="0.004" material="metal"/>
      <geom name="handle_bar" type="capsule" fromto="-0.045 {-HANDLE_OFFSET_Y} {HANDLE_Z} 0.045 {-HANDLE_OFFSET_Y} {HANDLE_Z}"
            size="{HANDLE_RADIUS}" material="metal" friction="1 0.02 0.001"/>
      <site name="handle" pos="0 {-HANDLE_OFFSET_Y} {HANDLE_Z}" size="0.005" rgba="0 1 0 0" group="5"/>
      <site name="drawer_center" pos="0 0 {DRAWER_FLOOR_TOP}" size="0.005" rgba="0 1 0 0" group="5"/>
    </body>"""


def _cabinet_xml() -> str:
    hx, hy, hz = CABINET_HALF
    return f"""
    <body name="cabinet" pos="{CABINET_POS[0]} {CABINET_POS[1]} 0">
      <geom name="cabinet_bottom" type="box" pos="0 0 0.005" size="{hx} {hy} 0.005" material="cabinet"/>
      <geom name="cabinet_top" type="box" pos="0 0 {2 * hz - 0.005}" size="{hx} {hy} 0.005" material="cabinet"/>
      <geom name="cabinet_left" type="box" pos="{-hx + 0.003} 0 {hz}" size="0.003 {hy} {hz - 0.005}" material="cabinet"/>
      <geom name="cabinet_right" type="box" pos="{hx - 0.003} 0 {hz}" size="0.003 {hy} {hz - 0.005}" material="cabinet"/>
      <geom name="cabinet_back" type="box" pos="0 {hy - 0.003} {hz}" size="{hx} 0.003 {hz - 0.005}" material="cabinet"/>
    </body>"""


_TAPE_XML = f"""
    <body name="tape" pos="0.2 -0.1 {TAPE_HALF_HEIGHT}">
      <freejoint name="tape"/>
      <geom name="tape" type="cylinder" size="{TAPE_RADIUS} {TAPE_HALF_HEIGHT}" mass="{TAPE_MASS}" material="tape"
            friction="{TAPE_FRICTION}" condim="6"/>
      <geom name="tape_core" type="cylinder" size="{TAPE_RADIUS * 0.6} {TAPE_HALF_HEIGHT + 0.0005}" material="tape_core"
            contype="0" conaffinity="0" mass="0"/>
    </body>"""

_ASSETS_XML = """
    <material name="cabinet" rgba="0.55 0.4 0.28 1"/>
    <material name="drawer" rgba="0.82 0.72 0.55 1"/>
    <material name="metal" rgba="0.75 0.75 0.8 1" specular="0.8"/>
    <material name="tape" rgba="0.95 0.8 0.15 1"/>
    <material name="tape_core" rgba="0.45 0.35 0.2 1"/>
"""

_CONTACT_XML = """
  <contact>
    <!-- the slide joint guides the drawer; drawer-on-cabinet contacts would only add friction noise -->
    <exclude body1="cabinet" body2="drawer"/>
  </contact>
"""


class Drawer(Task):
    name: ClassVar[str] = "drawer"
    instruction: ClassVar[str] = "open the drawer, put the roll of tape inside, then close the drawer"
    time_limit_s: ClassVar[float] = 45.0
    stages: ClassVar[tuple[Stage, ...]] = (
        Stage("open_drawer", "open_drawer", "grasp the drawer handle and pull the drawer open", "drawer",
              held="handle"),
        Stage("place_tape", "place", "pick up the roll of tape and put it inside the open drawer", "tape", "drawer"),
        Stage("close_drawer", "close_drawer", "push the drawer closed with the tape inside", "drawer", held=""),
    )
    objects_names: ClassVar[tuple[str, ...]] = (
        "tape_x", "tape_y", "tape_z", "tape_qw", "tape_qx", "tape_qy", "tape_qz",
        "drawer_opening", "drawer_velocity", "handle_x", "handle_y", "handle_z",
    )
    graspable: ClassVar[tuple[str, ...]] = ("tape",)
    grasp_targets: ClassVar[tuple[str, ...]] = ("tape", "handle")

    def mjcf(self) -> tuple[str, str]:
        return _ASSETS_XML, _cabinet_xml() + _drawer_xml() + _TAPE_XML

    def extra_mjcf(self) -> str:
        return _CONTACT_XML

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        m = physics.model
        drawer_geoms = physics.body_geoms(physics.body_id("drawer"))
        handle = frozenset(m.geom(n).id for n in ("handle_left", "handle_right", "handle_bar"))
        return {
            "tape": physics.body_geoms(physics.body_id("tape")),
            "drawer": drawer_geoms - handle,
            "handle": handle,
            "cabinet": physics.body_geoms(physics.body_id("cabinet")),
        }

    def bind(self, physics: Physics) -> None:
        super().bind(physics)
        m = physics.model
        joint = m.joint("drawer").id
        self._drawer_qpos = int(m.jnt_qposadr[joint])
        self._drawer_qvel = int(m.jnt_dofadr[joint])
        self._handle_site = m.site("handle").id
        self._center_site = m.site("drawer_center").id

    def initialize(self, rng: np.random.Generator) -> None:
        p = self.physics
        side = rng.choice([-1.0, 1.0])
        xy = (side * rng.uniform(*TAPE_SPAWN_X), rng.uniform(*TAPE_SPAWN_Y))
        p.set_free_body_pose("tape", np.array([xy[0], xy[1], TAPE_HALF_HEIGHT]), geometry.yaw_quat(rng.uniform(-np.pi, np.pi)))
        self.set_opening(rng.uniform(*INITIAL_DRAWER_TRAVEL))
        low, high = GRIPPER_SPAWN
        yaw = rng.uniform(-GRIPPER_SPAWN_YAW, GRIPPER_SPAWN_YAW)
        p.set_gripper_pose(rng.uniform(low, high), geometry.yaw_quat(yaw), rng.uniform(0.06, 0.08))

    def objects_state(self) -> np.ndarray:
        d = self.physics.data
        tape = self.body("tape")
        return np.concatenate([
            d.xpos[tape], d.xquat[tape], [self.opening(), d.qvel[self._drawer_qvel]], d.site_xpos[self._handle_site],
        ]).astype(np.float32)

    # ------------------------------------------------------------ state helpers
    def opening(self) -> float:
        return float(self.physics.data.qpos[self._drawer_qpos])

    def set_opening(self, travel: float) -> None:
        """Slide the drawer to ``travel`` (building states by hand); call ``physics.forward`` after."""
        self.physics.data.qpos[self._drawer_qpos] = travel
        self.physics.data.qvel[self._drawer_qvel] = 0.0

    def handle_position(self) -> np.ndarray:
        return self.physics.data.site_xpos[self._handle_site].copy()

    def drawer_center(self) -> np.ndarray:
        """Centre of the drawer's floor (top surface), world frame."""
        return self.physics.data.site_xpos[self._center_site].copy()

    def tape_inside(self) -> bool:
        """Tape within the drawer's interior footprint, resting on (within 1 cm of) its floor, not held.

        Nearness stands in for contact so the predicate does not flicker while the drawer slides.
        """
        p = self.physics
        rel = self.object_position("tape") - self.drawer_center()
        ix, iy = DRAWER_INNER_HALF
        if abs(rel[0]) > ix or abs(rel[1]) > iy or not 0.0 < rel[2] < self.object_half_height("tape") + REST_TOLERANCE:
            return False
        return not p.is_grasped(self.group["tape"])

    def stage_predicates(self) -> list[bool]:
        inside = self.tape_inside()
        opening = self.opening()
        # the tape inside implies the drawer was opened, which keeps the predicates cumulative
        return [opening >= OPEN_THRESHOLD or inside, inside, inside and opening <= CLOSED_THRESHOLD]

    # ------------------------------------------------------------ expert geometry
    def object_position(self, name: str) -> np.ndarray:
        if name in ("drawer", "handle"):
            return self.physics.data.site_xpos[self._handle_site]
        return super().object_position(name)

    def _tape_on_side(self) -> bool:
        return self.tilt("tape") > TIPPED_ANGLE

    def object_half_height(self, name: str) -> float:
        return TAPE_RADIUS if self._tape_on_side() else TAPE_HALF_HEIGHT

    def grasp_width(self, name: str) -> float:
        return 2 * TAPE_HALF_HEIGHT if self._tape_on_side() else 2 * TAPE_RADIUS

    def object_yaw(self, name: str) -> float:
        axis = geometry.quat_to_mat(self.object_quat("tape"))[:, 2]
        return float(np.arctan2(axis[1], axis[0]))  # lying on its side: close the jaws along its axis

    def yaw_period(self, name: str) -> float:
        return np.pi

    def grasp_yaw(self, name: str, current_yaw: float) -> float:
        if not self._tape_on_side():
            return current_yaw  # a flat roll can be grasped across any diameter
        return super().grasp_yaw(name, current_yaw)

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        center = self.drawer_center()
        return center[:2], float(center[2]), None

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    # ------------------------------------------------------------ failures
    def reset_task_tracker(self) -> None:
        self.tracker.update({"tape_upright": not self._tape_on_side(), "jam_steps": 0, "jam_reported": False})

    def task_failures(self, step: int) -> list[dict[str, Any]]:
        p, tr, t = self.physics, self.tracker, self.physics.data.time
        events = []
        upright = not self._tape_on_side()
        if tr["tape_upright"] and not upright and not p.is_grasped(self.group["tape"]):
            events.append(failure_event("knocked_over", step, t, "the tape roll tipped onto its side"))
        tr["tape_upright"] = upright
        opening = self.opening()
        # contact with a round bar chatters, so "pushing" is being at the handle and straining
        ee = p.data.site_xpos[p.tcp_site]
        at_drawer = math.dist(ee, p.data.site_xpos[self._handle_site]) < JAM_REACH or p.gripper_touching(
            self.group["drawer"])
        strain = math.dist(p.data.mocap_pos[p.mocap_id], ee)
        stuck = abs(float(p.data.qvel[self._drawer_qvel])) < 0.003
        if at_drawer and stuck and strain > JAM_STRAIN and CLOSED_THRESHOLD < opening < DRAWER_TRAVEL - 0.005:
            tr["jam_steps"] += 1
            if tr["jam_steps"] * p.control_dt >= JAM_SECONDS and not tr["jam_reported"]:
                tr["jam_reported"] = True
                events.append(failure_event("drawer_jammed", step, t, f"drawer stuck at {opening:.3f} m"))
        else:
            tr["jam_steps"], tr["jam_reported"] = 0, False
        return events
