"""The experiment as resumable phases over a running stack.

Phases (each recorded in ``<out>/state.json`` when it finishes, so a crash or Ctrl-C resumes at
the last finished one): expert demos D_0 and skill demos → initial policy and skill library →
labelled rollouts → value model (then frozen) → unaided evaluation of the initial policy →
K rounds of collect (shooter) → retain + update (trainer: fine-tune from the previous
checkpoint on D_0 ∪ R_0 … R_k) → evaluate. Training and serving happen in the stack's
trainer and model servers; checkpoints reach the servers as latched announcements.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from services.improve import initial
from services.improve.config import SETTINGS_BEFORE_THEY_EXISTED, ImproveConfig
from services.improve.robots import merge_collected, merge_evaluations, missing_robot_services, on_robots
from services.trainer.data import DataPart
from services.trainer.jobs import TrainJob
from shared.bus import Bus
from shared.messages import CheckpointAnnouncement, Command, EpisodeEvent, Reply

LONG_S = 6 * 3600.0  # a phase request may run long; the services' own timeouts bound every step inside it


# Settings a resumed run may change: they do not alter what the finished phases produced.
RESUMABLE_CHANGES = frozenset({"rounds", "out", "port", "threads", "robots"})


def collect_command(cfg: ImproveConfig, k: int) -> Command:
    """Round k's shooting rollouts, with the run's loop parameters: a shooter this run did not start
    (``--connect``) collects by them, not by its own."""
    return Command(name="collect", args={"seeds": cfg.seeds("collect", cfg.n_rollouts, k), "round": k,
                                         "dataset": f"round-{k}", "params": cfg.shooting().to_wire()})


def update_mix(cfg: ImproveConfig, d0: Path, rounds: list[list[Path]]) -> tuple[DataPart, ...]:
    """A round's update data: D_0 whole and the retained repairs of each dataset in ``rounds`` (R_0 ... R_k, one
    list of robot datasets per round; one without an ``info.json``, a robot that recorded nothing, is left out),
    each repair window drawn ``cfg.repair_weight`` times as often as a D_0 window."""
    return (DataPart(str(d0)),) + tuple(DataPart(str(path), take="repairs", weight=cfg.repair_weight)
                                        for paths in rounds for path in paths
                                        if (path / "meta" / "info.json").exists())


def evaluate_command(cfg: ImproveConfig) -> Command:
    """The unaided evaluation on the run's evaluation seeds, executing as many actions per chunk as it collects."""
    return Command(name="evaluate", args={"seeds": cfg.seeds("eval", cfg.n_eval), "n_exec": cfg.shooting().n_exec})


class SettingsMismatch(ValueError):
    """A run directory resumed with settings other than the ones it was started with."""


class StackIncomplete(RuntimeError):
    """The stack lacks a robot the run collects with (``--robots N`` needs sims and shooters r0 .. r{N-1})."""


class StackMismatch(RuntimeError):
    """A server of the stack runs with other settings than the run's (a chunk server's noise scale)."""


