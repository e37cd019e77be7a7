"""Pick and place experts: grasp an object from above; carry it and set it down on a support.

Task hooks they use (see ``sim.tasks.base.Task``): ``grasp_yaw``, ``object_half_height``,
``grasp_height``, ``place_goal`` and ``travel_height``; and ``slide_targets``, the objects
the pick expert may drag clear of an obstacle (default none: a rigid cube or roll would tip over).
"""

from __future__ import annotations

import numpy as np

from sim import geometry
from sim.experts.base import YAW_TOLERANCE, Expert, Style
from sim.physics import FIRST_TASK_GROUP
from sim.spec import MAX_WIDTH
from sim.tasks.base import MIN_GRASP_HEIGHT, Stage, Task

HOVER_CLEARANCE = 0.07  # m above the object's top before the final descent
CLOSE_SETTLE_STEPS = 3  # control steps the fingers get to close before the grasp is judged
MISSED_WIDTH = 0.01  # closed this far: nothing is between the fingers
LIFT_HEIGHT = 0.1  # m the object's centre is raised above where it was grasped
OPEN_MARGIN = 0.025  # m the fingers open beyond the object's size before descending
RELEASE_GAP = 0.004  # m between the object's bottom and the support's top when it is let go
RELEASE_STEPS = 3
RETREAT_HEIGHT = 0.06
# a descent or a close blocked by another object (a pad on a bowl's rim): slide the target clear first
BLOCKED_STEPS = 6  # control steps the command may sit at the grasp point with the gripper held above it
BLOCKED_HEIGHT = 0.006  # m above the grasp point that counts as held up
SLIDE_WIDTH = 0.015  # m between the pads pressing on the object (not closed: that would be a missed grasp)
SLIDE_PRESS = 0.004  # m the pad tips press into the object's top while dragging it
SLIDE_DISTANCE = 0.05  # m the pressed pads travel away from the obstacle
SLIDE_HOVER = 0.03  # m above the object's top the pads travel to the press point
WEDGED_RELEASE_STEPS = 6  # extra steps, fully open, for an object still between the pads after release
POISED_XY = 0.01  # m: a fresh pick this close over its target, open and turned to it, descends at once


