"""A simulated robot implementing :class:`shared.robot.Robot` in-process (no network).

:class:`SimRobot` owns one :class:`sim.env.Env`. Every action of a chunk is validated before
the first is applied, so a bad chunk leaves the sim untouched. A lock serialises access: the
real-time clock and queries may arrive on different threads. The sim service serves these
methods on the bus; :class:`shared.robot.RemoteRobot` is the same interface from elsewhere.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from shared.errors import WireError
from shared.messages import Frame, Observation, Snapshot, StepResult
from shared.robot import Robot
from sim.env import Env
from sim.spec import validate_action

FrameSink = Callable[[Frame], None]
ObservationSink = Callable[[Observation], None]


class SimRobot(Robot):
    """One robot: an Env plus its episode counter and the sinks that publish what happens.

    Episode ids count up from ``first_episode``. A sim service starts them at its start time in
    milliseconds, so a restarted sim never reuses an id the recorder has already closed. Every
    observation also carries the seed its episode was reset with (-1 before the first reset).
    """

    def __init__(self, robot_id: str, env: Env, seed: int = 0,
                 on_frame: FrameSink | None = None, on_observation: ObservationSink | None = None,
                 first_episode: int = 0):
        self.robot_id = robot_id
        self.env = env
        self.next_seed = seed
        self.episode = first_episode - 1
        self.episode_seed = -1
        self.on_frame = on_frame
        self.on_observation = on_observation
        self.lock = threading.RLock()
        self._last_obs: dict[str, Any] | None = None

    # --- conversions ---------------------------------------------------------------------

    def _observation(self, obs: dict[str, Any]) -> Observation:
        return Observation(robot_id=self.robot_id, step=self.env.step_count, time=float(self.env.physics.data.time),
                           cameras=obs["cameras"], state=obs["state"], episode=self.episode,
                           seed=self.episode_seed)

    def _result(self, obs: dict[str, Any], applied: int, done: bool) -> StepResult:
        message = self._observation(obs)
        if self.on_observation is not None:
            self.on_observation(message)
        return StepResult(observation=message, applied=applied, done=done)

    @property
    def started(self) -> bool:
        return self._last_obs is not None

    # --- operations ----------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> StepResult:
        seed = self.next_seed if seed is None else seed
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise WireError(f"seed must be a non-negative integer, got {seed!r}", "args.seed")
        with self.lock:
            obs, _ = self.env.reset(seed=seed)
            self.next_seed = seed + 1
            self.episode += 1
            self.episode_seed = seed
            self._last_obs = obs
            return self._result(obs, 0, False)

    def step(self, actions: np.ndarray, source: str = "policy", segment: int = -1,
             value: float | None = None, stage: int = -1) -> StepResult:
        actions = np.asarray(actions)
        if actions.ndim != 2 or actions.shape[0] == 0:
            raise WireError(f"action chunk must be N x 7 with N >= 1, got shape {actions.shape}", "actions")
        for i, action in enumerate(actions):
            try:
                validate_action(action)
            except ValueError as exc:
                raise WireError(str(exc), f"actions[{i}]") from None
        with self.lock:
            if self._last_obs is None:
                raise RuntimeError(f"robot {self.robot_id} has not been reset: send 'reset' before 'step'")
            obs, applied, done = self._last_obs, 0, False
            for action in actions:
                if self.on_frame is not None:
                    self.on_frame(Frame(observation=self._observation(obs), action=np.asarray(action, np.float32),
                                        source=source, segment=segment, value=value, stage=stage))
                obs, _, _, truncated, _ = self.env.step(action)
                applied += 1
                done = bool(truncated) or self.env.step_count >= self.env.max_steps
                if done:
                    break
            self._last_obs = obs
            return self._result(obs, applied, done)

    def state(self) -> dict[str, Any]:
        with self.lock:
            return {**self.env.privileged_state(), "robot_id": self.robot_id, "episode": self.episode,
                    "seed": self.episode_seed}

    def snapshot(self) -> Snapshot:
        with self.lock:
            return Snapshot(robot_id=self.robot_id,
                            data={"env": self.env.snapshot(), "episode": self.episode, "next_seed": self.next_seed,
                                  "seed": self.episode_seed})

    def restore(self, snapshot: Snapshot) -> StepResult:
        data = snapshot.data
        for key in ("env", "episode", "next_seed"):
            if key not in data:
                raise WireError("snapshot is missing its entry", f"data.{key}")
        with self.lock:
            try:
                self.env.restore(data["env"])
            except (KeyError, ValueError, TypeError) as exc:
                raise WireError(f"snapshot does not fit this sim: {exc}", "data.env") from None
            self.episode, self.next_seed = int(data["episode"]), int(data["next_seed"])
            self.episode_seed = int(data.get("seed", -1))  # a snapshot from before seeds were kept: none
            obs = self.env.observation()
            self._last_obs = obs
            return self._result(obs, 0, False)

    def hold_action(self) -> np.ndarray:
        with self.lock:
            return self.env.hold_action()

    def describe(self) -> dict[str, Any]:
        task = self.env.task
        return {
            "task": task.name,
            "instruction": task.instruction,
            "stages": [{"name": s.name, "primitive": s.primitive, "description": s.description} for s in task.stages],
            "control_hz": 1.0 / self.env.control_dt,
            "max_steps": self.env.max_steps,
            "cameras": list(self.env.cameras),
            "resolution": list(self.env.resolution),
            "action_dim": int(self.env.action_space.shape[0]),
            "action_low": [float(x) for x in self.env.action_space.low],
            "action_high": [float(x) for x in self.env.action_space.high],
            "state_dims": {"proprio": int(self.env.observation_space["state"]["proprio"].shape[0]),
                           "objects": int(self.env.task.objects_dim)},
            "episode": self.episode,
        }
