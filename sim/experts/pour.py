"""Tilting experts: ``OrientedExpert`` (full gripper orientation) and ``PourExpert`` (Coffee's pours).

The commanded orientation is ``R = Rz(yaw) Rx(alpha) Rz(roll)`` (ZXZ Euler angles of the gripper
frame): ``alpha = 0`` is the top-down pose at ``yaw``; ``alpha = pi/2`` levels the fingers, pointing
along ``Rz(yaw) y`` with the palm behind; ``roll`` then turns the wrist about the finger axis.

The pour expert holds a pitcher by its handle from behind (fingers level), sets it over the cup's
near edge, rolls the wrist until the pitcher is empty, rolls back and puts it down beside the cup.
Everything is re-read from the state every step (``Coffee`` hooks: ``site``, ``cup_center``,
``rim_height``, ``liquid_stats``, ``pitcher_bottom_height``, ``stage_done``), so it starts from any
state: a pitcher held mid-pour, dropped, or another object still in the hand.
"""

from __future__ import annotations

import math

import numpy as np

from sim import geometry
from sim.experts.base import Expert, Style
from sim.experts.pick_place import CLOSE_SETTLE_STEPS, MISSED_WIDTH, RELEASE_STEPS
from sim.tasks.base import Stage, Task
from sim.tasks.coffee import (
    CUP_INNER_RADIUS,
    CUP_WALL,
    DROPS_PER_PITCHER,
    HANDLE_HALF,
    PITCHER_HEIGHT,
    PITCHER_INNER_HALF,
    PITCHER_WALL,
    POUR_FRACTION,
)

ANGLE_TOLERANCE = 0.03  # rad
LEVEL = math.pi / 2  # alpha of level fingers
SAFE_HEIGHT = 0.16  # TCP height clear of the pitchers and the cup whatever the gripper's orientation
HANDLE_OPEN_WIDTH = 0.045
STANDOFF = 0.07  # m behind the handle (along the fingers) where the level gripper comes down
LIFT_CLEARANCE = 0.02  # pitcher bottom above the table while it is carried to the cup
CUP_CLEARANCE = 0.015  # pitcher's lowest point above the rim while it is over the cup
OUTSIDE_GAP = 0.012  # pitcher wall to cup wall, waiting beside the cup (and where it is put down)
POUR_INSET = 0.022  # the lip goes this far inside the cup's near wall
POUR_ROLL = 2.1  # rad of wrist roll that empties the pitcher
POUR_SPEED_FACTOR = 0.7  # roll speed, fraction of the style's yaw speed
POUR_HOLD_STEPS = 3  # steps with an empty pitcher before rolling back
POUR_MAX_STEPS = 60
SET_DOWN_HEIGHT = 0.004  # pitcher bottom above the table when it is let go
PITCHER_HALF = PITCHER_INNER_HALF + PITCHER_WALL


def zxz_quat(yaw: float, alpha: float, roll: float) -> np.ndarray:
    q = geometry.quat_mul(geometry.yaw_quat(yaw), geometry.rotvec_to_quat(np.array([alpha, 0.0, 0.0])))
    return geometry.quat_mul(q, geometry.yaw_quat(roll))


def zxz_angles(quat: np.ndarray) -> tuple[float, float, float]:
    """(yaw, alpha, roll) with ``alpha`` in [0, pi]; top-down (alpha ~ 0) gives roll 0."""
    r = geometry.quat_to_mat(quat)
    alpha = math.acos(max(-1.0, min(1.0, r[2, 2])))
    if math.sin(alpha) < 1e-4:
        return math.atan2(r[1, 0], r[0, 0]), alpha, 0.0
    return math.atan2(r[0, 2], -r[1, 2]), alpha, math.atan2(r[2, 0], r[2, 1])