class PickExpert(Expert):
    """Phases: clear (open, rise) -> approach (hover over object) -> descend -> close -> lift.

    A pad held up by another object on the way down, or jammed against one while closing, means the
    target lies too close to it: if the task lists the target in ``slide_targets``, slide_lift
    (rise) -> slide_press (nearly closed pad tips pressed on the target's top) -> slide (drag it away
    from the obstacle) -> clear, and try again. Any other descent held up just starts over.
    """

    SLIDE_PHASES = ("slide_lift", "slide_press", "slide")

    def __init__(self, task: Task, stage: Stage, rng: np.random.Generator, style: Style | None = None) -> None:
        super().__init__(task, stage, rng, style)
        self._blocked_steps = 0
        self._slide_dir = np.zeros(2)
        self._slide_from = np.zeros(2)
        self._press_z = 0.0

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        target = self.stage.target
        group = task.group[target]
        obj = task.object_position(target)
        ee = p.ee_pos()
        grasped = p.is_grasped(group)
        if grasped and self.phase not in ("close", "lift", *self.SLIDE_PHASES):
            self.set_phase("lift")
        if self.phase in self.SLIDE_PHASES:
            self._slide(obj)
        if self.phase == "" and self._poised_over(obj, ee):
            self.set_phase("descend")
        if self.phase in ("", "clear"):
            self._clear(obj, ee)
        if self.phase == "approach":
            hover = obj + np.array([0.0, 0.0, task.object_half_height(target) + HOVER_CLEARANCE])
            hover[2] = max(hover[2], task.travel_height() - 0.03)
            hover[:2] += self.noise("hover", self.style.waypoint_noise, 2)
            yaw = task.grasp_yaw(target, self.cmd_yaw)
            self.set_goal(hover, yaw, task.grasp_width(target) + OPEN_MARGIN)
            if np.linalg.norm(hover[:2] - self.cmd_pos[:2]) < 0.01 and self.at_goal():
                self.set_phase("descend")
        if self.phase == "descend":
            goal = obj.copy()
            goal[2] = task.grasp_height(target)
            goal += self.noise("grasp", self.style.fine_noise)
            self.set_goal(goal, task.grasp_yaw(target, self.cmd_yaw), slow=True)
            # the object may be nudged on the way down: drifting too far means re-approach
            held_up = self.at_goal(track=False) and ee[2] - goal[2] >= BLOCKED_HEIGHT
            self._blocked_steps = self._blocked_steps + 1 if held_up else 0
            if np.linalg.norm(obj[:2] - ee[:2]) > 0.02:
                self.set_phase("clear")
            elif self.at_goal(track=False) and abs(ee[2] - goal[2]) < 0.006:
                self.set_phase("close")
            elif self._blocked_steps > BLOCKED_STEPS:
                self._start_slide_or_clear(obj)
        if self.phase == "close":
            self.set_goal(self.cmd_pos, width=0.0)
            if self.phase_steps >= CLOSE_SETTLE_STEPS:
                if grasped:
                    self.set_phase("lift")
                elif self._obstacle_side() is not None and self.phase_steps > CLOSE_SETTLE_STEPS + 2:
                    self._start_slide_or_clear(obj)
                elif p.width() < MISSED_WIDTH or self.phase_steps > CLOSE_SETTLE_STEPS + 4:
                    self.set_phase("clear")
        if self.phase == "lift":
            if not grasped:
                self.set_phase("clear")
                return
            if "lift_z" not in self._noise:
                self._noise["lift_z"] = np.array([max(obj[2] + LIFT_HEIGHT, task.travel_height())])
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], float(self._noise["lift_z"][0])]),
                          width=0.0)

    def _poised_over(self, obj: np.ndarray, ee: np.ndarray) -> bool:
        """Open, over the target and turned to its grasp: a demonstrator goes straight down from here.

        Clearing first would rise out of the very states the descent then passes through, and a policy
        learning from both demos would see one state mean "up" in one and "down" in the other (a pick
        skill from such a start oscillated and drifted off the cube). Only a fresh pick: a re-clear after
        a blocked descent or a missed grasp must still rise.
        """
        task, target = self.task, self.stage.target
        yaw_error = geometry.wrap_angle(task.grasp_yaw(target, self.cmd_yaw) - self.cmd_yaw)
        return bool(np.linalg.norm(obj[:2] - ee[:2]) < POISED_XY and self._opened(self._open_width())
                    and ee[2] > task.grasp_height(target) and abs(yaw_error) < YAW_TOLERANCE)

    def _open_width(self) -> float:
        """Finger opening for a descent onto the target: its size plus a margin."""
        return self.task.grasp_width(self.stage.target) + OPEN_MARGIN

    def _opened(self, width: float) -> bool:
        return self.task.physics.width() > min(width, MAX_WIDTH) - 0.01

    def _clear(self, obj: np.ndarray, ee: np.ndarray) -> None:
        """Open and rise vertically until clear of everything, then approach."""
        self.set_phase("clear")
        safe_z = self.task.travel_height() - 0.03
        width = self._open_width()
        self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(self.cmd_pos[2], safe_z)]), width=width)
        if self._opened(width) and self.at_goal(track=False):
            self.set_phase("approach")

    def _obstacle_side(self) -> np.ndarray | None:
        """Horizontal unit vector from the one pad touching another object toward the other pad; None if
        no single pad does or the target is not one to slide."""
        task, p = self.task, self.task.physics
        if self.stage.target not in task.slide_targets:
            return None
        target = task.group[self.stage.target]
        left = right = False
        for group in task.group.values():
            if group >= FIRST_TASK_GROUP and group != target:
                on_left, on_right = p.pad_contacts(group)
                left, right = left or on_left, right or on_right
        if left == right:
            return None
        jaw = geometry.quat_to_mat(p.ee_quat())[:2, 0]  # the left pad sits on the gripper's +x side
        norm = float(np.linalg.norm(jaw))
        if norm < 1e-6:
            return None
        return (-jaw if left else jaw) / norm

    def _start_slide_or_clear(self, obj: np.ndarray) -> None:
        side = self._obstacle_side()
        self._blocked_steps = 0
        if side is None:
            self.set_phase("clear")
            return
        self._slide_dir = side
        self.set_phase("slide_lift")

    def _slide(self, obj: np.ndarray) -> None:
        """Press the nearly closed pads on the target's top and drag it ``SLIDE_DISTANCE`` from the obstacle."""
        task, p = self.task, self.task.physics
        top = float(obj[2]) + task.object_half_height(self.stage.target)
        if self.phase == "slide_lift":  # straight up, still open, so nothing is caught between the pads
            hover_z = top + MIN_GRASP_HEIGHT + SLIDE_HOVER
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(self.cmd_pos[2], hover_z)]))
            if self.at_goal(track=False):
                self._press_z = top + MIN_GRASP_HEIGHT - SLIDE_PRESS
                self.set_phase("slide_press")
        if self.phase == "slide_press":
            touching = any(p.pad_contacts(task.group[self.stage.target]))
            if not touching:  # measured on the untouched object: pressing squashes a soft one
                self._press_z = top + MIN_GRASP_HEIGHT - SLIDE_PRESS
            press = np.array([obj[0], obj[1], self._press_z]) if not touching else self.cmd_pos.copy()
            if np.linalg.norm(press[:2] - self.cmd_pos[:2]) > 0.005:
                press[2] = max(self.cmd_pos[2], self._press_z + SLIDE_HOVER)  # over the press point first, then down
            elif touching:
                press[2] = self._press_z
            self.set_goal(press, width=SLIDE_WIDTH, slow=True)
            if (touching or self.phase_steps > 30) and self.at_goal(track=False):
                self._slide_from = self.cmd_pos[:2].copy()
                self.set_phase("slide")
        if self.phase == "slide":
            goal = np.array([*(self._slide_from + self._slide_dir * SLIDE_DISTANCE), self.cmd_pos[2]])
            self.set_goal(goal, width=SLIDE_WIDTH, slow=True)
            if self.at_goal(track=False):
                self.set_phase("clear")

    def done(self) -> bool:
        return self.task.picked(self.stage.target)


