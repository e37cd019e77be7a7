"""Every Zenoh key expression skillshot uses, namespaced by a run id.

A run id keeps parallel runs (and parallel tests) from ever seeing each other's traffic:
all keys of run ``r`` live under ``skillshot/r/``. Build keys only through :class:`Keys`;
a key written by hand somewhere else is a bug.

Layout::

    skillshot/<run>/robot/<robot>/obs              observations, one per control tick
    skillshot/<run>/robot/<robot>/action           actions (real-time mode)
    skillshot/<run>/robot/<robot>/frames           executed (observation, action, source) frames
    skillshot/<run>/robot/<robot>/events           episode events (trigger, verdict, ...)
    skillshot/<run>/robot/<robot>/sim/<op>         sim queries: reset, step, state, snapshot, restore
    skillshot/<run>/srv/policy/<task>/infer        task policy: PolicyRequest -> ActionChunk
    skillshot/<run>/srv/skill/<skill>/infer        one skill: PolicyRequest -> ActionChunk
    skillshot/<run>/srv/value/<task>/score         value critic: ValueRequest -> ValueScore
    skillshot/<run>/srv/judge/<question>           judge: JudgeRequest -> JudgeVerdict
    skillshot/<run>/srv/<role>/<instance>/<op>     a service's own queries (info, list, train, ...)
    skillshot/<run>/checkpoint/<model>             latched CheckpointAnnouncement
    skillshot/<run>/alive/<role>/<instance>        liveliness tokens
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "skillshot"
# One key segment: no '/', no Zenoh wildcards or selector characters.
_SEGMENT = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_segment(value: str, what: str) -> str:
    """Return ``value`` if it is a valid single key segment, else raise ValueError naming ``what``."""
    if not isinstance(value, str) or not _SEGMENT.match(value):
        raise ValueError(f"{what} {value!r} must be a non-empty string of letters, digits, '_', '-' or '.'")
    return value


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run."""

    run_id: str

    def __post_init__(self) -> None:
        check_segment(self.run_id, "run id")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run_id}"

    def _join(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    # robots
    def obs(self, robot: str) -> str:
        return self._join("robot", check_segment(robot, "robot id"), "obs")

    def action(self, robot: str) -> str:
        return self._join("robot", check_segment(robot, "robot id"), "action")

    def frames(self, robot: str) -> str:
        return self._join("robot", check_segment(robot, "robot id"), "frames")

    def all_frames(self) -> str:
        return self._join("robot", "*", "frames")

    def events(self, robot: str) -> str:
        return self._join("robot", check_segment(robot, "robot id"), "events")

    def all_obs(self) -> str:
        return self._join("robot", "*", "obs")

    def all_events(self) -> str:
        return self._join("robot", "*", "events")

    def sim(self, robot: str, op: str) -> str:
        return self._join("robot", check_segment(robot, "robot id"), "sim", check_segment(op, "sim op"))

    # model servers
    def policy(self, task: str) -> str:
        return self._join("srv", "policy", check_segment(task, "task"), "infer")

    def skill(self, skill: str) -> str:
        return self._join("srv", "skill", check_segment(skill, "skill"), "infer")

    def value(self, task: str) -> str:
        return self._join("srv", "value", check_segment(task, "task"), "score")

    def judge(self, question: str) -> str:
        return self._join("srv", "judge", check_segment(question, "judge question"))

    def service_op(self, role: str, instance: str, op: str) -> str:
        return self._join("srv", check_segment(role, "role"), check_segment(instance, "instance"),
                          check_segment(op, "operation"))

    # checkpoints and liveliness
    def checkpoint(self, model: str) -> str:
        """``model`` may have sub-parts (``policy/stack3``); each must be a valid segment."""
        parts = model.split("/")
        for part in parts:
            check_segment(part, "model name part")
        return self._join("checkpoint", *parts)

    def alive(self, role: str, instance: str) -> str:
        return self._join("alive", check_segment(role, "role"), check_segment(instance, "instance"))

    def all_alive(self) -> str:
        return self._join("alive", "**")

    def parse_alive(self, key: str) -> tuple[str, str] | None:
        """``(role, instance)`` of a liveliness key of this run, else None."""
        head = self._join("alive") + "/"
        if not key.startswith(head):
            return None
        parts = key[len(head):].split("/")
        return (parts[0], parts[1]) if len(parts) == 2 else None
