"""Coffee's stirring-stick expert: grasp the stick near one end, swing it to hang down, stand it in the cup.

The stick is grasped top-down across its width, 2.5 cm from an end (the upper end if it leans), so
the jaws close perpendicular to it; turning the wrist about the jaw axis (``alpha``) then swings its
long part down under the hand. The turn is computed from where the stick actually points in the
gripper's frame, so a slipped or tilted grasp still ends with the stick hanging. The stick's lower
end goes in near the cup wall on the side away from the ice (the hand turns to face it), tilted a
few degrees toward that wall, and stands it on the cup's floor (or the ice) through the drops, so once let go it leans on
the rim close to vertical and its foot cannot slide away. Task hooks (``Coffee``): ``stick_ends``,
``stick_tilt``, ``cup_center``, ``rim_height``, ``stage_done``.
"""

from __future__ import annotations

import math

import numpy as np

from sim import geometry
from sim.experts.pick_place import HOVER_CLEARANCE, MISSED_WIDTH, RELEASE_STEPS
from sim.experts.pour import LEVEL, OrientedExpert
from sim.tasks.base import MIN_GRASP_HEIGHT
from sim.tasks.coffee import CUP_INNER_RADIUS, STICK_HALF, TRAVEL_HEIGHT

GRASP_FROM_END = 0.025  # m from the stick's end to the grasp point
OPEN_WIDTH = 0.04
SWING_HEIGHT = 0.25  # TCP height for the swing: the hanging stick clears everything below
LEAN = 0.09  # rad the held stick is tilted toward the wall it will rest on
WALL_GAP = 0.018  # m from the cup's inner wall to the stick's lower end
ABOVE_RIM = 0.02  # the lower end's clearance over the rim while it is carried in
STALL_STEPS = 4  # control steps without 1 mm of descent: the foot stands on something
FLOOR_PRESS = 0.005  # m the commanded lower end goes below the cup's floor (it stops on it)
LEANING = 1.2  # rad: a stick tilted less than this from vertical is grasped at its upper end