class OrientedExpert(Expert):
    """An expert that also commands ``alpha`` and ``roll`` (see the module docstring)."""

    def __init__(self, task: Task, stage: Stage, rng: np.random.Generator, style: Style | None = None) -> None:
        super().__init__(task, stage, rng, style)
        p = task.physics
        self.cmd_yaw, self.cmd_alpha, self.cmd_roll = zxz_angles(p.data.mocap_quat[p.mocap_id])
        self.goal_yaw, self.goal_alpha, self.goal_roll = self.cmd_yaw, self.cmd_alpha, self.cmd_roll
        self.tilt_speed = self.style.yaw_speed

    def set_orientation(self, alpha: float | None = None, roll: float | None = None, speed_factor: float = 1.0) -> None:
        if alpha is not None:
            self.goal_alpha = alpha
        if roll is not None:
            self.goal_roll = roll
        self.tilt_speed = self.style.yaw_speed * speed_factor

    def oriented(self) -> bool:
        return (abs(self.goal_alpha - self.cmd_alpha) < ANGLE_TOLERANCE
                and abs(self.goal_roll - self.cmd_roll) < ANGLE_TOLERANCE)

    def at_goal(self, track: bool = True) -> bool:
        return self.oriented() and super().at_goal(track)

    def command_rotvec(self) -> np.ndarray:
        return geometry.quat_to_rotvec(zxz_quat(self.cmd_yaw, self.cmd_alpha, self.cmd_roll))

    def gripper_axes(self) -> np.ndarray:
        """Columns: the real gripper's x (jaw), y and z (palm) axes in the world."""
        return geometry.quat_to_mat(self.task.physics.ee_quat())

    def _advance(self) -> None:
        super()._advance()
        step = self.tilt_speed * self.dt
        self.cmd_alpha += float(np.clip(self.goal_alpha - self.cmd_alpha, -step, step))
        self.cmd_roll += float(np.clip(self.goal_roll - self.cmd_roll, -step, step))

    def rise_and_open(self, width: float, height: float = SAFE_HEIGHT) -> bool:
        """Open, and rise straight up to ``height``; True once there and open."""
        self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(self.cmd_pos[2], height)]), width=width)
        return self.at_goal(track=False) and self.task.physics.width() > width - 0.01


    def close_on(self, grasped: bool) -> None:
        """The "close" phase: shut the fingers where they are, then "lift" if it held, else "clear"."""
        self.set_goal(self.cmd_pos, width=0.0)
        if self.phase_steps >= CLOSE_SETTLE_STEPS:
            if grasped:
                self.set_phase("lift")
            elif self.task.physics.width() < MISSED_WIDTH or self.phase_steps > CLOSE_SETTLE_STEPS + 4:
                self.set_phase("clear")