class State:
    """``state.json``: what finished, atomically rewritten after every phase."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"phases": {}, "rounds": []}

    def adopt(self, config: dict[str, Any]) -> None:
        """Record the run's settings, or refuse a resume whose settings differ from the recorded ones
        (finished phases and rounds would silently mix two experiments)."""
        recorded = self.data.get("config")
        if recorded is None:
            self.data["config"] = config
            self.save()
            return
        recorded = {**SETTINGS_BEFORE_THEY_EXISTED, **recorded}
        changed = {k: (recorded.get(k), v) for k, v in config.items()
                   if k not in RESUMABLE_CHANGES and recorded.get(k) != v}
        if changed:
            listed = ", ".join(f"{k} {old!r} -> {new!r}" for k, (old, new) in sorted(changed.items()))
            raise SettingsMismatch(f"{self.path} was started with other settings ({listed}): resume with the "
                                   f"same settings, or give a new --out")

    def done(self, phase: str) -> dict[str, Any] | None:
        return self.data["phases"].get(phase)

    def finish(self, phase: str, result: dict[str, Any]) -> dict[str, Any]:
        self.data["phases"][phase] = result
        self.save()
        return result

    def save(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=2))
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        tmp.replace(self.path)


class Experiment:
    """Drives one :class:`ImproveConfig` against a stack reachable through ``bus``."""

    def __init__(self, config: ImproveConfig, bus: Bus, say: Callable[[str], None] = print):
        self.cfg, self.bus, self.say = config, bus, say
        self.root = config.root
        self.state = State(self.root / "state.json")
        self.cameras: tuple[str, ...] = () if config.obs_mode == "state" else ("front", "wrist")
        keys = bus.keys
        op = lambda role, instance, name, timeout=LONG_S: bus.client(  # noqa: E731
            keys.service_op(role, instance, name), Reply, role, timeout)
        self.trainer = op("trainer", "0", "train")
        self.robots = config.robot_ids
        self.collect_clients = {r: op("shooter", r, "collect").call for r in self.robots}
        self.evaluate_clients = {r: op("shooter", r, "evaluate").call for r in self.robots}
        self.flush = op("recorder", "0", "flush", 120.0)
        self.info = {role: op(role, "0", "info", 10.0) for role in ("policy", "skills", "value")}
        self.announcers: dict[str, Any] = {}
        self.events: list[EpisodeEvent] = []
        self._events_lock = threading.Lock()
        for robot in self.robots:
            bus.on_message(keys.events(robot), EpisodeEvent, self._on_event)
        self._bar: tqdm | None = None

    # --- plumbing --------------------------------------------------------------------------

    def _on_event(self, event: EpisodeEvent) -> None:
        """On Zenoh's callback thread: every robot's events arrive here, concurrently."""
        with self._events_lock:
            self.events.append(event)
            bar = self._bar
            if bar is not None and event.kind in ("episode_end", "discard"):
                bar.update(1)

    def _timed(self, phase: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        finished = self.state.done(phase)
        if finished is not None:
            return finished
        self.say(f"[{phase}] ...")
        started = time.monotonic()
        result = fn()
        result["wall_s"] = round(time.monotonic() - started, 2)
        self.state.finish(phase, result)  # saved before it is announced: "done" means on disk
        self.say(f"[{phase}] done in {result['wall_s']:.1f} s")
        return result

    def _announce(self, model: str, checkpoint: dict[str, Any]) -> None:
        if model not in self.announcers:
            self.announcers[model] = self.bus.latched_publisher(self.bus.keys.checkpoint(model))
        self.announcers[model].put(CheckpointAnnouncement(model=model, checkpoint_id=checkpoint["checkpoint_id"],
                                                          path=checkpoint["path"]))

    def _train(self, job: TrainJob) -> dict[str, Any]:
        return self.trainer.call(Command(name="train", args=job.to_dict())).data

    def _wait_loaded(self, role: str, checkpoint_id: str, timeout: float = 120.0) -> None:
        """Until the ``role`` server (policy, skills, value) serves the announced checkpoint."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.info[role].call(Command(name="info")).data.get("checkpoint") == checkpoint_id:
                return
            time.sleep(0.2)
        raise TimeoutError(f"the {role} server did not load checkpoint {checkpoint_id} within {timeout:.0f} s")

    def _with_bar(self, desc: str, total: int, call: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        bar = tqdm(total=total, desc=desc, unit="ep")
        with self._events_lock:
            self._bar = bar
        try:
            return call()
        finally:
            with self._events_lock:
                self._bar = None
            bar.close()

    def _path(self, name: str) -> Path:
        """Initial data (D_0, skill demos, labelled rollouts) beside the recorder's rounds.

        Everything a trainer reads lies under ``<out>/datasets`` and ``<out>/checkpoints``, the two
        volumes every container of compose.yaml mounts: ``--out /data`` runs on a containerised stack.
        """
        return self.root / "datasets" / self.bus.keys.run_id / "initial" / name

    # --- phases ----------------------------------------------------------------------------

    def check_robots(self, timeout: float = 5.0) -> None:
        """Raise :class:`StackIncomplete` naming every robot service of the run not live within ``timeout`` s."""
        missing = missing_robot_services(self.bus.alive, self.robots, timeout)
        if missing:
            raise StackIncomplete(f"the stack has no live {', '.join(missing)}: a run with robots {len(self.robots)} "
                                  f"needs a sim and a shooter for each of {', '.join(self.robots)}")

    def check_sampling(self) -> None:
        """Raise :class:`StackMismatch` if the policy or skills server samples at another noise scale than the
        run's (a stack started by hand or for another run): its rollouts and evaluations would not be this run's."""
        wanted = {"policy": (self.cfg.n_policy_noise_scale, "--policy-noise-scale"),
                  "skills": (self.cfg.n_skill_noise_scale, "--skill-noise-scale")}
        for role, (scale, option) in wanted.items():
            served = self.info[role].call(Command(name="info")).data.get("noise_scale", 1.0)
            if served != scale:
                raise StackMismatch(f"the stack's {role} server samples at noise_scale {served}, this run at {scale}: "
                                    f"restart it with --noise-scale {scale}, or run with {option} {served}")

    def run(self) -> dict[str, Any]:
        cfg = self.cfg
        self.check_robots()
        self.check_sampling()
        self.root.mkdir(parents=True, exist_ok=True)
        self.state.adopt(cfg.recorded())
        d0 = self._path("d0")
        self._timed("demos", lambda: {"path": str(initial.expert_demos(
            cfg.task, d0, cfg.n_demos, cfg.seeds("demos", 1)[0], self.cameras, workers=cfg.threads))})
        library = self._timed("skill_demos", lambda: {"path": str(self._path("skills")), "skills": initial.skill_demos(
            cfg.task, self._path("skills"), cfg.skill_demos, cfg.seeds("skill_demos", 1)[0], self.cameras,
            cfg.skill_action_noise, cfg.skill_hold_steps, workers=cfg.threads)})["skills"]
        model = {"obs_mode": cfg.obs_mode}
        policy = self._timed("policy0", lambda: self._train(TrainJob(
            kind="policy", data=(DataPart(str(d0)),), out=str(self.root / "checkpoints"), model=cfg.policy_model(),
            train=cfg.training(cfg.n_policy_steps))))
        skills = self._timed("skills", lambda: self._train(TrainJob(
            kind="skill", data=(DataPart(str(self._path("skills"))),), out=str(self.root / "checkpoints"),
            model={**model, "masked_proprio": cfg.skill_masked_proprio}, skills=library, per_skill=cfg.per_skill,
            skill_inputs=cfg.skill_inputs(library),
            train=cfg.training(cfg.skill_steps))))
        labelled = self._path("labelled")
        n_train = max(1, (2 * cfg.labelled_rollouts) // 3)
        self._timed("labelled", lambda: {"path": str(initial.labelled_rollouts(
            cfg.task, policy["path"], labelled, cfg.seeds("labelled", cfg.labelled_rollouts), self.cameras,
            cfg.n_policy_exec, cfg.n_policy_noise_scale)),
            "train_episodes": n_train})
        value = self._timed("value", lambda: self._train_value(labelled, n_train, model))
        self._announce("skills", skills)
        self._announce(f"value/{cfg.task}", value)
        current = self.state.data["rounds"][-1]["update"] if self.state.data["rounds"] else policy
        self._announce(f"policy/{cfg.task}", current)
        for role, checkpoint in (("skills", skills), ("value", value), ("policy", current)):
            self._wait_loaded(role, checkpoint["checkpoint_id"])
        self._timed("eval0", lambda: self._evaluate("initial policy"))
        for k in range(len(self.state.data["rounds"]), cfg.rounds):
            current = self._round(k, current)
        return self.state.data

    def _train_value(self, labelled: Path, n_train: int, model: dict[str, Any]) -> dict[str, Any]:
        """The value model trains on the first labelled episodes; the rest audit its triggers."""
        from services.improve.audit import trigger_audit

        split = DataPart(str(labelled), episodes=tuple(range(n_train)))
        result = self._train(TrainJob(kind="value", data=(split,), out=str(self.root / "checkpoints"),
                                      model=model, train=self.cfg.training(self.cfg.value_steps)))
        result["trigger_audit"] = trigger_audit(result["path"], labelled, held_out_from=n_train,
                                                stride=self.cfg.n_policy_exec)
        return result

    def _evaluate(self, label: str) -> dict[str, Any]:
        command = evaluate_command(self.cfg)
        seeds = command.args["seeds"]
        data = self._with_bar(f"evaluate {label}", len(seeds), lambda: merge_evaluations(
            seeds, on_robots(command, self.evaluate_clients, self.robots)))
        low, high = data["success"]["ci95"]
        self.say(f"  unaided success {data['success']['mean']:.2f} [{low:.2f}, {high:.2f}] "
                 f"progress {data['progress']['mean']:.2f} (N={len(seeds)})")
        return data

    def _round_root(self, k: int) -> Path:
        """Where the recorder writes round k's rollouts (``--root <out>/datasets``): a dataset and a Rerun
        recording per robot."""
        return self.root / "datasets" / self.bus.keys.run_id / f"round-{k}"

    def _round_dirs(self, k: int) -> list[Path]:
        """Round k's datasets: every robot's there, whatever the number of robots now."""
        root = self._round_root(k)
        return sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []

    def _round(self, k: int, current: dict[str, Any]) -> dict[str, Any]:
        cfg = self.cfg
        command = collect_command(cfg, k)
        partial = self._round_root(k)
        if partial.exists():  # every robot's dataset and Rerun recording of an interrupted attempt
            self.say(f"[round {k}] discarding the partial data of an interrupted run")
            shutil.rmtree(partial)
        with self._events_lock:
            self.events.clear()
        started = time.monotonic()
        seeds = command.args["seeds"]
        collected = self._with_bar(f"round {k} shooting rollouts", len(seeds), lambda: merge_collected(
            seeds, on_robots(command, self.collect_clients, self.robots)))
        collect_s = time.monotonic() - started
        listing = self.flush.call(Command(name="flush", args={"timeout_s": 60})).data
        with self._events_lock:
            events = list(self.events)
        round_data = self._round_dirs(k)
        parts = update_mix(cfg, self._path("d0"), [self._round_dirs(j) for j in range(k + 1)])
        started = time.monotonic()
        update = self._train(TrainJob(kind="policy", data=parts, out=str(self.root / "checkpoints"),
                                      parent=current["path"], announce=f"policy/{cfg.task}",
                                      train=cfg.update_training()))
        update["wall_s"] = round(time.monotonic() - started, 2)
        self._wait_loaded("policy", update["checkpoint_id"])
        started = time.monotonic()
        evaluation = self._evaluate(f"round {k} policy")
        evaluation["wall_s"] = round(time.monotonic() - started, 2)
        from services.improve.audit import rollout_audit

        steps = sum(r["steps"] for r in collected["rollouts"])
        record = {"round": k, "collect": {"rollouts": collected["rollouts"], "wall_s": round(collect_s, 2),
                                          "control_hz": collected["control_hz"], "robots": len(self.robots),
                                          "actions_per_s": round(steps / collect_s, 1) if collect_s else None,
                                          "datasets": [str(p) for p in round_data], "recorder": listing},
                  "update": update, "eval": evaluation, "audit": rollout_audit(events)}
        self.state.data["rounds"].append(record)
        self.state.save()
        return update
