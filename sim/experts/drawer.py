"""Drawer experts: open (grasp the handle bar, pull) and close (push the handle bar home).

They read the drawer through the ``Drawer`` task's ``opening()`` and ``handle_position()``.
"""

from __future__ import annotations

import numpy as np

from sim import geometry
from sim.experts.base import Expert
from sim.spec import MAX_WIDTH
from sim.tasks.drawer import CLOSED_THRESHOLD, DRAWER_TRAVEL, HANDLE_RADIUS, OPEN_THRESHOLD

HANDLE_YAW = np.pi / 2  # jaws close along y, across the bar
HANDLE_OPEN_WIDTH = 0.045
APPROACH_CLEARANCE = 0.07  # m above the handle before descending onto it
OPEN_GOAL = DRAWER_TRAVEL - 0.015  # pull this far, a little short of the end stop
PUSH_STANDOFF = 0.035  # m in front (-y) of the bar where the closed fingers come down
CLOSE_GOAL = 0.002
# pushing, the jaws close across the push (yaw 0) so the push is not taken up by the finger joints;
# the closed pads' face is then half a pad depth plus the bar's radius ahead of the TCP
PUSH_YAW = 0.0
PAD_REACH = 0.018
PUSH_OVERTRAVEL = 0.008
RETREAT_HEIGHT = 0.07


class OpenDrawerExpert(Expert):
    """clear -> approach (above the bar) -> descend -> close -> pull -> release -> retreat."""

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        handle = task.handle_position()
        opening = task.opening()
        # contact with the round bar flickers; fingers closed to the bar's thickness around it also count
        around_bar = abs(p.width() - 2 * HANDLE_RADIUS) < 0.005 and np.linalg.norm(p.ee_pos() - handle) < 0.012
        grasped = p.is_grasped(task.group["handle"]) or around_bar
        if self.phase == "" and opening >= OPEN_THRESHOLD + 0.01:
            self.set_phase("release" if grasped else "retreat")
        elif self.phase in ("", "pull") and not grasped and opening < OPEN_GOAL - 0.01:
            self.set_phase("clear")
        elif self.phase == "" and grasped:
            self.set_phase("pull")
        hover = handle + np.array([0.0, 0.0, APPROACH_CLEARANCE])
        if self.phase == "clear":
            up = max(self.cmd_pos[2], hover[2])
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], up]), width=HANDLE_OPEN_WIDTH)
            if self.at_goal(track=False) and p.width() > HANDLE_OPEN_WIDTH - 0.01:
                self.set_phase("approach")
        if self.phase == "approach":
            goal = hover.copy()
            goal[:2] += self.noise("hover", self.style.waypoint_noise, 2)
            self.set_goal(goal, HANDLE_YAW, HANDLE_OPEN_WIDTH)
            if self.at_goal():
                self.set_phase("descend")
        if self.phase == "descend":
            goal = handle + self.noise("grasp", self.style.fine_noise) * np.array([1.0, 0.3, 0.5])
            self.set_goal(goal, HANDLE_YAW, HANDLE_OPEN_WIDTH, slow=True)
            if self.at_goal(track=False) and abs(p.ee_pos()[2] - goal[2]) < 0.006:
                self.set_phase("close")
        if self.phase == "close":
            self.set_goal(self.cmd_pos, width=0.0)
            if self.phase_steps >= 3:
                self.set_phase("pull" if grasped else "clear")
        if self.phase == "pull":
            # aim at where the handle will be at the goal opening, so the pull stays straight
            goal = handle + np.array([0.0, -(OPEN_GOAL - opening), 0.0])
            self.set_goal(goal, HANDLE_YAW, 0.0, slow=True)
            if opening >= OPEN_GOAL - 0.005:
                self.set_phase("release")
        if self.phase == "release":
            self.set_goal(self.cmd_pos, width=HANDLE_OPEN_WIDTH)
            if self.phase_steps >= 3:
                self.set_phase("retreat")
        if self.phase == "retreat":
            up = np.array([self.cmd_pos[0], self.cmd_pos[1], handle[2] + RETREAT_HEIGHT])
            self.set_goal(np.maximum(up, self.cmd_pos), width=HANDLE_OPEN_WIDTH)

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        return (task.opening() >= OPEN_THRESHOLD and not p.gripper_touching(task.group["handle"])
                and p.ee_pos()[2] > task.handle_position()[2] + 0.04)


class CloseDrawerExpert(Expert):
    """rise -> approach (in front of the bar, fingers closed) -> descend -> push -> retreat."""

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        handle = task.handle_position()
        opening = task.opening()
        if self.phase == "":
            self.set_phase("retreat" if opening <= CLOSE_GOAL + 0.003 else "rise")
        elif self.phase == "push" and p.ee_pos()[1] > handle[1] - 0.005:
            self.set_phase("rise")  # the fingers slipped over or past the bar: come back round
        start = handle + np.array([0.0, -PUSH_STANDOFF, 0.0])
        if self.phase == "rise":
            up = max(self.cmd_pos[2], handle[2] + APPROACH_CLEARANCE)
            # fully open while rising: let go of whatever is held and never pinch the tape on the way up
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], up]), self._push_yaw(), width=MAX_WIDTH)
            if self.at_goal(track=False) and not p.is_grasped(task.group["handle"]):
                self.set_phase("approach")
        if self.phase == "approach":
            goal = start + np.array([0.0, 0.0, APPROACH_CLEARANCE])
            goal[:2] += self.noise("hover", self.style.waypoint_noise, 2) * np.array([1.0, 0.3])
            self.set_goal(goal, self._push_yaw(), width=0.0)
            if self.at_goal():
                self.set_phase("descend")
        if self.phase == "descend":
            goal = start + self.noise("push", self.style.fine_noise) * np.array([1.0, 0.0, 1.0])
            self.set_goal(goal, self._push_yaw(), width=0.0, slow=True)
            if self.at_goal(track=False):
                self.set_phase("push")
        if self.phase == "push":
            # the closed pads' front face (PAD_REACH ahead of the TCP) drives the bar slightly past home
            goal = handle + np.array([0.0, opening - CLOSE_GOAL - PAD_REACH + PUSH_OVERTRAVEL, 0.0])
            self.set_goal(goal, self._push_yaw(), width=0.0, slow=True)
            if opening <= CLOSE_GOAL + 0.003:
                self.set_phase("retreat")
        if self.phase == "retreat":
            back = np.array([self.cmd_pos[0], min(self.cmd_pos[1], handle[1] - PUSH_STANDOFF), self.cmd_pos[2]])
            if abs(self.cmd_pos[1] - back[1]) < 0.003:
                back[2] = max(self.cmd_pos[2], handle[2] + RETREAT_HEIGHT)
            self.set_goal(back, width=0.0)

    def _push_yaw(self) -> float:
        return geometry.nearest_equivalent(PUSH_YAW, self.cmd_yaw, np.pi)

    def done(self) -> bool:
        task, p = self.task, self.task.physics
        touching = p.gripper_touching(task.group["handle"]) or p.gripper_touching(task.group["drawer"])
        return task.opening() <= CLOSED_THRESHOLD and not touching


assert OPEN_GOAL > OPEN_THRESHOLD
