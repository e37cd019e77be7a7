"""The shooter service: rollouts on one robot, on request, with every decision on the bus.

Queries at ``srv/shooter/<robot>/<op>``:

* ``collect`` — Command{seeds, round, dataset, kind="shooting", shoot=True, params}: one rollout
  per seed through :class:`ShootingLoop`; replies with each rollout's summary. Events go to the
  robot's ``events`` key (the recorder turns them and the sim's frames into datasets).
* ``evaluate`` — Command{seeds, n_exec}: the task policy alone, scored by the sim's ground truth;
  replies with success / progress estimates (bootstrap 95 % CIs) and per-episode outcomes.

``params`` (:meth:`ShootingParams.to_wire`) and ``n_exec`` are the job's: a run started against
a stack it did not launch (``skillshot improve --connect``) collects by its own recorded settings,
not by whatever the shooter was started with. Without them the shooter's config applies.

Requests run one at a time on a worker thread; a client waits with its own timeout. A service
that dies mid-rollout ends that rollout as ``failed-infrastructure`` and the next one runs.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from services.judge.client import JudgeClient
from services.serving.clients import PolicyClient, SkillLibraryClient, ValueClient
from services.shooter.config import ShooterConfig
from services.shooter.evaluate import evaluate
from services.shooter.loop import RolloutResult, ShootingLoop, ShootingParams
from shared.errors import BusError
from shared.messages import Command, EpisodeEvent, Reply
from shared.robot import RemoteRobot
from shared.service import Service

log = logging.getLogger("skillshot.shooter")


def _seeds(command: Command) -> list[int]:
    seeds = command.args.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ValueError(f"args.seeds must be a non-empty list of non-negative ints, got {seeds!r}")
    return seeds


def loop_params(command: Command, config: ShooterConfig, shoot: bool) -> ShootingParams:
    """The loop parameters of one ``collect``: the request's ``params`` if it brings them, else the config's."""
    given = command.args.get("params")
    return config.params(shoot) if given is None else ShootingParams.from_wire(given, shoot)


class ShooterService(Service):
    role = "shooter"
    config: ShooterConfig

    def setup(self) -> None:
        cfg, bus = self.config, self.bus
        self.robot = RemoteRobot(bus, cfg.instance, cfg.sim_timeout_s)
        self.policy = PolicyClient(bus, bus.keys.policy(cfg.task), timeout=cfg.model_timeout_s)
        self.critic = ValueClient(bus, cfg.task, timeout=cfg.model_timeout_s)
        self.skills = SkillLibraryClient(bus, cfg.skills_instance, timeout=cfg.model_timeout_s)
        self.judge = JudgeClient(bus, timeout=cfg.judge_timeout_s)
        self.events = bus.publisher(bus.keys.events(cfg.instance), lossless=True, express=False)
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shooter")
        self.rollouts = 0
        self._task_spec: tuple[str, list[str]] | None = None
        key = lambda op: bus.keys.service_op(self.role, cfg.instance, op)  # noqa: E731
        bus.serve(key("collect"), self.collect, Command, self.role, executor=self.worker)
        bus.serve(key("evaluate"), self.evaluate, Command, self.role, executor=self.worker)

    def _emit(self, kind: str, episode: int, step: int, data: dict[str, Any]) -> None:
        self.events.put(EpisodeEvent(robot_id=self.config.instance, episode=episode, step=step, kind=kind,
                                     data=data))

    def _instruction(self) -> tuple[str, list[str]]:
        """The task's instruction and stage names (asked once: a restarted sim runs the same task)."""
        if self._task_spec is None:
            spec = self.robot.describe()
            self._task_spec = spec["instruction"], [s["name"] for s in spec["stages"]]
        return self._task_spec

    def collect(self, command: Command) -> Reply:
        seeds = _seeds(command)
        shoot = bool(command.args.get("shoot", True))
        try:
            instruction, stages = self._instruction()
        except BusError as exc:  # the sim is down: every rollout fails as infrastructure, the job goes on
            error = f"{type(exc).__name__}: {exc}"
            log.error("collect: cannot describe robot %s: %s", self.config.instance, error)
            return Reply(data={"rollouts": [RolloutResult(seed=s, episode=-1, status="failed-infrastructure", steps=0,
                                                          judge_complete=False, error=error).summary()
                                            for s in seeds]})
        loop = ShootingLoop(self.robot, self.policy, self.critic if shoot else None, self.skills if shoot else None,
                            self.judge, loop_params(command, self.config, shoot), self._emit, instruction, stages)
        results = []
        for seed in seeds:
            # a robot that is restarting gets up to sim_timeout_s to come back before this rollout
            # fails as infrastructure (a dead one is still reported within that bounded time)
            self.robot.wait_available(self.config.sim_timeout_s)
            result = loop.run(seed, kind=command.args.get("kind", "shooting"),
                              round_index=int(command.args.get("round", 0)),
                              dataset=str(command.args.get("dataset", "default")),
                              checkpoint=self.policy.last_checkpoint)
            self.rollouts += 1
            log.info("rollout seed %d: %s, %d steps, %d trigger(s), %d accepted repair(s)", seed, result.status,
                     result.steps, result.triggers, len(result.accepted_segments))
            results.append(result.summary())
        return Reply(data={"rollouts": results})

    def evaluate(self, command: Command) -> Reply:
        seeds = _seeds(command)
        instruction, _ = self._instruction()
        n_exec = command.args.get("n_exec", self.config.n_exec)
        if isinstance(n_exec, bool) or not isinstance(n_exec, int) or n_exec < 1:
            raise ValueError(f"args.n_exec must be a positive int, got {n_exec!r}")
        evaluation = evaluate(self.robot, self.policy, instruction, seeds, n_exec)
        return Reply(data={**evaluation.as_dict(), "checkpoint": self.policy.last_checkpoint})

    def describe(self) -> dict[str, Any]:
        return {"robot": self.config.instance, "task": self.config.task, "rollouts": self.rollouts,
                "params": {k: getattr(self.config, k) for k in ("n_exec", "tau", "consecutive_ok",
                                                                 "max_skill_actions", "max_retries")}}

    def close(self) -> None:
        self.worker.shutdown(wait=False, cancel_futures=True)
