"""The sim service: a :class:`SimRobot` on the bus.

Queries (``skillshot/<run>/robot/<id>/sim/<op>``): ``reset`` (Command{seed}) and ``step``
(StepRequest) reply with a StepResult; ``state`` replies with privileged ground truth;
``snapshot`` / ``restore`` move a Snapshot. Every tick publishes the observation (latest-only
camera stream) and, if enabled, the executed Frame (lossless, for the recorder).

In real-time mode a clock applies actions received on the action key at ``control_hz``; a new
chunk replaces what is left of the previous one. If no action arrives for ``hold_after_s`` the
robot holds its commanded pose and says so with a ``hold`` event.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from services.sim.config import SimConfig
from services.sim.robot import SimRobot
from shared.messages import ActionChunk, Command, EpisodeEvent, Reply, Snapshot, StepRequest, StepResult
from shared.service import Service
from sim.env import Env

log = logging.getLogger("skillshot.sim")


class SimService(Service):
    role = "sim"
    config: SimConfig

    def setup(self) -> None:
        cfg, bus, robot_id = self.config, self.bus, self.config.instance
        # One thread owns the Env: its OpenGL context is bound to the thread that created it.
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim")
        env = self.worker.submit(Env, cfg.task, control_hz=cfg.control_hz, cameras=cfg.cameras,
                                 resolution=cfg.resolution).result()
        obs_pub = bus.publisher(bus.keys.obs(robot_id), lossless=False)
        frame_pub = bus.publisher(bus.keys.frames(robot_id), lossless=True, express=False) \
            if cfg.publish_frames else None
        self.events = bus.publisher(bus.keys.events(robot_id), lossless=True)
        self.robot = SimRobot(robot_id, env, seed=cfg.seed, on_observation=obs_pub.put,
                              on_frame=frame_pub.put if frame_pub else None,
                              first_episode=int(time.time() * 1000))
        robot = self.robot
        ops = {
            "reset": (self._reset, Command),
            "state": (lambda _cmd: Reply(data=robot.state()), Command),
            "snapshot": (lambda _cmd: robot.snapshot(), Command),
            "restore": (robot.restore, Snapshot),
        }
        if cfg.sim_mode == "lockstep":
            ops["step"] = (lambda r: robot.step(r.actions, r.source, r.segment, r.value, r.stage), StepRequest)
        for op, (handler, request_type) in ops.items():
            bus.serve(bus.keys.sim(robot_id, op), handler, request_type, "sim", executor=self.worker)
        self._stop = threading.Event()
        self._clock: threading.Thread | None = None
        if cfg.sim_mode == "realtime":
            self._pending: collections.deque = collections.deque()
            self._pending_source = "policy"
            self._last_action = time.monotonic()
            self._pending_lock = threading.Lock()
            bus.on_message(bus.keys.action(robot_id), ActionChunk, self._on_actions)
            self._clock = threading.Thread(target=self._run_clock, name="sim-clock", daemon=True)
            self._clock.start()

    def _reset(self, command: Command) -> StepResult:
        result = self.robot.reset(command.args.get("seed"))
        if self.config.sim_mode == "realtime":
            with self._pending_lock:  # a new episode: drop old actions, restart the hold timer
                self._pending.clear()
                self._last_action = time.monotonic()
        return result

    def _on_actions(self, chunk: ActionChunk) -> None:
        with self._pending_lock:
            self._pending = collections.deque(chunk.actions)
            self._pending_source = chunk.source
            self._last_action = time.monotonic()

    def _next_action(self) -> tuple[np.ndarray | None, str]:
        with self._pending_lock:
            if self._pending:
                return np.asarray(self._pending.popleft(), np.float32), self._pending_source
            idle = time.monotonic() - self._last_action
        return (None, "hold") if idle > self.config.hold_after_s else (None, "")

    def _run_clock(self) -> None:
        period = 1.0 / self.config.control_hz
        deadline = time.monotonic()
        holding = False
        while not self._stop.is_set():
            deadline += period
            if self.robot.started:
                action, source = self._next_action()
                if action is None and source == "hold":
                    if not holding:
                        holding = True
                        log.warning("no actions for %.2f s: holding position", self.config.hold_after_s)
                        self._event("hold", {"reason": f"no actions for {self.config.hold_after_s} s"})
                    action = self.worker.submit(self.robot.hold_action).result()
                elif action is not None:
                    holding = False
                if action is not None:
                    try:
                        self.worker.submit(self.robot.step, action[None], source).result()
                    except Exception as exc:  # a bad action must not stop the clock
                        log.error("rejected action: %s", exc)
                        self._event("note", {"rejected_action": str(exc)})
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                deadline = time.monotonic()  # overran: do not try to catch up in a burst

    def _event(self, kind: str, data: dict[str, Any]) -> None:
        self.events.put(EpisodeEvent(robot_id=self.config.instance, episode=max(self.robot.episode, -1),
                                     step=self.robot.env.step_count, kind=kind, data=data))

    def describe(self) -> dict[str, Any]:
        return {"robot": self.robot.describe(), "sim_mode": self.config.sim_mode}

    def close(self) -> None:
        self._stop.set()
        if self._clock is not None:
            self._clock.join(timeout=2.0)
        self.worker.submit(self.robot.env.close).result()
        self.worker.shutdown(wait=True, cancel_futures=True)
