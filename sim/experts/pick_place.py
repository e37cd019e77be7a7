"""Pick and place experts: grasp an object from above; carry it and set it down on a support.

Task hooks they use (see ``sim.tasks.base.Task``): ``grasp_yaw``, ``object_half_height``,
``grasp_height``, ``place_goal`` and ``travel_height``.
"""

from __future__ import annotations

import numpy as np

from sim import geometry
from sim.experts.base import Expert, Style
from sim.spec import MAX_WIDTH
from sim.tasks.base import Stage, Task

HOVER_CLEARANCE = 0.07  # m above the object's top before the final descent
CLOSE_SETTLE_STEPS = 3  # control steps the fingers get to close before the grasp is judged
MISSED_WIDTH = 0.01  # closed this far: nothing is between the fingers
LIFT_HEIGHT = 0.1  # m the object's centre is raised above where it was grasped
OPEN_MARGIN = 0.025  # m the fingers open beyond the object's size before descending
RELEASE_GAP = 0.004  # m between the object's bottom and the support's top when it is let go
RELEASE_STEPS = 3
RETREAT_HEIGHT = 0.06


class PickExpert(Expert):
    """Phases: clear (open, rise) -> approach (hover over object) -> descend -> close -> lift."""

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        target = self.stage.target
        group = task.group[target]
        obj = task.object_position(target)
        ee = p.ee_pos()
        grasped = p.is_grasped(group)
        if grasped and self.phase not in ("close", "lift"):
            self.set_phase("lift")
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
            if np.linalg.norm(obj[:2] - ee[:2]) > 0.02:
                self.set_phase("clear")
            elif self.at_goal(track=False) and abs(ee[2] - goal[2]) < 0.006:
                self.set_phase("close")
        if self.phase == "close":
            self.set_goal(self.cmd_pos, width=0.0)
            if self.phase_steps >= CLOSE_SETTLE_STEPS:
                if grasped:
                    self.set_phase("lift")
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

    def _clear(self, obj: np.ndarray, ee: np.ndarray) -> None:
        """Open and rise vertically until clear of everything, then approach."""
        self.set_phase("clear")
        safe_z = self.task.travel_height() - 0.03
        width = self.task.grasp_width(self.stage.target) + OPEN_MARGIN
        self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(self.cmd_pos[2], safe_z)]), width=width)
        opened = self.task.physics.width() > min(width, MAX_WIDTH) - 0.01
        if opened and self.at_goal(track=False):
            self.set_phase("approach")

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
            self.set_goal(self.cmd_pos, width=min(MAX_WIDTH, task.grasp_width(target) + OPEN_MARGIN))
            if self.phase_steps >= RELEASE_STEPS:
                self.set_phase("retreat")
        if self.phase == "retreat":
            up = np.array([self.cmd_pos[0], self.cmd_pos[1], obj[2] + task.object_half_height(target)
                           + RETREAT_HEIGHT])
            self.set_goal(np.maximum(up, self.cmd_pos), width=min(MAX_WIDTH, task.grasp_width(target) + OPEN_MARGIN))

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