class PourExpert(OrientedExpert):
    """clear -> orient -> descend -> insert -> close -> lift -> carry -> raise -> over -> pour -> unroll
    -> set_down -> release -> back."""

    def __init__(self, task: Task, stage: Stage, rng: np.random.Generator, style: Style | None = None) -> None:
        super().__init__(task, stage, rng, style)
        self.liquid = stage.target.removesuffix("_pitcher")
        self._side: np.ndarray | None = None  # unit vector cup -> pitcher in the table plane, fixed per pour

    # ------------------------------------------------------------ state
    def _pitcher_axes(self) -> np.ndarray:
        return geometry.quat_to_mat(self.task.object_quat(self.stage.target))

    def _handle(self) -> np.ndarray:
        return self.task.site(f"{self.stage.target}_handle").copy()

    def _toward_pitcher(self) -> np.ndarray:
        """Horizontal unit vector from the handle toward the pitcher (the fingers' direction to grasp)."""
        y = self._pitcher_axes()[:, 1]
        h = np.array([y[0], y[1], 0.0])
        return h / max(np.linalg.norm(h), 1e-9)

    def _side_vector(self) -> np.ndarray:
        if self._side is None:
            rel = (self.task.object_position(self.stage.target) - self.task.cup_center())[:2]
            norm = float(np.linalg.norm(rel))
            self._side = np.array([rel[0] / norm, rel[1] / norm, 0.0]) if norm > 1e-6 else np.array([0.0, -1.0, 0.0])
        return self._side

    def _left_in_pitcher(self) -> int:
        return int(self.task.liquid_stats()[self.liquid]["in_pitcher"].sum())

    def _poured_enough(self) -> bool:
        return int(self.task.liquid_stats()[self.liquid]["in_cup"].sum()) >= math.ceil(
            POUR_FRACTION * DROPS_PER_PITCHER - 1e-9)

    def _holding_other(self) -> bool:
        p, task = self.task.physics, self.task
        return any(p.is_grasped(task.group[n]) for n in ("milk_pitcher", "coffee_pitcher", "ice", "stick")
                   if n != self.stage.target)

    def _lowest(self) -> tuple[float, np.ndarray]:
        """(lowest z of the pitcher's box, its centre)."""
        task = self.task
        r = self._pitcher_axes()
        origin = task.object_position(self.stage.target)
        s, h = PITCHER_HALF, PITCHER_HEIGHT
        corners = np.array([[sx * s, sy * s, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, h)])
        world = origin + corners @ r.T
        return float(world[:, 2].min()), origin + r[:, 2] * (h / 2)

    def _waiting_center(self) -> np.ndarray:
        """Pitcher centre (xy) beside the cup on its own side: where it waits and is put down."""
        c = self.task.cup_center()
        return c + self._side_vector() * (CUP_INNER_RADIUS + CUP_WALL + OUTSIDE_GAP + PITCHER_HALF)

    # ------------------------------------------------------------ plan
    def plan(self) -> None:
        task, p = self.task, self.task.physics
        grasped = p.is_grasped(task.group[self.stage.target])
        done = task.stage_done(self.stage)
        if self.phase == "":
            if grasped:  # a pitcher still tipped (a pour cut short) is rolled back up first
                tipped = abs(self.cmd_roll) > 0.2
                self.set_phase("release" if done else "unroll" if self._poured_enough() or tipped else "lift")
            elif done:
                self.set_phase("back" if np.linalg.norm(p.ee_pos() - self._handle()) < 0.04 else "rise")
            else:
                self.set_phase("clear")
        elif self.phase in ("lift", "carry", "raise", "over", "pour", "unroll", "set_down") and not grasped:
            self.set_phase("back" if done else "clear")  # let go of (or lost) the pitcher: start over
        if self.phase == "rise":
            self.rise_and_open(HANDLE_OPEN_WIDTH)
        if self.phase == "clear":
            if self.rise_and_open(HANDLE_OPEN_WIDTH) and not self._holding_other():
                self.set_phase("orient")
        handle = self._handle()
        toward = self._toward_pitcher()
        yaw = geometry.nearest_equivalent(math.atan2(-toward[0], toward[1]), self.cmd_yaw, 2 * math.pi)
        standoff = handle - toward * STANDOFF
        if self.phase == "orient":
            goal = np.array([standoff[0], standoff[1], max(SAFE_HEIGHT, self.cmd_pos[2])])
            goal[:2] += self.noise("hover", self.style.waypoint_noise, 2)
            self.set_goal(goal, yaw, HANDLE_OPEN_WIDTH)
            self.set_orientation(LEVEL, 0.0)
            if self.at_goal():
                self.set_phase("descend")
        if self.phase == "descend":
            goal = standoff + self.noise("standoff", self.style.fine_noise, 3)
            self.set_goal(goal, yaw, HANDLE_OPEN_WIDTH)
            self.set_orientation(LEVEL, 0.0)
            if self.at_goal():
                self.set_phase("insert")
        if self.phase == "insert":
            goal = handle + self.noise("grasp", self.style.fine_noise, 3) * np.array([1.0, 1.0, 0.5])
            self.set_goal(goal, yaw, HANDLE_OPEN_WIDTH, slow=True)
            off_line = p.ee_pos() - handle
            off_line -= toward * float(off_line @ toward)
            if np.linalg.norm(off_line) > 0.015:
                self.set_phase("clear")  # the pitcher moved: come round again
            elif self.at_goal(track=False) and np.linalg.norm(p.ee_pos() - goal) < 0.006:
                self.set_phase("close")
        if self.phase == "close":
            self.close_on(grasped)
        if self.phase in ("lift", "carry", "raise", "over", "pour", "unroll", "set_down"):
            self._plan_holding(done)
        if self.phase == "release":
            self.set_goal(self.cmd_pos, width=HANDLE_OPEN_WIDTH)
            if self.phase_steps >= RELEASE_STEPS:
                self.set_phase("back")
        if self.phase == "back":
            # slide the open fingers back off the handle, then rise
            back = handle - toward * STANDOFF
            goal = np.array([back[0], back[1], self.cmd_pos[2]])
            if np.linalg.norm((self.cmd_pos - goal)[:2]) < 0.005:
                goal[2] = max(self.cmd_pos[2], SAFE_HEIGHT)
            self.set_goal(goal, width=HANDLE_OPEN_WIDTH)

    def _plan_holding(self, done: bool) -> None:
        """Phases with the pitcher in hand; targets are for the pitcher, mapped through the current grasp."""
        task, p = self.task, self.task.physics
        ee = p.ee_pos()
        side = self._side_vector()
        lowest, center = self._lowest()
        rim = task.rim_height()
        waiting = self._waiting_center()
        # turn the pitcher so its x axis lies along the cup direction (either sign: both lips pour)
        x_axis = self._pitcher_axes()[:, 0]
        pitcher_yaw = math.atan2(x_axis[1], x_axis[0])
        target_yaw = geometry.nearest_equivalent(math.atan2(side[1], side[0]), pitcher_yaw, math.pi)
        yaw = self.cmd_yaw + geometry.wrap_angle(target_yaw - pitcher_yaw) if abs(self.cmd_roll) < 0.05 else None
        carry_z = ee[2] + (LIFT_CLEARANCE - lowest)
        high_z = ee[2] + (rim + CUP_CLEARANCE - lowest)
        if self.phase == "lift":
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], carry_z]), width=0.0, slow=True)
            if lowest > rim:  # already up at the cup (a pour cut short): never come down onto its rim
                self.set_phase("raise")
            elif lowest > LIFT_CLEARANCE - 0.005:
                self.set_phase("carry")
        if self.phase == "carry":
            goal = np.array([ee[0] + waiting[0] - center[0], ee[1] + waiting[1] - center[1], carry_z])
            goal[:2] += self.noise("carry", self.style.waypoint_noise, 2) * 0.3
            self.set_goal(goal, yaw, 0.0)
            if np.linalg.norm((waiting - center)[:2]) < 0.012 and self.at_goal():
                self.set_phase("raise")
        if self.phase == "raise":
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], high_z]), yaw, 0.0)
            if lowest > rim + CUP_CLEARANCE - 0.005:
                self.set_phase("over")
        lip = self._pour_lip(side)
        lip_goal = task.cup_center() + side * (CUP_INNER_RADIUS - POUR_INSET)
        lip_goal[:2] += self.noise("lip", self.style.fine_noise, 2)
        over = np.array([ee[0] + lip_goal[0] - lip[0], ee[1] + lip_goal[1] - lip[1], high_z])
        if self.phase == "over":
            self.set_goal(over, yaw, 0.0, slow=True)
            self.set_orientation(roll=0.0)
            if np.linalg.norm((lip_goal - lip)[:2]) < 0.008:
                self.set_phase("pour")
        if self.phase == "pour":
            self.set_goal(over, width=0.0, slow=True)
            self.set_orientation(roll=self._roll_sign(side) * POUR_ROLL, speed_factor=POUR_SPEED_FACTOR)
            empty = self._left_in_pitcher() == 0
            if self.oriented() and (empty and self.phase_steps > POUR_HOLD_STEPS or self.phase_steps > POUR_MAX_STEPS):
                self.set_phase("unroll")
        if self.phase == "unroll":
            goal = np.array([ee[0] + waiting[0] - center[0], ee[1] + waiting[1] - center[1], high_z])
            self.set_goal(goal, width=0.0, slow=True)
            self.set_orientation(roll=0.0)
            if self.oriented() and self.at_goal(track=False):
                can_pour = self._left_in_pitcher() + int(task.liquid_stats()[self.liquid]["in_cup"].sum())
                retry = not self._poured_enough() and can_pour >= math.ceil(POUR_FRACTION * DROPS_PER_PITCHER)
                self.set_phase("over" if retry else "set_down")
        if self.phase == "set_down":
            goal = np.array([ee[0] + waiting[0] - center[0], ee[1] + waiting[1] - center[1],
                             ee[2] + SET_DOWN_HEIGHT - lowest])
            self.set_goal(goal, width=0.0, slow=True)
            if done or lowest < SET_DOWN_HEIGHT + 0.002:
                self.set_phase("release")

    def _pour_lip(self, side: np.ndarray) -> np.ndarray:
        """The lip on the cup's side of the pitcher (the one nearer the cup)."""
        task = self.task
        px, nx = task.site(f"{self.stage.target}_lip_px"), task.site(f"{self.stage.target}_lip_nx")
        return (px if float((px - nx)[:2] @ side[:2]) < 0 else nx).copy()

    def _roll_sign(self, side: np.ndarray) -> float:
        """Roll direction that tips the mouth toward the cup (-side): up -> -sin(roll) x_jaw + cos(roll) z."""
        jaw = geometry.quat_to_mat(zxz_quat(self.cmd_yaw, self.cmd_alpha, 0.0))[:, 0]
        return 1.0 if float(jaw @ side) > 0 else -1.0

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        if not task.stage_done(self.stage) or p.gripper_touching(task.group[self.stage.target]):
            return False
        return float(np.linalg.norm(p.ee_pos() - self._handle())) > STANDOFF - 0.02


assert HANDLE_OPEN_WIDTH > 2 * HANDLE_HALF[0] + 0.02
