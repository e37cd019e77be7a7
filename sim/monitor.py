"""Episode bookkeeping from ground truth: stage progress, success and failure events.

Temporal progress (paper §5) credits consecutive stages completed in order. ``progress_count`` is
the largest ``k`` such that the first ``k`` stage predicates held together at some control step; a
stage completed and later undone (a tower knocked over) still counts, stages completed out of order
never do. ``progress_count_before_failure`` freezes that count at the first failure event, the
paper's literal "before the first failure".
"""

from __future__ import annotations

from typing import Any


def leading_true(flags: list[bool]) -> int:
    count = 0
    for flag in flags:
        if not flag:
            break
        count += 1
    return count


class EpisodeMonitor:
    """Updated once per control step; its whole state is plain values (see ``state``/``load``)."""

    def __init__(self, n_stages: int) -> None:
        self.n_stages = n_stages
        self.reset()

    def reset(self) -> None:
        self.predicates: list[bool] = [False] * self.n_stages
        self.progress_count = 0
        self.progress_count_before_failure = 0
        self.failure_events: list[dict[str, Any]] = []
        self.success = False

    def update(self, predicates: list[bool], success: bool, events: list[dict[str, Any]]) -> None:
        self.predicates = predicates
        prefix = leading_true(predicates)
        if prefix > self.progress_count:
            self.progress_count = prefix
        if not self.failure_events and prefix > self.progress_count_before_failure:
            self.progress_count_before_failure = prefix
        self.failure_events.extend(events)
        self.success = success

    @property
    def stage_index(self) -> int:
        """Index of the first stage not achieved now (``n_stages`` once all are)."""
        return leading_true(self.predicates)

    def state(self) -> dict[str, Any]:
        return {
            "predicates": list(self.predicates),
            "progress_count": self.progress_count,
            "progress_count_before_failure": self.progress_count_before_failure,
            "failure_events": [dict(e) for e in self.failure_events],
            "success": self.success,
        }

    def load(self, state: dict[str, Any]) -> None:
        self.predicates = [bool(x) for x in state["predicates"]]
        self.progress_count = int(state["progress_count"])
        self.progress_count_before_failure = int(state["progress_count_before_failure"])
        self.failure_events = [dict(e) for e in state["failure_events"]]
        self.success = bool(state["success"])
