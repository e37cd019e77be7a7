"""Closed-loop scripted controllers with human-like variation.

An ``Expert`` acts for one stage: every ``act()`` reads the current simulation state, decides its
phase afresh where the state demands it (a slipped cube sends a place back to re-grasping), and
moves a commanded pose toward that phase's goal at a per-episode speed. It can therefore start in
any state, including a failing policy's. Variation (speed, waypoint noise, hesitations) is drawn
from the expert's own seeded RNG, so a demo is reproducible from its seed.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from sim import geometry
from sim.spec import ACTION_HIGH, ACTION_LOW, MAX_WIDTH
from sim.tasks.base import Stage, Task

GOAL_TOLERANCE = 0.002  # m: the commanded pose counts as at the goal
YAW_TOLERANCE = 0.03  # rad
TRACKING_TOLERANCE = 0.02  # m: the real EE must also be this close before a phase ends


@dataclass(frozen=True)
class Style:
    """One demonstrator's manner for one episode."""

    speed: float  # m/s cruise speed of the commanded pose
    slow_factor: float  # fraction of cruise speed for fine approach / placing
    yaw_speed: float  # rad/s
    waypoint_noise: float  # m, std of the noise on coarse waypoints (hover, carry)
    fine_noise: float  # m, std of the noise on grasp / release points
    hesitation_prob: float  # chance of pausing when a phase starts
    max_hesitation_steps: int

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Style:
        return cls(
            speed=float(rng.uniform(0.16, 0.3)),
            slow_factor=float(rng.uniform(0.35, 0.6)),
            yaw_speed=float(rng.uniform(1.2, 2.2)),
            waypoint_noise=float(rng.uniform(0.003, 0.01)),
            fine_noise=float(rng.uniform(0.0005, 0.002)),
            hesitation_prob=float(rng.uniform(0.1, 0.35)),
            max_hesitation_steps=int(rng.integers(1, 4)),
        )


class Expert(ABC):
    """Scripted controller for one stage. Subclasses implement ``plan`` (set the goal) and ``done``."""

    def __init__(self, task: Task, stage: Stage, rng: np.random.Generator, style: Style | None = None) -> None:
        self.task = task
        self.stage = stage
        self.rng = rng
        self.style = style or Style.sample(rng)
        p = task.physics
        self.dt = p.control_dt
        self.cmd_pos = p.data.mocap_pos[p.mocap_id].copy()
        self.cmd_yaw = _yaw_of(p.data.mocap_quat[p.mocap_id])
        self.cmd_width = float(p.last_width_command)
        self.goal_pos = self.cmd_pos.copy()
        self.goal_yaw = self.cmd_yaw
        self.goal_width = self.cmd_width
        self.speed = self.style.speed
        self.phase = ""
        self.phase_steps = 0
        self._pause = 0
        self._noise: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------ subclass API
    @abstractmethod
    def plan(self) -> None:
        """Read the state, update ``phase`` via ``set_phase`` and the goal via ``set_goal``."""

    @abstractmethod
    def done(self) -> bool:
        """The stage is achieved and the gripper is clear: hand control back."""

    # ------------------------------------------------------------ helpers
    def set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.phase_steps = 0
            self._noise.clear()
            if self.rng.random() < self.style.hesitation_prob:
                self._pause = int(self.rng.integers(1, self.style.max_hesitation_steps + 1))

    def noise(self, key: str, scale: float, dims: int = 3) -> np.ndarray:
        """Noise fixed for the current phase (a human aims at one slightly-off point, not a jittery one)."""
        if key not in self._noise:
            self._noise[key] = self.rng.normal(0.0, scale, size=dims)
        return self._noise[key]

    def set_goal(self, pos: np.ndarray, yaw: float | None = None, width: float | None = None,
                 slow: bool = False) -> None:
        self.goal_pos = np.clip(np.asarray(pos, dtype=np.float64), ACTION_LOW[:3], ACTION_HIGH[:3])
        if yaw is not None:
            self.goal_yaw = yaw
        if width is not None:
            self.goal_width = float(np.clip(width, 0.0, MAX_WIDTH))
        self.speed = self.style.speed * (self.style.slow_factor if slow else 1.0)

    def at_goal(self, track: bool = True) -> bool:
        """The command reached the goal (and, if ``track``, the real gripper followed it)."""
        if np.linalg.norm(self.goal_pos - self.cmd_pos) > GOAL_TOLERANCE:
            return False
        if abs(geometry.wrap_angle(self.goal_yaw - self.cmd_yaw)) > YAW_TOLERANCE:
            return False
        return not track or np.linalg.norm(self.task.physics.ee_pos() - self.cmd_pos) < TRACKING_TOLERANCE

    # ------------------------------------------------------------ the control step
    def act(self) -> np.ndarray:
        """Action for the current state (float32[7], always within the action bounds)."""
        if self._pause > 0:
            self._pause -= 1
        else:
            self.plan()
            self.phase_steps += 1
            self._advance()
        action = np.concatenate([self.cmd_pos, self.command_rotvec(), [self.cmd_width]])
        return np.clip(action, ACTION_LOW, ACTION_HIGH).astype(np.float32)

    def command_rotvec(self) -> np.ndarray:
        """Orientation of the commanded pose: top-down at ``cmd_yaw`` (experts that tilt override this)."""
        return np.array([0.0, 0.0, geometry.wrap_angle(self.cmd_yaw)])

    def _advance(self) -> None:
        delta = self.goal_pos - self.cmd_pos
        dist = float(np.linalg.norm(delta))
        step = self.speed * self.dt
        self.cmd_pos = self.goal_pos.copy() if dist <= step else self.cmd_pos + delta * (step / dist)
        dyaw = geometry.wrap_angle(self.goal_yaw - self.cmd_yaw)
        max_yaw = self.style.yaw_speed * self.dt
        self.cmd_yaw = geometry.wrap_angle(self.cmd_yaw + float(np.clip(dyaw, -max_yaw, max_yaw)))
        self.cmd_width = self.goal_width  # the fingers have their own speed limit


def _yaw_of(quat: np.ndarray) -> float:
    """Yaw of the jaw axis (gripper x) projected on the table plane."""
    x_axis = geometry.quat_to_mat(quat)[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))