class PlaceExpert(Expert):
    """Re-grasp if needed -> carry over the support -> lower -> release -> retreat."""

    def __init__(self, task: Task, stage: Stage, rng: np.random.Generator, style: Style | None = None) -> None:
        super().__init__(task, stage, rng, style)
        self._pick: PickExpert | None = None  # the re-grasp sub-controller, while one is running

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        target = self.stage.target
        group = task.group[target]
        grasped = p.is_grasped(group)
        placed = task.stage_done(self.stage)
        if self.phase in ("release", "retreat") and not grasped and not placed and self._released_long_ago():
            self.set_phase("regrasp")  # it fell off the support: start over
        elif self.phase in ("", "regrasp") and placed:
            self.set_phase("retreat")
        elif self.phase == "":
            self.set_phase("carry" if grasped and p.width() > MISSED_WIDTH else "regrasp")
        elif self.phase in ("carry", "lower") and not grasped:
            self.set_phase("regrasp")
        if self.phase == "regrasp":
            self._regrasp()
            return
        obj = task.object_position(target)
        ee = p.ee_pos()
        xy, support_top, yaw = task.place_goal(self.stage)
        offset = ee - obj  # where the object sits in the hand, so slips are compensated
        if yaw is not None:
            # turn the held object into line with the support, by the smallest equivalent rotation
            turn = geometry.wrap_angle(yaw - task.object_yaw(target))
            yaw = geometry.nearest_equivalent(self.cmd_yaw + turn, self.cmd_yaw, task.yaw_period(target))
        if self.phase == "carry":
            goal = np.array([xy[0] + offset[0], xy[1] + offset[1], task.travel_height()])
            goal[:2] += self.noise("carry", self.style.waypoint_noise, 2) * 0.3
            self.set_goal(goal, yaw, width=0.0)
            if self.at_goal():
                self.set_phase("lower")
        if self.phase == "lower":
            release_z = support_top + task.object_half_height(target) + RELEASE_GAP
            goal = np.array([xy[0] + offset[0], xy[1] + offset[1], ee[2] + (release_z - obj[2])])
            goal[:2] += self.noise("release", self.style.fine_noise, 2)
            goal[2] = min(goal[2], self.cmd_pos[2])  # never back up while lowering
            self.set_goal(goal, yaw, width=0.0, slow=True)
            landed = p.supported(group) and self.phase_steps > 2
            if landed or obj[2] <= release_z + 0.002 or (self.at_goal(track=False) and self.phase_steps > 40):
                self.set_phase("release")
        if self.phase == "release":
            width = min(MAX_WIDTH, task.grasp_width(target) + OPEN_MARGIN)
            wedged = grasped and self.phase_steps > RELEASE_STEPS  # turned in the hand: wider than it looks
            self.set_goal(self.cmd_pos, width=MAX_WIDTH if wedged else width)
            if self.phase_steps >= RELEASE_STEPS and (not grasped or self.phase_steps > RELEASE_STEPS + WEDGED_RELEASE_STEPS):
                self.set_phase("retreat")
        if self.phase == "retreat":
            up = np.array([self.cmd_pos[0], self.cmd_pos[1], obj[2] + task.object_half_height(target)
                           + RETREAT_HEIGHT])
            width = max(self.goal_width, min(MAX_WIDTH, task.grasp_width(target) + OPEN_MARGIN))  # no narrower than released
            self.set_goal(np.maximum(up, self.cmd_pos), width=width)

    def _released_long_ago(self) -> bool:
        return self.phase == "retreat" and self.phase_steps > 3

    def _regrasp(self) -> None:
        if self._pick is None:
            self._pick = PickExpert(self.task, self.stage, self.rng, self.style)
        # the sub-expert plans from our command, which is what actually moves
        self._pick.cmd_pos, self._pick.cmd_yaw, self._pick.cmd_width = self.cmd_pos, self.cmd_yaw, self.cmd_width
        self._pick.plan()
        self._pick.phase_steps += 1
        self.goal_pos, self.goal_yaw, self.goal_width = self._pick.goal_pos, self._pick.goal_yaw, self._pick.goal_width
        self.speed = self._pick.speed
        if self._pick.phase == "lift" and self._pick.done() and self._pick.at_goal():
            self._pick = None
            self.set_phase("carry")

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        target = self.stage.target
        if not task.stage_done(self.stage):
            return False
        obj_top = task.object_position(target)[2] + task.object_half_height(target)
        return not p.gripper_touching(task.group[target]) and p.ee_pos()[2] > obj_top + 0.02

