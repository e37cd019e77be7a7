"""Turns one robot's frame stream and episode events into dataset episodes, in order.

Frames come from the sim (key ``frames``) and events from the shooter (key ``events``): two
publishers, so their relative arrival order is not guaranteed (each stream on its own is in
order). The assembler therefore keys everything on (episode, step, segment):

* ``episode_start`` (data: ``task``, ``kind``, optional ``round``, ``policy_checkpoint``,
  ``meta``) opens an episode; frames of an episode not yet started wait.
* A frame inside a repair segment (``frame.segment >= 0``) waits for that segment's
  ``verify`` event (data: ``segment``, ``accepted``, ``checks``); frames behind it wait too,
  so rows stay in step order. The critic scores a skill chunk while it executes, so its frames
  come unscored and take their value from ``checks`` (``[start step, actions, value]`` each).
  A segment still without a verdict at ``episode_end`` was never verified (events are
  ordered): it is recorded as rejected.
* ``episode_end`` (data: ``frames`` = steps executed, ``outcome``, optional ``judge_verdict``)
  commits once that many frames were added; if they do not all arrive within
  ``end_timeout_s`` the episode is committed marked ``incomplete`` with the count missing,
  and the error is logged: frames are never silently lost.
* ``discard`` drops the episode; nothing of it reaches the dataset.

Every event of a committed episode (trigger, select, verify, retry, handback, ...) is kept in
its ``meta["events"]``, so the dataset holds the decisions as well as the frames.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from services.recorder.features import frame_row
from shared.messages import EpisodeEvent, Frame

log = logging.getLogger("skillshot.recorder")
MAX_UNCLAIMED_FRAMES = 5000  # frames kept while no episode_start has arrived for them


class EpisodeSink(Protocol):
    """What the assembler writes to: a :class:`shared.dataset.DatasetWriter` fits."""

    def begin_episode(self, task: str, kind: str = ..., meta: dict | None = ..., **fields: Any) -> int: ...
    def add_frame(self, frame: dict[str, Any]) -> None: ...
    def commit_episode(self, outcome: dict | None = ..., **fields: Any) -> int: ...
    def discard_episode(self) -> None: ...


# (episode_start data, the episode's first frame) -> the sink that records it
SinkFactory = Callable[[dict[str, Any], Frame], EpisodeSink]


@dataclass
class _Open:
    episode: int
    added: int = 0
    end: dict[str, Any] | None = None
    end_seen_at: float = 0.0


@dataclass
class AssemblerStats:
    committed: int = 0
    discarded: int = 0
    incomplete: int = 0
    frames_written: int = 0
    frames_dropped: int = 0
    last_commit_s: float = 0.0
    commit_times_s: list[float] = field(default_factory=list)


class EpisodeAssembler:
    """One robot's episodes. Not thread-safe: the recorder calls it from its writer thread."""

    def __init__(self, robot_id: str, open_sink: SinkFactory, end_timeout_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic):
        self.robot_id = robot_id
        self.open_sink = open_sink
        self.sink: EpisodeSink | None = None
        self.end_timeout_s = end_timeout_s
        self.clock = clock
        self.frames: collections.deque[Frame] = collections.deque()
        self.starts: dict[int, dict[str, Any]] = {}
        self.ends: dict[int, dict[str, Any]] = {}
        self.discards: set[int] = set()
        self.verdicts: dict[tuple[int, int], bool] = {}
        # (episode, step) -> the critic's value of the skill chunk that step executed: skill frames come
        # unscored from the sim (the check runs while the chunk executes) and are labelled from the verdict
        self.check_values: dict[tuple[int, int], float] = {}
        self.current: _Open | None = None
        self.closed: set[int] = set()  # committed or discarded: late frames of these are dropped
        self.event_log: dict[int, list[dict[str, Any]]] = {}  # every decision, kept in the episode's meta
        self.lost_frames = 0  # reported by the recorder when its ingress queue overflowed
        self.stats = AssemblerStats()

    # --- inputs ----------------------------------------------------------------------------

    def on_frame(self, frame: Frame) -> None:
        self.frames.append(frame)
        self.drain()

    def on_event(self, event: EpisodeEvent) -> None:
        ep, data = event.episode, event.data
        if ep not in self.closed:
            self.event_log.setdefault(ep, []).append({"kind": event.kind, "step": event.step, "data": data})
        if event.kind == "episode_start":
            self.starts[ep] = data
        elif event.kind == "verify" and "segment" in data:
            self.verdicts[(ep, int(data["segment"]))] = bool(data.get("accepted", False))
            self._note_checks(ep, data.get("checks") or ())
        elif event.kind == "episode_end":
            self.ends[ep] = {**data, "_seen": self.clock()}
        elif event.kind == "discard":
            self.discards.add(ep)
        self.drain()

    def _note_checks(self, episode: int, checks: Any) -> None:
        for check in checks:
            try:
                start, actions, value = int(check[0]), int(check[1]), float(check[2])
            except (TypeError, ValueError, IndexError):
                log.warning("robot %s episode %d: ignoring a malformed check %r in a verify event",
                            self.robot_id, episode, check)
                continue
            for step in range(start, start + actions):
                self.check_values[(episode, step)] = value

    def _labelled(self, frame: Frame) -> Frame:
        if frame.value is not None or frame.segment < 0:
            return frame
        value = self.check_values.get((frame.observation.episode, frame.observation.step))
        return frame if value is None else replace(frame, value=value)

    def frames_lost(self, count: int) -> None:
        """The recorder could not keep up and lost ``count`` frames of this robot."""
        self.lost_frames += count
        self.stats.frames_dropped += count

    # --- the state machine -----------------------------------------------------------------

    def drain(self) -> None:
        """Write everything whose labels are known; commit or discard finished episodes."""
        while self._step():
            pass

    def _step(self) -> bool:
        if self.current is None:
            return self._open_next()
        cur = self.current
        if cur.episode in self.discards:
            self.sink.discard_episode()
            self.stats.discarded += 1
            log.info("robot %s episode %d discarded", self.robot_id, cur.episode)
            self._forget(cur.episode)
            return True
        progressed = False
        while self.frames and self.frames[0].observation.episode < cur.episode:
            self.frames.popleft()  # a late frame of an episode already closed
            progressed = True
        end = self.ends.get(cur.episode)
        while self.frames and self.frames[0].observation.episode == cur.episode:
            frame = self.frames[0]
            verdict = self.verdicts.get((cur.episode, frame.segment))
            if frame.segment >= 0 and verdict is None:
                if end is None:
                    break  # wait for the verdict
                verdict = False
                log.warning("robot %s episode %d segment %d ended without a verdict: recorded as rejected",
                            self.robot_id, cur.episode, frame.segment)
            self.sink.add_frame(frame_row(self._labelled(frame), verdict or False))
            self.frames.popleft()
            cur.added += 1
            self.stats.frames_written += 1
            progressed = True
        if end is not None:
            expected = int(end.get("frames", cur.added))
            if cur.added >= expected:
                self._commit(cur, end, missing=0)
                return True
            if self.clock() - end["_seen"] > self.end_timeout_s:
                self._commit(cur, end, missing=expected - cur.added)
                return True
        return progressed

    def _open_next(self) -> bool:
        for ep in [e for e in self.discards if e in self.starts]:
            self._forget(ep)  # discarded before it was opened
            self.stats.discarded += 1
        if self.frames and self.frames[0].observation.episode in self.closed:
            self.frames.popleft()
            return True
        if not self.starts:
            if len(self.frames) > MAX_UNCLAIMED_FRAMES:
                self.frames.popleft()
                self.stats.frames_dropped += 1
                log.warning("robot %s: frames arrive but no episode was started; dropping the oldest",
                            self.robot_id)
                return True
            return False
        ep = min(self.starts)
        if self.frames and self.frames[0].observation.episode < ep:
            self.frames.popleft()  # a sim episode nobody announced (e.g. a manual reset)
            return True
        if not self.frames or self.frames[0].observation.episode != ep:
            if ep in self.ends and int(self.ends[ep].get("frames", 0)) == 0:
                self._forget(ep)  # an episode that ended before any action: nothing to record
                return True
            return False  # the dataset's features come from the first frame: wait for it
        start = self.starts[ep]
        meta = {"robot_id": self.robot_id, "sim_episode": ep, **(start.get("meta") or {})}
        fields = {k: start[k] for k in ("round", "policy_checkpoint") if k in start}
        self.sink = self.open_sink(start, self.frames[0])
        self.sink.begin_episode(task=start["task"], kind=start.get("kind", "shooting"), meta=meta, **fields)
        self.current = _Open(ep)
        self.lost_frames = 0
        return True

    def _commit(self, cur: _Open, end: dict[str, Any], missing: int) -> None:
        meta: dict[str, Any] = {"events": self.event_log.get(cur.episode, [])}
        missing = max(missing, self.lost_frames)
        if missing:
            meta.update(incomplete=True, missing_frames=missing)
            self.stats.incomplete += 1
            log.error("robot %s episode %d is INCOMPLETE: %d frame(s) never reached the recorder",
                      self.robot_id, cur.episode, missing)
        if cur.added == 0:
            self.sink.discard_episode()
            self.stats.discarded += 1
            log.error("robot %s episode %d had no frames; nothing to record", self.robot_id, cur.episode)
        else:
            started = time.perf_counter()
            extra = {k: end[k] for k in ("judge_verdict", "round", "policy_checkpoint") if k in end}
            self.sink.commit_episode(outcome=end.get("outcome") or {}, meta=meta, **extra)
            self.stats.last_commit_s = time.perf_counter() - started
            self.stats.commit_times_s.append(self.stats.last_commit_s)
            self.stats.committed += 1
        self._forget(cur.episode)

    def _drop_frames_of(self, episode: int) -> None:
        self.frames = collections.deque(f for f in self.frames if f.observation.episode != episode)

    def _forget(self, episode: int) -> None:
        self.closed.add(episode)
        self.event_log.pop(episode, None)
        self._drop_frames_of(episode)
        self.starts.pop(episode, None)
        self.ends.pop(episode, None)
        self.discards.discard(episode)
        self.verdicts = {k: v for k, v in self.verdicts.items() if k[0] != episode}
        self.check_values = {k: v for k, v in self.check_values.items() if k[0] != episode}
        self.current = None

    @property
    def waiting(self) -> bool:
        """True while something is buffered or an episode is open."""
        return bool(self.frames) or self.current is not None or bool(self.starts)
