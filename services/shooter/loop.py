"""The skill-space shooting loop for one rollout (paper §3), independent of the bus.

The task policy acts; at every chunk boundary the critic scores the observation with the
proposed chunk. ``V < tau`` triggers a trial: the judge selects the stage needing repair
(its designated skill), the skill takes control from the current state with the critic
monitoring it (scoring each chunk while the robot executes it), and after ``consecutive_ok``
non-negative checks or ``max_skill_actions`` executed actions the judge verifies the repair
(with ``verify_every``, also every that many skill actions: a "not yet" lets the skill go on).
Accepted: the policy resumes. Rejected: the same skill retries from where it is; more than
``max_retries`` retries discard the rollout.
When the rollout ends (time limit, or an early completion check) the judge decides whether the
task is complete. Every decision is an :class:`~shared.messages.EpisodeEvent`, which is how the
recorder labels the frames and how datasets keep the decisions.

A service that fails mid-rollout (a typed bus error) ends the rollout as
``failed-infrastructure``; nothing waits longer than the clients' timeouts.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

from services.shooter.interfaces import ChunkSource, Critic, Judge, SkillLibrary, model_observation
from shared.errors import BusError
from shared.messages import JudgeRequest, JudgeVerdict, Observation, SkillDescription, StepResult
from shared.robot import Robot

log = logging.getLogger("skillshot.shooter")

STATUSES = ("complete", "incomplete", "discarded", "failed-infrastructure")
EventSink = Callable[[str, int, int, dict[str, Any]], None]  # (kind, episode, step, data)
AUDITED_EVENTS = ("select", "verify", "complete")
# What a rollout's wall time is spent in (RolloutResult.timings); the critic's skill checks overlap the robot's
# execution of the chunk they score, so the parts can add up to more than the rollout's wall time.
TIMED_COMPONENTS = ("policy", "critic", "skills", "judge", "robot", "audit", "events")


@dataclasses.dataclass(frozen=True)
class ShootingParams:
    """The loop's parameters (paper defaults; c = 16 on Coffee)."""

    n_exec: int = 8  # actions executed from each H-step chunk of the policy before the next decision
    # Actions a skill executes per chunk between the critic's checks. Short: c checks (= c x skill_exec
    # actions) then come soon after a short-horizon skill is done, before it drifts past its stage (measured
    # on Drawer: repair success 0.26-0.30 with 4, 0.09-0.11 with 8); a skill not yet done is retried.
    skill_exec: int = 4
    tau: float = 0.0  # trigger threshold on the value
    consecutive_ok: int = 8  # c: non-negative checks of a skill before the judge verifies it
    max_skill_actions: int = 100  # M: a skill's action budget per trial
    max_retries: int = 3  # retries per rollout before it is discarded
    shoot: bool = True  # False: the policy alone (plain rollouts, evaluation)
    complete_check_every: int = 0  # ask the judge "complete?" every N policy chunks (0: only at the end)
    # Also ask the judge to verify every N skill actions of a trial (0: only after c checks or M actions). A
    # "not yet" is no rejection: the skill goes on. The value model's checks of a skill were non-negative only
    # 23-33 % of the time, so c = 8 in a row rarely came, the trial ran to M and its retained frames carried
    # the skill idling past its stage (bench/oracle_repairs.py); this hands back once the stage is seen done.
    verify_every: int = 0
    # Record the sim's ground truth beside each judge decision (for the audit only: no decision reads it).
    audit: bool = False

    def __post_init__(self) -> None:
        for name in ("n_exec", "skill_exec", "consecutive_ok", "max_skill_actions"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_retries < 0 or self.complete_check_every < 0 or self.verify_every < 0:
            raise ValueError("max_retries, complete_check_every and verify_every must be >= 0")

    def to_wire(self) -> dict[str, Any]:
        """The parameters a job sends with a ``collect`` request (``shoot`` is the request's own flag)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "shoot"}

    @classmethod
    def from_wire(cls, data: Any, shoot: bool) -> ShootingParams:
        """Parameters from a request (:meth:`to_wire`'s dict); ValueError names an unknown or mistyped one."""
        if not isinstance(data, dict):
            raise ValueError(f"args.params must be a mapping of loop parameters, got {type(data).__name__}")
        fields = {f.name: f.type for f in dataclasses.fields(cls) if f.name != "shoot"}
        unknown = sorted(set(data) - set(fields))
        if unknown:
            raise ValueError(f"args.params: unknown loop parameters {unknown}; known: {sorted(fields)}")
        for name, value in data.items():
            wanted = {"int": int, "float": (int, float), "bool": bool}[fields[name]]
            if isinstance(value, bool) != (fields[name] == "bool") or not isinstance(value, wanted):
                raise ValueError(f"args.params.{name} must be {fields[name]}, got {value!r}")
        return cls(**data, shoot=shoot)


@dataclasses.dataclass
class Segment:
    """One skill trial: steps [start, end) of the episode, and the judge's verdict."""

    index: int
    skill: str
    stage: int
    start: int
    end: int = -1
    accepted: bool = False


@dataclasses.dataclass
class RolloutResult:
    seed: int
    episode: int
    status: str  # one of STATUSES
    steps: int
    judge_complete: bool
    triggers: int = 0
    retries: int = 0
    segments: list[Segment] = dataclasses.field(default_factory=list)
    error: str | None = None
    # Wall seconds inside each of TIMED_COMPONENTS' calls: where a rollout's time goes, local or across the bus.
    timings: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def accepted_segments(self) -> list[Segment]:
        return [s for s in self.segments if s.accepted]

    def summary(self) -> dict[str, Any]:
        return {**{k: v for k, v in dataclasses.asdict(self).items() if k != "segments"},
                "segments": [dataclasses.asdict(s) for s in self.segments]}


def total_timings(summaries: list[dict[str, Any]]) -> dict[str, float]:
    """Per-component wall seconds summed over rollout summaries (:meth:`RolloutResult.summary`)."""
    total = dict.fromkeys(TIMED_COMPONENTS, 0.0)
    for summary in summaries:
        for component, seconds in summary.get("timings", {}).items():
            total[component] = total.get(component, 0.0) + seconds
    return total


class _Discard(Exception):
    """The retry budget is exhausted: the rollout is discarded."""


@dataclasses.dataclass
class _Rollout:
    """Mutable state of the rollout in progress."""

    episode: int
    obs: Observation
    step: int = 0
    done: bool = False
    triggers: int = 0
    retries: int = 0
    chunks: int = 0
    segments: list[Segment] = dataclasses.field(default_factory=list)
    timings: defaultdict[str, float] = dataclasses.field(default_factory=lambda: defaultdict(float))

    @contextmanager
    def timed(self, component: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.timings[component] += time.perf_counter() - started


class ShootingLoop:
    """Runs rollouts on one robot with the given policy, critic, skills and judge."""

    def __init__(self, robot: Robot, policy: ChunkSource, critic: Critic | None, skills: SkillLibrary | None,
                 judge: Judge, params: ShootingParams, emit: EventSink, instruction: str, stages: list[str]):
        if params.shoot and (critic is None or skills is None):
            raise ValueError("shooting needs a critic and a skill library (or params.shoot=False)")
        self.robot, self.policy, self.critic, self.skills, self.judge = robot, policy, critic, skills, judge
        self.params, self.emit = params, emit
        self.instruction, self.stages = instruction, list(stages)
        descriptions = skills.descriptions() if skills else {}
        self._skill_list = tuple(SkillDescription(name=n, description=d) for n, d in descriptions.items())

    # --- helpers ---------------------------------------------------------------------------

    def _obs(self, obs: Observation) -> dict[str, Any]:
        return model_observation(obs, self.instruction)

    def _ask(self, question: str, ro: _Rollout, stage: int | None = None, skill: str | None = None) -> JudgeVerdict:
        with ro.timed("judge"):
            return self.judge.ask(JudgeRequest(question=question, robot_id=self.robot.robot_id,
                                               instruction=self.instruction, stages=tuple(self.stages),
                                               skills=self._skill_list, cameras=ro.obs.cameras, stage=stage,
                                               skill=skill))

    def _event(self, event_kind: str, ro: _Rollout, **data: Any) -> None:
        if self.params.audit and event_kind in AUDITED_EVENTS:
            with ro.timed("audit"):
                truth = self.robot.state()
            data["truth"] = {"stage_index": truth["stage_index"], "predicates": truth["stage_predicates"],
                             "success": truth["success"]}
        with ro.timed("events"):
            self.emit(event_kind, ro.episode, ro.step, data)

    def _value(self, ro: _Rollout, obs: dict[str, Any], chunk: np.ndarray) -> float:
        with ro.timed("critic"):
            return self.critic.value(obs, chunk)

    def _execute(self, ro: _Rollout, actions: np.ndarray, source: str, value: float | None,
                 segment: int = -1, stage: int = -1) -> None:
        with ro.timed("robot"):
            result: StepResult = self.robot.step(actions, source=source, segment=segment, value=value, stage=stage)
        ro.obs, ro.step, ro.done = result.observation, ro.step + result.applied, result.done

    # --- the loop --------------------------------------------------------------------------

    def run(self, seed: int, kind: str = "shooting", round_index: int = 0, dataset: str = "default",
            checkpoint: str = "") -> RolloutResult:
        try:
            first = self.robot.reset(seed)
        except (BusError, ValueError) as exc:  # no episode began: nothing to announce or discard
            error = f"{type(exc).__name__}: {exc}"
            log.error("rollout seed %d could not start: %s", seed, error)
            return RolloutResult(seed=seed, episode=-1, status="failed-infrastructure", steps=0,
                                 judge_complete=False, error=error)
        ro = _Rollout(episode=first.observation.episode, obs=first.observation, done=first.done)
        self._event("episode_start", ro, task=self.instruction, kind=kind, round=round_index, dataset=dataset,
                    policy_checkpoint=checkpoint, meta={"seed": seed})
        status, complete, error = "incomplete", False, None
        try:
            complete = self._run_until_done(ro)
            status = "complete" if complete else "incomplete"
        except _Discard:
            status = "discarded"
            self._event("discard", ro, reason=f"more than {self.params.max_retries} retries")
        except (BusError, ValueError) as exc:
            status, error = "failed-infrastructure", f"{type(exc).__name__}: {exc}"
            log.error("rollout seed %d ended by a failing service: %s", seed, error)
            self._event("infrastructure_failure", ro, error=error)
            self._event("discard", ro, reason=error)
        result = RolloutResult(seed=seed, episode=ro.episode, status=status, steps=ro.step, judge_complete=complete,
                               triggers=ro.triggers, retries=ro.retries, segments=ro.segments, error=error,
                               timings={k: round(v, 4) for k, v in ro.timings.items()})
        if status in ("complete", "incomplete"):
            self._event("episode_end", ro, frames=ro.step, judge_verdict={"complete": complete},
                        outcome={"success": complete, "status": status, "triggers": ro.triggers,
                                 "retries": ro.retries, "accepted_segments": len(result.accepted_segments)})
        return result

    def _run_until_done(self, ro: _Rollout) -> bool:
        p = self.params
        while not ro.done:
            obs = self._obs(ro.obs)
            with ro.timed("policy"):
                chunk = np.asarray(self.policy.sample(obs), np.float32)
            value = self._value(ro, obs, chunk) if p.shoot else None
            if value is not None and value < p.tau:
                ro.triggers += 1
                self._event("trigger", ro, value=float(value))
                selection = self._ask("select", ro)
                self._event("select", ro, needed=selection.answer, stage=selection.stage, skill=selection.skill,
                            reason=selection.reason, safe_default=selection.safe_default)
                if selection.answer and selection.skill and selection.stage is not None:
                    if selection.skill not in {s.name for s in self._skill_list}:
                        raise ValueError(f"the judge selected skill {selection.skill!r}, not in the library")
                    self._repair(ro, selection.stage, selection.skill)
                    continue
            self._execute(ro, chunk[: p.n_exec], "policy", value)
            ro.chunks += 1
            if p.complete_check_every and ro.chunks % p.complete_check_every == 0 and not ro.done:
                verdict = self._ask("complete", ro)
                if verdict.answer:
                    self._event("complete", ro, complete=True, reason=verdict.reason, early=True)
                    return True
        verdict = self._ask("complete", ro)
        self._event("complete", ro, complete=verdict.answer, reason=verdict.reason,
                    safe_default=verdict.safe_default)
        return verdict.answer

    def _repair(self, ro: _Rollout, stage: int, skill: str) -> None:
        """Shoot ``skill`` until the judge accepts the repair, time runs out, or the budget is spent.

        A skill chunk executes whatever its check says (the check only counts towards ``consecutive_ok``),
        so the critic scores it while the robot runs it, as a monitor beside a real arm would: the two
        services work in parallel instead of in turn. The checks' values reach the recorder in the
        ``verify`` event (``checks``: ``[start step, actions, value]`` per chunk), which the skill's frames
        wait for anyway.
        """
        p = self.params
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="critic") as monitor:
            while not ro.done:
                segment = Segment(index=len(ro.segments), skill=skill, stage=stage, start=ro.step)
                ro.segments.append(segment)
                self._event("skill_start", ro, segment=segment.index, skill=skill, stage=stage)
                checks, not_yet, verdict = self._run_skill(ro, monitor, segment, skill)
                segment.end = ro.step
                if verdict is None:
                    verdict = self._ask("verify", ro, stage=stage, skill=skill)
                segment.accepted = bool(verdict.answer)
                self._event("verify", ro, segment=segment.index, accepted=segment.accepted, skill=skill, stage=stage,
                            reason=verdict.reason, safe_default=verdict.safe_default, checks=checks,
                            **({"not_yet": not_yet} if p.verify_every else {}))
                if segment.accepted:
                    self._event("handback", ro, segment=segment.index)
                    return
                ro.retries += 1
                if ro.retries > p.max_retries:
                    raise _Discard
                self._event("retry", ro, segment=segment.index, retries=ro.retries)

    def _run_skill(self, ro: _Rollout, monitor: ThreadPoolExecutor, segment: Segment,
                   skill: str) -> tuple[list[list[float]], list[int], JudgeVerdict | None]:
        """One trial: skill chunks until ``consecutive_ok`` non-negative checks, the budget, the time limit or
        (with ``verify_every``) the judge seeing the stage done. Returns the critic's checks, the steps at which
        the judge said "not yet", and its accepting verdict if it ended the trial."""
        p = self.params
        executed, ok_streak, checks, not_yet = 0, 0, [], []
        while executed < p.max_skill_actions and not ro.done:
            obs = self._obs(ro.obs)
            with ro.timed("skills"):
                chunk = np.asarray(self.skills.sample(skill, obs), np.float32)
            check = monitor.submit(self._value, ro, obs, chunk)
            n, start = min(p.skill_exec, p.max_skill_actions - executed), ro.step
            self._execute(ro, chunk[:n], skill, None, segment=segment.index, stage=segment.stage)
            value = check.result()
            checks.append([start, ro.step - start, float(value)])
            ok_streak = ok_streak + 1 if value >= p.tau else 0
            due = p.verify_every and (executed + n) // p.verify_every > executed // p.verify_every
            executed += n
            if ok_streak >= p.consecutive_ok or executed >= p.max_skill_actions or ro.done:
                break  # the verification after the trial follows
            if due:
                verdict = self._ask("verify", ro, stage=segment.stage, skill=skill)
                if verdict.answer:
                    return checks, not_yet, verdict
                not_yet.append(ro.step)
        return checks, not_yet, None
