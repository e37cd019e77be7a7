"""Wipe expert: carry the held sponge into the bowl, press it on the floor and scrub until clean.

Closed loop on the task's marker state: each step it heads for the dirty marker nearest the sponge
(with a per-marker aiming error, so no two demonstrators scrub the same path), pressing the sponge
``PRESS_DEPTH`` into the floor. A dropped sponge is picked up again (the place expert's re-grasp).
Task hooks it uses (``SpongeWiping``): ``bowl_center``, ``marker_positions``, ``wiped``,
``wipe_surface_height``, ``sponge.bottom``, ``stage_done``.
"""

from __future__ import annotations

import numpy as np

from sim import geometry
from sim.experts.pick_place import PlaceExpert
from sim.tasks.sponge_wiping import BOWL_WALL_HEIGHT

PRESS_DEPTH = 0.004  # m the commanded sponge bottom goes below the bowl floor while wiping
RIM_CLEARANCE = 0.02  # m above the bowl's rim the sponge's bottom goes before the stage hands over
AIM_NOISE_FACTOR = 4.0  # per-marker aiming error, in units of the style's fine noise
PULL = 0.01  # m the sponge's centre stops short of an outer marker, toward the bowl's middle
MARKER_PATIENCE = 25  # control steps on one marker before it is skipped


class WipeExpert(PlaceExpert):
    """Phases: regrasp (if not held) -> carry (over the bowl) -> lower -> wipe -> lift."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._marker, self._marker_steps = -1, 0
        self._skipped: set[int] = set()

    def plan(self) -> None:
        task, p = self.task, self.task.physics
        group = task.group[self.stage.target]
        grasped = p.is_grasped(group)
        clean = task.stage_done(self.stage)
        if self.phase == "" or (self.phase in ("carry", "lower", "wipe") and not grasped):
            self.set_phase("lift" if clean and grasped else "carry" if grasped else "regrasp")
        elif self.phase in ("lower", "wipe") and clean:
            self.set_phase("lift")
        elif self.phase == "lift" and not clean and grasped:
            self.set_phase("carry")
        if self.phase == "regrasp":
            self._regrasp()
            return
        ee = p.ee_pos()
        offset = ee - task.object_position(self.stage.target)  # where the sponge hangs from the TCP
        bowl = task.bowl_center()
        floor = task.wipe_surface_height()
        press_z = ee[2] + (floor - PRESS_DEPTH - task.sponge.bottom())
        if self.phase == "carry":
            goal = np.array([bowl[0] + offset[0], bowl[1] + offset[1], task.travel_height()])
            goal[:2] += self.noise("carry", self.style.waypoint_noise, 2) * 0.5
            self.set_goal(goal, width=0.0)
            if self.at_goal():
                self.set_phase("lower")
        if self.phase == "lower":
            goal = np.array([self.cmd_pos[0], self.cmd_pos[1], min(press_z, self.cmd_pos[2])])
            self.set_goal(goal, width=0.0, slow=True)
            if p.touching(group, task.group["bowl"]) or task.sponge.bottom() < floor + 0.002:
                self.set_phase("wipe")
        if self.phase == "wipe":
            centre, yaw = self._wipe_aim(ee[:2] - offset[:2])
            self.set_goal(np.array([centre[0] + offset[0], centre[1] + offset[1], press_z]), yaw, 0.0, slow=True)
        if self.phase == "lift":
            up = floor + BOWL_WALL_HEIGHT + RIM_CLEARANCE + 0.05
            self.set_goal(np.array([self.cmd_pos[0], self.cmd_pos[1], max(up, self.cmd_pos[2])]), width=0.0)

    def _wipe_aim(self, centre: np.ndarray) -> tuple[np.ndarray, float]:
        """(where the sponge's centre should go, gripper yaw) to bring the nearest dirty marker under it.

        The centre stops ``PULL`` short of the marker toward the bowl's middle and the sponge turns
        its short side to the wall, so its footprint covers the marker without hitting the wall. A
        marker worked on for ``MARKER_PATIENCE`` steps without being wiped is skipped for a while.
        """
        task = self.task
        bowl = task.bowl_center()[:2]
        markers = task.marker_positions()[:, :2]
        dirty = [k for k in np.flatnonzero(~task.wiped()) if k not in self._skipped]
        if not dirty:
            self._skipped.clear()
            return centre, self.cmd_yaw
        k = int(dirty[int(np.argmin(np.linalg.norm(markers[dirty] - centre, axis=1)))])
        if k != self._marker:
            self._marker, self._marker_steps = k, 0
        self._marker_steps += 1
        if self._marker_steps > MARKER_PATIENCE:
            self._skipped.add(k)
        rel = markers[k] - bowl
        radius = float(np.linalg.norm(rel))
        yaw = self.cmd_yaw
        if radius > 1e-3:
            yaw = geometry.nearest_equivalent(float(np.arctan2(rel[1], rel[0])), self.cmd_yaw, np.pi)
        aim = bowl + rel * (max(0.0, radius - PULL) / max(radius, 1e-9))
        return aim + self.noise(f"marker{k}", self.style.fine_noise * AIM_NOISE_FACTOR, 2), yaw

    def done(self) -> bool:
        task = self.task
        rim = task.wipe_surface_height() + BOWL_WALL_HEIGHT + RIM_CLEARANCE
        return task.stage_done(self.stage) and task.sponge.bottom() > rim
