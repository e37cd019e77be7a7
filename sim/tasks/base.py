"""What every task provides: scene objects, seeded initial states, staged predicates, failure detection.

A task is bound to one ``Physics`` and reads it directly. Contracts:

* ``stages`` is the ordered list of stages; stage ``i`` is achieved when ``stage_predicates()[i]``
  holds. Predicates describe the *current* state and are cumulative by construction (stage ``i``'s
  predicate stays true while later stages are done), so "the first ``k`` predicates hold" means the
  first ``k`` stages are done.
* ``detect_failures(step)`` is called once per control step and returns the new failure events; any
  bookkeeping it needs lives in ``self.tracker`` (plain values, part of every snapshot).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sim import geometry
from sim.physics import Physics
from sim.spec import DEFAULT_CONTROL_HZ

FAILURE_KINDS = ("object_dropped", "knocked_over", "missed_grasp", "stalled", "drawer_jammed", "spilled")

STALL_SECONDS = 4.0  # no EE motion and no width change for this long counts as a stall
STALL_MOTION_M = 0.01
MISSED_GRASP_WIDTH = 0.008  # fingers this close have nothing between them
MISSED_GRASP_REACH = 0.04  # ...while the TCP was this close to a graspable object
REOPEN_WIDTH = 0.03
LIFT_CLEARANCE = 0.03  # "picked" = grasped with the object's bottom this far above the table
MIN_GRASP_HEIGHT = 0.021  # TCP height where the pad tips just clear the table


@dataclass(frozen=True)
class Stage:
    """One stage of a task and the primitive designated to achieve it."""

    name: str  # unique within the task, e.g. "place_red_on_green"
    primitive: str  # the skill that achieves it, e.g. "place"
    description: str  # one line a foundation-model judge can read
    target: str  # the object the primitive acts on
    support: str = ""  # where it goes (place primitives)
    held: str | None = None  # contact group the primitive grasps (default: target; "" for none)

    @property
    def held_group(self) -> str:
        return self.target if self.held is None else self.held


def failure_event(kind: str, step: int, time: float, detail: str) -> dict[str, Any]:
    assert kind in FAILURE_KINDS, kind
    return {"kind": kind, "step": int(step), "time": round(float(time), 6), "detail": detail}


class Task(ABC):
    """Base class; a concrete task defines the class constants and the abstract methods."""

    name: ClassVar[str]
    instruction: ClassVar[str]
    time_limit_s: ClassVar[float]  # default episode length
    control_hz: ClassVar[float] = DEFAULT_CONTROL_HZ  # default control rate
    shooter_consecutive_ok: ClassVar[int] = 8  # the shooter's c: consecutive OK judgements to accept
    stages: ClassVar[tuple[Stage, ...]]
    objects_names: ClassVar[tuple[str, ...]]  # layout of ``objects_state``
    # Stage name -> the objects (prefixes of ``objects_names``: ``<object>_<field>``) whose state that
    # stage's skill needs; a stage not named here needs the whole scene. Skills may read only these.
    skill_objects: ClassVar[dict[str, tuple[str, ...]]] = {}
    graspable: ClassVar[tuple[str, ...]]  # contact groups the gripper may pick up
    # what a closing gripper may be aiming at (a missed grasp next to one is a failure event)
    grasp_targets: ClassVar[tuple[str, ...] | None] = None  # default: graspable
    # objects the pick expert may slide clear of an obstacle its pad lands on before re-grasping
    # (a flat, grippy sponge drags; a tape roll would tip over)
    slide_targets: ClassVar[tuple[str, ...]] = ()

    def __init__(self) -> None:
        self.physics: Physics | None = None
        self.tracker: dict[str, Any] = {}
        self._body_ids: dict[str, int] = {}

    # ------------------------------------------------------------ scene
    @abstractmethod
    def mjcf(self) -> tuple[str, str]:
        """(asset xml, worldbody xml) of the task's objects."""

    def extra_mjcf(self) -> str:
        """Top-level MJCF sections (e.g. ``<contact>`` exclusions) appended to the scene."""
        return ""

    @abstractmethod
    def contact_groups(self, physics: Physics) -> dict[str, frozenset[int]]:
        """Named geom sets; names in ``graspable`` must be among them."""

    def bind(self, physics: Physics) -> None:
        self.physics = physics
        physics.register_groups(self.contact_groups(physics))
        self.group = {name: physics.group_id(name) for name in physics.group_ids}

    @abstractmethod
    def initialize(self, rng: np.random.Generator) -> None:
        """Place objects and gripper for a fresh episode (data is reset before this is called)."""

    @property
    def objects_dim(self) -> int:
        return len(self.objects_names)

    @abstractmethod
    def objects_state(self) -> np.ndarray:
        """float32[objects_dim]: object poses / joint states, laid out as ``objects_names``."""

    # ------------------------------------------------------------ stages
    @abstractmethod
    def stage_predicates(self) -> list[bool]:
        """One bool per stage: is that stage achieved in the current state."""

    def success(self, predicates: list[bool]) -> bool:
        return all(predicates)

    def picked(self, name: str) -> bool:
        """Grasped, with the object's bottom ``LIFT_CLEARANCE`` above the table."""
        lifted = self.object_position(name)[2] - self.object_half_height(name) > LIFT_CLEARANCE
        return bool(lifted and self.physics.is_grasped(self.group[name]))

    def stage_done(self, stage: Stage) -> bool:
        return self.stage_predicates()[self.stages.index(stage)]

    # ------------------------------------------------------------ geometry the experts need
    @abstractmethod
    def object_half_height(self, name: str) -> float:
        """Half the object's vertical extent as it usually rests."""

    @abstractmethod
    def grasp_width(self, name: str) -> float:
        """Object's extent between the fingers of a top-down grasp."""

    def grasp_height(self, name: str) -> float:
        """TCP height for a top-down grasp: the object's centre, kept clear of the table."""
        return max(float(self.object_position(name)[2]) - 0.003, MIN_GRASP_HEIGHT)

    def object_yaw(self, name: str) -> float:
        return geometry.box_yaw(self.object_quat(name))

    def yaw_period(self, name: str) -> float:
        """Symmetry of the object's grasp about the vertical (pi/2 for a cube)."""
        return np.pi / 2

    def grasp_yaw(self, name: str, current_yaw: float) -> float:
        return geometry.nearest_equivalent(self.object_yaw(name), current_yaw, self.yaw_period(name))

    @abstractmethod
    def place_goal(self, stage: Stage) -> tuple[np.ndarray, float, float | None]:
        """(xy centre, support top z, yaw to align with or None) for a place stage."""

    @abstractmethod
    def travel_height(self) -> float:
        """TCP height that clears everything in the scene while carrying an object."""

    # ------------------------------------------------------------ failures
    def reset_tracker(self) -> None:
        p = self.physics
        self.tracker = {
            "held": {name: False for name in self.graspable},
            "missed_armed": True,
            "stall_anchor": p.ee_pos().tolist() + [p.width()],
            "stall_step": 0,
            "stall_reported": False,
        }
        self.reset_task_tracker()

    def reset_task_tracker(self) -> None:  # noqa: B027 -- optional hook, most tasks add fields
        """Hook for task-specific tracker fields."""

    def detect_failures(self, step: int, task_done: bool = False) -> list[dict[str, Any]]:
        """New failure events at control step ``step``; an idle gripper after success is no stall.

        Called right after ``stage_predicates`` on the same state, so a task may reuse what that
        call computed.
        """
        events = self._common_failures(step, task_done)
        events += self.task_failures(step)
        return events

    def task_failures(self, step: int) -> list[dict[str, Any]]:
        return []

    def _common_failures(self, step: int, task_done: bool) -> list[dict[str, Any]]:
        """Drops, missed grasps and stalls, which look the same in every task."""
        p, tr, t = self.physics, self.tracker, self.physics.data.time
        events: list[dict[str, Any]] = []
        ee = p.ee_pos().tolist()  # plain floats: math.dist is far cheaper than numpy on 3-vectors
        width = p.width()
        for name in self.graspable:
            group = self.group[name]
            held = p.is_grasped(group)
            if tr["held"][name] and not held and not p.supported(group):
                events.append(failure_event("object_dropped", step, t, f"{name} slipped or was released in the air"))
            tr["held"][name] = held
            if self.object_position(name)[2] < -0.05 and not tr.setdefault(f"off_table_{name}", False):
                tr[f"off_table_{name}"] = True
                events.append(failure_event("object_dropped", step, t, f"{name} fell off the table"))
        if width < MISSED_GRASP_WIDTH and tr["missed_armed"] and p.last_width_command < MISSED_GRASP_WIDTH:
            targets = self.graspable if self.grasp_targets is None else self.grasp_targets
            near = [n for n in targets if math.dist(self.object_position(n), ee) < MISSED_GRASP_REACH]
            if near:
                events.append(failure_event("missed_grasp", step, t, f"fingers closed on nothing next to {near[0]}"))
            tr["missed_armed"] = False
        elif width > REOPEN_WIDTH:
            tr["missed_armed"] = True
        anchor = tr["stall_anchor"]
        if math.dist(ee, anchor[:3]) > STALL_MOTION_M or abs(width - anchor[3]) > 0.005 or task_done:
            tr["stall_anchor"], tr["stall_step"], tr["stall_reported"] = ee + [width], step, False
        elif (step - tr["stall_step"]) * p.control_dt >= STALL_SECONDS and not tr["stall_reported"]:
            tr["stall_reported"] = True
            events.append(failure_event("stalled", step, t, f"gripper idle for {STALL_SECONDS:.0f} s"))
        return events

    # ------------------------------------------------------------ helpers for subclasses and experts
    def body(self, name: str) -> int:
        """Cached body id (the dict look-up is far cheaper than MuJoCo's named access)."""
        try:
            return self._body_ids[name]
        except KeyError:
            self._body_ids[name] = self.physics.body_id(name)
            return self._body_ids[name]

    def object_position(self, name: str) -> np.ndarray:
        return self.physics.data.xpos[self.body(name)]

    def object_quat(self, name: str) -> np.ndarray:
        return self.physics.data.xquat[self.body(name)]

    def tilt(self, name: str) -> float:
        """Angle (rad) between the object's local z axis and world z."""
        _, x, y, _ = self.object_quat(name)
        up_z = 1.0 - 2.0 * (x * x + y * y)  # world-z component of the body's z axis
        return float(np.arccos(min(1.0, max(-1.0, up_z))))