class InsertStickExpert(OrientedExpert):
    """clear -> approach -> descend -> close -> lift -> turn -> carry -> lower -> release -> retreat."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._end: int | None = None  # which end (index into ``_ends``) the grasp is planned at
        self._wall: np.ndarray | None = None
        self._foot_heights: list[float] = []  # the lower end's recent heights while lowering

    def _grasped(self) -> bool:
        p = self.task.physics
        return p.is_grasped(self.task.group["stick"]) and p.width() > MISSED_WIDTH

    def _ends(self) -> tuple[np.ndarray, np.ndarray]:
        """The stick's end-face centres along its local +z and -z (a fixed labelling, unlike lower/upper)."""
        axis = geometry.quat_to_mat(self.task.object_quat("stick"))[:, 2] * STICK_HALF[2]
        c = self.task.object_position("stick")
        return c + axis, c - axis

    def _grasp_plan(self) -> tuple[np.ndarray, float]:
        """(grasp point, yaw) near the chosen end; the yaw puts the rest of the stick along the gripper's -y."""
        ends = self._ends()
        if self._end is None:
            if self.task.stick_tilt() < LEANING:
                self._end = int(ends[1][2] > ends[0][2])  # the upper end
            else:  # lying: the end needing the smaller turn of the wrist
                turns = [abs(geometry.wrap_angle(self._yaw_for(ends[i], ends[1 - i]) - self.cmd_yaw)) for i in (0, 1)]
                self._end = int(np.argmin(turns))
        end, far = ends[self._end], ends[1 - self._end]
        axis = (far - end) / np.linalg.norm(far - end)
        yaw = geometry.nearest_equivalent(self._yaw_for(end, far), self.cmd_yaw, 2 * math.pi)
        return end + axis * GRASP_FROM_END, yaw

    @staticmethod
    def _yaw_for(end: np.ndarray, far: np.ndarray) -> float:
        d = far[:2] - end[:2]
        if np.linalg.norm(d) < 1e-6:
            return 0.0
        return math.atan2(d[0], -d[1])  # Rz(yaw) (-y) = d

    def _hanging_alpha(self) -> float:
        """Wrist angle at which the held stick's far part points down, tilted ``LEAN`` toward the palm's far side."""
        ee = self.task.physics.ee_pos()
        lower, upper = self.task.stick_ends()
        far, near = (lower, upper) if np.linalg.norm(lower - ee) > np.linalg.norm(upper - ee) else (upper, lower)
        s = self.gripper_axes().T @ (far - near)  # the axis, not the end: the grasp may sit off the TCP
        beta = math.atan2(-s[2], -s[1])  # the stick's direction in the gripper's y-z plane (roll is 0)
        return LEVEL - LEAN - beta  # Rz(yaw) Rx(alpha) (0, -cos b, -sin b) = Rz(yaw) (0, -sin LEAN, -cos LEAN)

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        grasped = self._grasped()
        done = task.stage_done(self.stage)
        if self.phase == "":
            self.set_phase("retreat" if done else "lift" if grasped else "clear")  # lift: swing clear of the table
        elif self.phase in ("lift", "turn", "carry", "lower") and not grasped:
            self.set_phase("clear")
        elif self.phase == "retreat" and not done and not p.gripper_touching(task.group["stick"]) and \
                self.phase_steps > 5:
            self.set_phase("clear")  # it fell over after all: pick it up again
        if self.phase == "clear":
            self._end = self._wall = None
            self.set_orientation(0.0, 0.0)
            if self.rise_and_open(OPEN_WIDTH, TRAVEL_HEIGHT - 0.03) and self.oriented():
                self.set_phase("approach")
        if self.phase in ("approach", "descend"):
            point, yaw = self._grasp_plan()
        if self.phase == "approach":
            hover = point + np.array([0.0, 0.0, HOVER_CLEARANCE])
            hover[2] = max(hover[2], TRAVEL_HEIGHT - 0.03)
            hover[:2] += self.noise("hover", self.style.waypoint_noise, 2)
            self.set_goal(hover, yaw, OPEN_WIDTH)
            if np.linalg.norm(hover[:2] - self.cmd_pos[:2]) < 0.01 and self.at_goal():
                self.set_phase("descend")
        if self.phase == "descend":
            goal = point.copy()
            goal[2] = max(float(point[2]) - 0.003, MIN_GRASP_HEIGHT)
            goal += self.noise("grasp", self.style.fine_noise)
            goal[2] = max(goal[2], MIN_GRASP_HEIGHT + 0.002)  # pad tips dragging on the table would not close
            self.set_goal(goal, yaw, OPEN_WIDTH, slow=True)
            if np.linalg.norm((point - p.ee_pos())[:2]) > 0.02 and self.phase_steps > 3:
                self.set_phase("clear")
            elif self.at_goal(track=False) and abs(p.ee_pos()[2] - goal[2]) < 0.006:
                self.set_phase("close")
        if self.phase == "close":
            self.close_on(grasped)
        if self.phase == "lift":
            up = max(SWING_HEIGHT, self.cmd_pos[2])
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], up]), width=0.0)
            if self.at_goal(track=False):
                self.set_phase("turn")
        if self.phase == "turn":
            self.set_goal(self.cmd_pos, width=0.0)
            self.set_orientation(self._hanging_alpha(), 0.0)
            if self.oriented() and task.stick_tilt() < 2 * LEAN + 0.1:
                self.set_phase("carry")
        wall = self._wall_direction()
        bottom_goal = task.cup_center() + wall * (CUP_INNER_RADIUS - WALL_GAP)
        lower, _ = task.stick_ends()
        ee = p.ee_pos()
        if self.phase == "carry":
            goal = ee + (bottom_goal - lower)
            goal[2] = ee[2] + (task.rim_height() + ABOVE_RIM - lower[2])
            goal[:2] += self.noise("carry", self.style.waypoint_noise, 2) * 0.2
            # the stick leans toward +y of the yawed hand (see _hanging_alpha): turn that toward the wall
            yaw = geometry.nearest_equivalent(math.atan2(-wall[0], wall[1]), self.cmd_yaw, 2 * math.pi)
            self.set_goal(goal, yaw, width=0.0)
            self.set_orientation(self._hanging_alpha(), 0.0)
            if self.at_goal() and np.linalg.norm((bottom_goal - lower)[:2]) < 0.008:
                self.set_phase("lower")
        if self.phase != "lower":
            self._foot_heights = []
        if self.phase == "lower":
            goal = ee + (bottom_goal - lower)
            goal[:2] += self.noise("release", self.style.fine_noise, 2)
            # down through the (frictionless) drops onto the floor or the ice, so the foot cannot slide away
            floor = float(task.cup_center()[2])
            goal[2] = min(self.cmd_pos[2], ee[2] + (floor - FLOOR_PRESS - lower[2]))
            self.set_goal(goal, width=0.0, slow=True)
            # stood on the ice, or on drops that will not give way (the foot stopped); a touch of the wall is
            # not landing (let go there, the foot would rest on drops and slide out)
            self._foot_heights = (self._foot_heights + [float(lower[2])])[-STALL_STEPS:]
            stopped = len(self._foot_heights) == STALL_STEPS and self._foot_heights[0] - lower[2] < 0.001
            landed = p.touching(task.group["stick"], task.group["ice"]) and self.phase_steps > 2
            if landed or lower[2] <= floor + 0.004 or (stopped and self.phase_steps > STALL_STEPS):
                self.set_phase("release")
        if self.phase == "release":
            self.set_goal(self.cmd_pos, width=OPEN_WIDTH)
            if self.phase_steps >= RELEASE_STEPS:
                self.set_phase("retreat")
        if self.phase == "retreat":
            # straight up: the open pads slide off the top of the stick
            top = task.stick_ends()[1][2]
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(self.cmd_pos[2], top + 0.03)]),
                          width=OPEN_WIDTH)

    def _wall_direction(self) -> np.ndarray:
        """Unit vector from the cup's centre to the wall the stick will rest on, fixed per expert.

        Away from the ice if it is in the cup (the foot must stand on the floor, not on the cube's edge),
        else away from the palm (no turn needed).
        """
        if self._wall is None:
            task = self.task
            rel = (task.object_position("ice") - task.cup_center())[:2]
            if task.ice_in_cup() and np.linalg.norm(rel) > 0.004:
                w = -rel
            else:
                palm = self.gripper_axes()[:, 2]
                w = -palm[:2]
            n = float(np.linalg.norm(w))
            self._wall = np.array([w[0] / n, w[1] / n, 0.0]) if n > 1e-6 else np.array([-1.0, 0.0, 0.0])
        return self._wall

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        if not task.stage_done(self.stage) or p.gripper_touching(task.group["stick"]):
            return False
        return p.ee_pos()[2] > task.stick_ends()[1][2] + 0.01


assert OPEN_WIDTH > 2 * STICK_HALF[0] + 0.02
