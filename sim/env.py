"""Gymnasium environment over one task: ``Env("stack3").reset(seed=0)`` then ``step(action)``.

Contracts:

* ``step`` validates the action first (``sim.spec.validate_action``); a bad action raises
  ``ValueError`` and leaves the simulation untouched.
* Stepping is deterministic: the same seed and actions give bit-identical trajectories, and
  ``restore(snapshot())`` followed by the same actions replays them exactly.
* ``reward`` is sparse: 1.0 on the step the task first succeeds, else 0. ``terminated`` is task
  success, ``truncated`` the episode time limit.
* ``privileged_state()`` is ground truth for judges, audits and evaluation -- never a policy input.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from sim import geometry
from sim.monitor import EpisodeMonitor
from sim.physics import Physics
from sim.registry import make_task
from sim.render import CameraRenderer
from sim.scene import build_scene_xml
from sim.spec import (
    ACTION_HIGH,
    ACTION_LOW,
    CAMERA_NAMES,
    DEFAULT_CONTROL_HZ,
    DEFAULT_RESOLUTION,
    MAX_CONTROL_HZ,
    MIN_CONTROL_HZ,
    PHYSICS_TIMESTEP,
    PROPRIO_DIM,
    validate_action,
)
from sim.tasks.base import Task

ENV_SNAPSHOT_VERSION = 1


def _resolution(resolution: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(resolution, int):
        return resolution, resolution
    height, width = resolution
    return int(height), int(width)


class Env(gymnasium.Env):
    """One task, one floating gripper. See the module docstring and ``sim.spec`` for the spaces."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        task: str | Task = "stack3",
        *,
        control_hz: float = DEFAULT_CONTROL_HZ,
        cameras: tuple[str, ...] | list[str] = CAMERA_NAMES,
        resolution: int | tuple[int, int] = DEFAULT_RESOLUTION,
        time_limit_s: float | None = None,
    ) -> None:
        if not MIN_CONTROL_HZ <= control_hz <= MAX_CONTROL_HZ:
            raise ValueError(f"control_hz must be in [{MIN_CONTROL_HZ}, {MAX_CONTROL_HZ}], got {control_hz}")
        unknown = set(cameras) - set(CAMERA_NAMES)
        if unknown:
            raise ValueError(f"unknown cameras {sorted(unknown)}; available: {list(CAMERA_NAMES)}")
        self.task = make_task(task) if isinstance(task, str) else task
        assets, bodies = self.task.mjcf()
        substeps = max(1, round(1.0 / (control_hz * PHYSICS_TIMESTEP)))
        self.physics = Physics(build_scene_xml(self.task.name, bodies, assets, self.task.extra_mjcf()), substeps)
        self.task.bind(self.physics)
        self.control_dt = self.physics.control_dt
        self.time_limit_s = float(time_limit_s if time_limit_s is not None else self.task.time_limit_s)
        self.max_steps = int(round(self.time_limit_s / self.control_dt))
        self.cameras = tuple(cameras)
        self.resolution = _resolution(resolution)
        self._renderer = CameraRenderer(self.physics, self.resolution) if self.cameras else None
        self._cameras_on = True
        self.monitor = EpisodeMonitor(len(self.task.stages))
        self.step_count = 0
        self.episode_seed: int | None = None
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        h, w = self.resolution
        self.observation_space = spaces.Dict({
            "cameras": spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), np.uint8) for c in self.cameras}),
            "state": spaces.Dict({
                "proprio": spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32),
                "objects": spaces.Box(-np.inf, np.inf, (self.task.objects_dim,), np.float32),
            }),
        })

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.episode_seed = seed
        p = self.physics
        mujoco.mj_resetData(p.model, p.data)
        self.task.initialize(self.np_random)
        p.forward()
        # let objects settle onto the table before the first observation
        hold = self.hold_action()
        for _ in range(3):
            p.apply_control(hold[:3], geometry.rotvec_to_quat(hold[3:6]), float(hold[6]))
        p.data.time = 0.0
        self.step_count = 0
        self.task.reset_tracker()
        self.monitor.reset()
        self._update_monitor()
        return self.observation(), self._info()

    def step(self, action: Any):
        a = validate_action(action)
        self.physics.apply_control(a[:3], geometry.rotvec_to_quat(a[3:6]), float(a[6]))
        self.step_count += 1
        was_success = self.monitor.success
        self._update_monitor()
        reward = 1.0 if self.monitor.success and not was_success else 0.0
        truncated = self.step_count >= self.max_steps and not self.monitor.success
        return self.observation(), reward, self.monitor.success, truncated, self._info()

    def render(self) -> np.ndarray:
        camera = self.cameras[0] if self.cameras else "front"
        if self._renderer is None:
            self._renderer = CameraRenderer(self.physics, self.resolution)
        return self._renderer.render(camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ observations
    def proprio(self) -> np.ndarray:
        p = self.physics
        left, right = p.any_pad_contact()
        out = np.empty(PROPRIO_DIM, dtype=np.float32)
        out[0:3] = p.data.site_xpos[p.tcp_site]
        out[3:6] = p.ee_rotvec()
        out[6:] = (p.width(), left, right)
        return out

    def observation(self) -> dict[str, Any]:
        render = self._renderer is not None and self._cameras_on
        cams = {c: self._renderer.render(c) for c in self.cameras} if render else {}
        return {"cameras": cams, "state": {"proprio": self.proprio(), "objects": self.task.objects_state()}}

    @contextmanager
    def cameras_off(self) -> Iterator[None]:
        """Skip rendering inside the block (fast-forwarding to a start state nobody records)."""
        previous, self._cameras_on = self._cameras_on, False
        try:
            yield
        finally:
            self._cameras_on = previous

    def hold_action(self) -> np.ndarray:
        """The action that keeps the gripper where it is commanded now (safe "do nothing")."""
        p = self.physics
        target = p.data.mocap_pos[p.mocap_id]
        rotvec = geometry.quat_to_rotvec(p.data.mocap_quat[p.mocap_id])
        a = np.concatenate([target, rotvec, [p.last_width_command]])
        return np.clip(a, ACTION_LOW, ACTION_HIGH).astype(np.float32)

    # ------------------------------------------------------------------ ground truth
    def _update_monitor(self) -> None:
        predicates = self.task.stage_predicates()
        success = self.task.success(predicates)
        events = self.task.detect_failures(self.step_count, success) if self.step_count else []
        self.monitor.update(predicates, success, events)

    def _info(self) -> dict[str, Any]:
        return {"step": self.step_count, "time": float(self.physics.data.time), "stage": self.monitor.stage_index}

    def privileged_state(self) -> dict[str, Any]:
        """Ground truth: stage predicates, current stage, progress, success and failure events.

        ``progress`` is ``progress_count / n_stages``; see ``sim.monitor`` for both progress notions.
        """
        m = self.monitor
        n = len(self.task.stages)
        return {
            "task": self.task.name,
            "step": self.step_count,
            "time": float(self.physics.data.time),
            "stages": [s.name for s in self.task.stages],
            "stage_predicates": list(m.predicates),
            "stage_index": m.stage_index,
            "stage": self.task.stages[m.stage_index].name if m.stage_index < n else None,
            "progress_count": m.progress_count,
            "progress": m.progress_count / n,
            "progress_count_before_failure": m.progress_count_before_failure,
            "success": m.success,
            "failure_events": [dict(e) for e in m.failure_events],
        }

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> dict[str, Any]:
        """Everything needed to continue exactly from here: physics, task tracker, monitor, RNG."""
        return {
            "version": ENV_SNAPSHOT_VERSION,
            "task": self.task.name,
            "physics": self.physics.snapshot(),
            "tracker": _plain(self.task.tracker),
            "monitor": self.monitor.state(),
            "step_count": self.step_count,
            "episode_seed": self.episode_seed,
            "rng": _rng_state(self.np_random),
        }

    def restore(self, snap: dict[str, Any]) -> None:
        if snap.get("version") != ENV_SNAPSHOT_VERSION:
            raise ValueError(f"env snapshot version {snap.get('version')!r} != {ENV_SNAPSHOT_VERSION}")
        if snap.get("task") != self.task.name:
            raise ValueError(f"snapshot is of task {snap.get('task')!r}, this env runs {self.task.name!r}")
        self.physics.restore(snap["physics"])
        self.task.tracker = _plain(snap["tracker"])
        self.monitor.load(snap["monitor"])
        self.step_count = int(snap["step_count"])
        self.episode_seed = snap["episode_seed"]
        self.np_random = _rng_from_state(snap["rng"])


def _plain(value: Any) -> Any:
    """Deep copy into msgpack-friendly plain types (dict / list / float / int / bool / str)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _rng_state(rng: np.random.Generator) -> dict[str, Any]:
    # PCG64's 128-bit integers do not fit msgpack ints, so they travel as decimal strings
    state = rng.bit_generator.state
    inner = state["state"]
    return {
        "bit_generator": state["bit_generator"],
        "state": str(inner["state"]),
        "inc": str(inner["inc"]),
        "has_uint32": int(state["has_uint32"]),
        "uinteger": int(state["uinteger"]),
    }


def _rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    if state["bit_generator"] != "PCG64":
        raise ValueError(f"unsupported RNG {state['bit_generator']!r}")
    bit_gen = np.random.PCG64()
    bit_gen.state = {
        "bit_generator": "PCG64",
        "state": {"state": int(state["state"]), "inc": int(state["inc"])},
        "has_uint32": int(state["has_uint32"]),
        "uinteger": int(state["uinteger"]),
    }
    return np.random.Generator(bit_gen)
