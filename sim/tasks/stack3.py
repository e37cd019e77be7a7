"""Stack-3: stack red on green, then blue on red (paper §5). Four stages: pick/place, pick/place."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sim import geometry
from sim.physics import Physics
from sim.scene import free_box_xml
from sim.tasks.base import Stage, Task, failure_event

CUBE_HALF = 0.025  # metres; 5 cm cubes fit the 8 cm gripper opening
CUBE_MASS = 0.08
CUBE_FRICTION = "0.9 0.01 0.0005"
CUBE_RGBA = {"green": "0.2 0.7 0.25 1", "red": "0.85 0.15 0.12 1", "blue": "0.15 0.3 0.85 1"}
SPAWN_HALF = 0.15  # cubes spawn in a 30 x 30 cm square at the table centre
MIN_CUBE_SEPARATION = 0.09
GRIPPER_SPAWN = ((-0.05, -0.05, 0.17), (0.05, 0.05, 0.24))
GRIPPER_SPAWN_YAW = 0.4
ON_TOP_Z_TOL = (-0.006, 0.012)  # allowed deviation of the centre-to-centre height from 2 * CUBE_HALF
ON_TOP_XY_TOL = CUBE_HALF
TRAVEL_HEIGHT = 0.18  # TCP height that carries a cube over a two-cube tower  # centre of the upper cube must be over the lower cube's footprint


def _cube_xml(name: str) -> str:
    return free_box_xml(name, CUBE_HALF, CUBE_MASS, f'rgba="{CUBE_RGBA[name]}" friction="{CUBE_FRICTION}" condim="4"',
                        pos=(0.0, 0.0, CUBE_HALF))


class Stack3(Task):
    name: ClassVar[str] = "stack3"
    instruction: ClassVar[str] = "stack the red cube on the green cube, then the blue cube on the red cube"
    time_limit_s: ClassVar[float] = 40.0
    stages: ClassVar[tuple[Stage, ...]] = (
        Stage("pick_red", "pick", "pick up the red cube", "red"),
        Stage("place_red_on_green", "place", "place the red cube on top of the green cube", "red", "green"),
        Stage("pick_blue", "pick", "pick up the blue cube", "blue"),
        Stage("place_blue_on_red", "place", "place the blue cube on top of the red cube", "blue", "red"),
    )
    cubes: ClassVar[tuple[str, ...]] = ("green", "red", "blue")
    # Pose of each cube, plus sin/cos of 4 x yaw: a cube looks the same every quarter turn, so this is
    # the yaw a grasp depends on, continuous where the quaternion wraps (a state policy learns grasps
    # from few demos only with it).
    objects_names: ClassVar[tuple[str, ...]] = tuple(
        f"{c}_{f}" for c in ("green", "red", "blue")
        for f in ("x", "y", "z", "qw", "qx", "qy", "qz", "sin4yaw", "cos4yaw")
    )
    # A pick needs its cube, a place its cube and the one below: the other cubes are not the skill's business.
    skill_objects: ClassVar[dict[str, tuple[str, ...]]] = {
        "pick_red": ("red",), "place_red_on_green": ("red", "green"),
        "pick_blue": ("blue",), "place_blue_on_red": ("blue", "red"),
    }
    graspable: ClassVar[tuple[str, ...]] = ("red", "blue", "green")
    # (upper, lower) pairs whose "on top" relation the task builds, in order
    stack_pairs: ClassVar[tuple[tuple[str, str], ...]] = (("red", "green"), ("blue", "red"))

    def mjcf(self) -> tuple[str, str]:
        return "", "".join(_cube_xml(c) for c in self.cubes)

    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        return {c: physics.body_geoms(physics.body_id(c)) for c in self.cubes}

    def initialize(self, rng: np.random.Generator) -> None:
        p = self.physics
        positions: list[np.ndarray] = []
        while len(positions) < len(self.cubes):
            xy = rng.uniform(-SPAWN_HALF, SPAWN_HALF, size=2)
            if all(np.linalg.norm(xy - q) >= MIN_CUBE_SEPARATION for q in positions):
                positions.append(xy)
        for cube, xy in zip(self.cubes, positions, strict=True):
            p.set_free_body_pose(cube, np.array([xy[0], xy[1], CUBE_HALF]), geometry.yaw_quat(rng.uniform(-np.pi, np.pi)))
        low, high = GRIPPER_SPAWN
        yaw = rng.uniform(-GRIPPER_SPAWN_YAW, GRIPPER_SPAWN_YAW)
        p.set_gripper_pose(rng.uniform(low, high), geometry.yaw_quat(yaw), rng.uniform(0.06, 0.08))

    def objects_state(self) -> np.ndarray:
        d = self.physics.data
        parts = []
        for c in self.cubes:
            yaw4 = 4.0 * geometry.box_yaw(d.xquat[self.body(c)])
            parts.append(np.concatenate([d.xpos[self.body(c)], d.xquat[self.body(c)], [np.sin(yaw4), np.cos(yaw4)]]))
        return np.concatenate(parts).astype(np.float32)

    # ------------------------------------------------------------ predicates
    def on_top(self, upper: str, lower: str) -> bool:
        """MimicGen-style: above (height and footprint), in contact, and not grasped."""
        p = self.physics
        up, low = self.object_position(upper), self.object_position(lower)
        dz = up[2] - low[2] - 2 * CUBE_HALF
        if not ON_TOP_Z_TOL[0] <= dz <= ON_TOP_Z_TOL[1]:
            return False
        if np.hypot(up[0] - low[0], up[1] - low[1]) > ON_TOP_XY_TOL:
            return False
        return p.touching(self.group[upper], self.group[lower]) and not p.is_grasped(self.group[upper])

    def stage_predicates(self) -> list[bool]:
        red_on_green = self.on_top("red", "green")
        blue_on_red = self.on_top("blue", "red")
        self._stacked_now = {"red": red_on_green, "blue": blue_on_red}  # reused by task_failures
        # a pick stays achieved once its cube has been placed, so predicates stay cumulative
        return [red_on_green or self.picked("red"), red_on_green, blue_on_red or self.picked("blue"), blue_on_red]

    # ------------------------------------------------------------ expert geometry
    def object_half_height(self, name: str) -> float:
        return CUBE_HALF

    def grasp_width(self, name: str) -> float:
        return 2 * CUBE_HALF

    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        support = self.object_position(stage.support)
        return support[:2].copy(), float(support[2]) + CUBE_HALF, self.object_yaw(stage.support)

    def travel_height(self) -> float:
        return TRAVEL_HEIGHT

    # ------------------------------------------------------------ failures
    def reset_task_tracker(self) -> None:
        self.tracker["stacked"] = {upper: False for upper, _ in self.stack_pairs}

    def task_failures(self, step: int) -> list[dict[str, Any]]:
        events = []
        stacked = self.tracker["stacked"]
        for upper, lower in self.stack_pairs:
            now = self._stacked_now[upper]
            if stacked[upper] and not now and not self.physics.is_grasped(self.group[upper]):
                events.append(
                    failure_event("knocked_over", step, self.physics.data.time, f"{upper} fell off {lower}")
                )
            stacked[upper] = now
        return events
