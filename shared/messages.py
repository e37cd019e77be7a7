"""Typed, frozen, versioned messages: everything skillshot's services say to each other.

Each message is a frozen dataclass whose fields carry a :mod:`shared.schema` spec.
Construction validates (a NaN action is refused where it is made, not where it lands),
and :func:`decode` validates again on receipt: unknown message type, unknown schema
version, missing or unknown fields, wrong dtype / shape and non-finite values all raise
:class:`WireError` naming the field. On the wire a message is a msgpack map with its
fields plus ``"type"`` and ``"v"`` (schema version).

Changing a field's meaning or removing one is a wire break: bump ``VERSION`` and update
the golden files in ``tests/shared/golden/`` (the contract test fails until you do).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

from shared import codec
from shared.errors import WireError
from shared.schema import (
    Array,
    Bool,
    Float,
    Int,
    Json,
    ListOf,
    MapOf,
    Nested,
    Optional,
    Spec,
    Str,
    Tree,
)

M = TypeVar("M", bound="Message")
_ABSENT = object()  # a field the wire map does not hold


def spec_field(spec: Spec, default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING):
    """A dataclass field validated by ``spec``."""
    return dataclasses.field(default=default, default_factory=default_factory, metadata={"spec": spec})


@dataclasses.dataclass(frozen=True)
class Message:
    """Base of every wire message. Subclasses set ``TYPE`` and ``VERSION`` and declare fields."""

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    @classmethod
    def _layout(cls) -> _Layout:
        cached = cls.__dict__.get("_layout_cache")
        if cached is None:
            cached = _Layout.of(cls)
            cls._layout_cache = cached
        return cached

    def __post_init__(self) -> None:
        # The dataclass __init__ has stored the raw values in __dict__; replace them in place
        # with their checked, canonical form (frozen only guards attribute assignment).
        values = self.__dict__
        for name, spec in self._layout().checks:
            values[name] = spec.check(values[name], name)

    def to_wire(self) -> dict[str, Any]:
        """The msgpack-ready map: fields in wire form plus type and version."""
        out: dict[str, Any] = {"type": self.TYPE, "v": self.VERSION}
        values = self.__dict__
        for name, to_wire in self._layout().wire:
            out[name] = values[name] if to_wire is None else to_wire(values[name])
        return out

    @classmethod
    def from_wire(cls: type[M], data: Any) -> M:
        """Build and validate from a decoded map; errors name the offending field.

        Each field is checked once, as construction checks it; the instance is then filled
        directly instead of through ``__init__``, which would check every field again (decode
        is the receive path of every message)."""
        if not isinstance(data, dict):
            raise WireError(f"expected a {cls.TYPE} message map, got {type(data).__name__}")
        if data.get("type") != cls.TYPE:
            raise WireError(f"expected message type {cls.TYPE!r}, got {data.get('type')!r}", "type")
        if data.get("v") != cls.VERSION:
            raise WireError(
                f"unknown schema version {data.get('v')!r} for {cls.TYPE} (this peer speaks {cls.VERSION})", "v"
            )
        layout = cls._layout()
        keys = data.keys()
        if not keys <= layout.keys:
            unknown = sorted(set(data) - layout.keys)
            raise WireError(f"unknown field(s) {unknown} for {cls.TYPE} v{cls.VERSION}", unknown[0])
        if not layout.required_keys <= keys:
            missing = [name for name in layout.required if name not in data]
            raise WireError("required field is missing", missing[0])
        message = cls.__new__(cls)
        values, defaults = message.__dict__, layout.defaults
        for name, spec in layout.checks:
            value = data.get(name, _ABSENT)
            values[name] = spec.check(defaults[name]() if value is _ABSENT else value, name)
        return message


@dataclasses.dataclass(frozen=True)
class _Layout:
    """A message class's fields in the form the hot paths want, built once per class."""

    checks: tuple[tuple[str, Spec], ...]  # (name, spec) in field order
    wire: tuple[tuple[str, Callable[[Any], Any] | None], ...]  # (name, its spec's to_wire; None: sent as it is)
    keys: frozenset[str]  # every key a wire map may hold: the fields, "type" and "v"
    required: tuple[str, ...]  # fields without a default
    required_keys: frozenset[str]  # the same, as a set
    defaults: dict[str, Any]  # name -> zero-argument callable giving the default

    @staticmethod
    def of(cls: type) -> _Layout:
        checks, required, defaults = [], [], {}
        for f in dataclasses.fields(cls):
            checks.append((f.name, f.metadata["spec"]))
            if f.default_factory is not dataclasses.MISSING:
                defaults[f.name] = f.default_factory
            elif f.default is not dataclasses.MISSING:
                defaults[f.name] = lambda value=f.default: value
            else:
                required.append(f.name)
        wire = tuple((name, None if spec.wire_as_is else spec.to_wire) for name, spec in checks)
        names = frozenset(name for name, _ in checks)
        return _Layout(checks=tuple(checks), wire=wire, keys=names | {"type", "v"},
                       required=tuple(required), required_keys=frozenset(required), defaults=defaults)


# --- robot I/O -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Observation(Message):
    """What a robot (sim or real) sees at one control tick.

    ``cameras`` maps a camera name to an HxWx3 uint8 RGB image; ``state`` maps a vector
    name (``proprio``, ``objects``) to a 1-D float32 vector. ``step`` is the control tick
    since the episode began and ``time`` the robot clock in seconds (never wall-clock).
    ``seed`` is the seed the episode was reset with, where there is one (a sim): a model server
    draws the episode's sampling noise from a stream of that seed (services/serving/noise.py).
    Version 2 added ``seed``.
    """

    TYPE: ClassVar[str] = "observation"
    VERSION: ClassVar[int] = 2
    robot_id: str = spec_field(Str(nonempty=True))
    step: int = spec_field(Int(min=0))
    time: float = spec_field(Float())
    cameras: dict = spec_field(MapOf(Array("uint8", (None, None, 3))), default_factory=dict)
    state: dict = spec_field(MapOf(Array("float32", (None,))), default_factory=dict)
    episode: int = spec_field(Int(min=-1), default=-1)  # episode index on this robot; -1 = none
    seed: int = spec_field(Int(min=-1), default=-1)  # the episode's reset seed; -1 = none (a real robot)


@dataclasses.dataclass(frozen=True)
class ActionChunk(Message):
    """An H x A chunk of actions (H steps of the robot's action vector) and who made it."""

    TYPE: ClassVar[str] = "action_chunk"
    actions: Any = spec_field(Array("float32", (None, None)))
    source: str = spec_field(Str(nonempty=True))  # "policy", a skill's name, "expert", ...
    checkpoint: str = spec_field(Str(), default="")  # id of the checkpoint that produced it


@dataclasses.dataclass(frozen=True)
class StepRequest(Message):
    """Execute N actions on a sim (lock-step), labelled with who chose them.

    ``segment`` (the repair segment's index within the episode, -1 outside one), ``value`` (the
    critic's score of this chunk, if scored) and ``stage`` (the stage being repaired, -1 when
    unknown) travel into every :class:`Frame` the sim publishes, so the recorder can label the
    frames without relying on message order across keys.
    """

    TYPE: ClassVar[str] = "step_request"
    actions: Any = spec_field(Array("float32", (None, None)))
    source: str = spec_field(Str(nonempty=True), default="policy")
    segment: int = spec_field(Int(min=-1), default=-1)
    value: Any = spec_field(Optional(Float()), default=None)
    stage: int = spec_field(Int(min=-1), default=-1)


@dataclasses.dataclass(frozen=True)
class StepResult(Message):
    """A sim's answer to ``reset`` / ``step``: the observation after the last applied action.

    ``applied`` counts the actions executed; ``done`` is set when the episode's time limit is
    reached (success is privileged: ask the sim's ``state`` query, or the judge).
    """

    TYPE: ClassVar[str] = "step_result"
    observation: Observation = spec_field(Nested(Observation))
    applied: int = spec_field(Int(min=0), default=0)
    done: bool = spec_field(Bool(), default=False)


@dataclasses.dataclass(frozen=True)
class Frame(Message):
    """One recorded control tick: the observation and the action then executed, and who chose it."""

    TYPE: ClassVar[str] = "frame"
    observation: Observation = spec_field(Nested(Observation))
    action: Any = spec_field(Array("float32", (None,)))
    source: str = spec_field(Str(nonempty=True))  # "policy", a skill's name, "expert", "hold"
    segment: int = spec_field(Int(min=-1), default=-1)  # repair segment index, -1 outside one
    value: Any = spec_field(Optional(Float()), default=None)  # critic score of the chunk, if scored
    stage: int = spec_field(Int(min=-1), default=-1)


@dataclasses.dataclass(frozen=True)
class Snapshot(Message):
    """The full state of a sim (physics, task bookkeeping, RNG): restore it to rewind."""

    TYPE: ClassVar[str] = "snapshot"
    robot_id: str = spec_field(Str(nonempty=True))
    data: dict = spec_field(Tree())


@dataclasses.dataclass(frozen=True)
class PolicyRequest(Message):
    """Ask a policy or skill for a chunk: the observation, the instruction, optional noise.

    ``noise`` (H x A float32) is the flow policy's initial noise; DSRL steers it.
    """

    TYPE: ClassVar[str] = "policy_request"
    observation: Observation = spec_field(Nested(Observation))
    instruction: str = spec_field(Str())
    noise: Any = spec_field(Optional(Array("float32", (None, None))), default=None)


# --- value critic --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ValueRequest(Message):
    """Score an observation together with the chunk the policy proposes to execute."""

    TYPE: ClassVar[str] = "value_request"
    observation: Observation = spec_field(Nested(Observation))
    actions: Any = spec_field(Array("float32", (None, None)))
    instruction: str = spec_field(Str(), default="")


@dataclasses.dataclass(frozen=True)
class ValueScore(Message):
    """V(o_t, a_{t:t+H-1}) and the predicted post-chunk robot state; trigger when value < tau."""

    TYPE: ClassVar[str] = "value_score"
    value: float = spec_field(Float())
    predicted_state: Any = spec_field(Optional(Array("float32", (None,))), default=None)
    checkpoint: str = spec_field(Str(), default="")


# --- judge ---------------------------------------------------------------------------------

JUDGE_QUESTIONS = ("select", "verify", "complete")


@dataclasses.dataclass(frozen=True)
class SkillDescription(Message):
    """A skill's name and the one-line text a foundation model reads."""

    TYPE: ClassVar[str] = "skill_description"
    name: str = spec_field(Str(nonempty=True))
    description: str = spec_field(Str(nonempty=True))


@dataclasses.dataclass(frozen=True)
class JudgeRequest(Message):
    """One judge question with only the inputs the paper's fixed prompt allows.

    ``select``: which stage needs repair (and so which skill); ``verify``: was ``stage``
    repaired by ``skill``; ``complete``: is the task done.
    """

    TYPE: ClassVar[str] = "judge_request"
    question: str = spec_field(Str(choices=JUDGE_QUESTIONS))
    robot_id: str = spec_field(Str(nonempty=True))
    instruction: str = spec_field(Str(nonempty=True))
    stages: tuple = spec_field(ListOf(Str(nonempty=True)))
    skills: tuple = spec_field(ListOf(Nested(SkillDescription)))
    cameras: dict = spec_field(MapOf(Array("uint8", (None, None, 3))), default_factory=dict)
    stage: Any = spec_field(Optional(Int(min=0)), default=None)  # verify: the stage being repaired
    skill: Any = spec_field(Optional(Str(nonempty=True)), default=None)  # verify: the skill shot


@dataclasses.dataclass(frozen=True)
class JudgeVerdict(Message):
    """The judge's structured answer; ``safe_default`` marks a fallback after invalid answers."""

    TYPE: ClassVar[str] = "judge_verdict"
    question: str = spec_field(Str(choices=JUDGE_QUESTIONS))
    answer: bool = spec_field(Bool())  # select: a repair is needed; verify: repaired; complete: done
    stage: Any = spec_field(Optional(Int(min=0)), default=None)
    skill: Any = spec_field(Optional(Str(nonempty=True)), default=None)
    reason: str = spec_field(Str(), default="")
    backend: str = spec_field(Str(), default="")
    safe_default: bool = spec_field(Bool(), default=False)


# --- run bookkeeping -----------------------------------------------------------------------

EVENT_KINDS = (
    "episode_start", "episode_end", "trigger", "select", "skill_start", "verify",
    "retry", "handback", "discard", "complete", "infrastructure_failure", "hold", "note",
)


@dataclasses.dataclass(frozen=True)
class EpisodeEvent(Message):
    """A decision or milestone in a rollout (trigger, selection, verdict, retry, ...)."""

    TYPE: ClassVar[str] = "episode_event"
    robot_id: str = spec_field(Str(nonempty=True))
    episode: int = spec_field(Int(min=-1))
    step: int = spec_field(Int(min=0))
    kind: str = spec_field(Str(choices=EVENT_KINDS))
    data: dict = spec_field(Json(), default_factory=dict)


@dataclasses.dataclass(frozen=True)
class CheckpointAnnouncement(Message):
    """A new checkpoint of ``model`` is ready at ``path`` (published on a latched key)."""

    TYPE: ClassVar[str] = "checkpoint"
    model: str = spec_field(Str(nonempty=True))  # "policy/stack3", "skills", "value/stack3"
    checkpoint_id: str = spec_field(Str(nonempty=True))
    path: str = spec_field(Str(nonempty=True))
    step: int = spec_field(Int(min=0), default=0)
    parent: Any = spec_field(Optional(Str(nonempty=True)), default=None)
    metrics: dict = spec_field(Json(), default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ErrorReply(Message):
    """A server's handler failed; the client raises :class:`shared.errors.RemoteError`."""

    TYPE: ClassVar[str] = "error"
    service: str = spec_field(Str())
    kind: str = spec_field(Str(nonempty=True))  # exception type name, e.g. "WireError"
    message: str = spec_field(Str())
    field: Any = spec_field(Optional(Str()), default=None)


@dataclasses.dataclass(frozen=True)
class Command(Message):
    """A named operation with plain arguments (``reset``, ``info``, ``flush``, ...)."""

    TYPE: ClassVar[str] = "command"
    name: str = spec_field(Str(nonempty=True))
    args: dict = spec_field(Json(), default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Reply(Message):
    """A plain structured reply (``info``, ``stats``, acknowledgements)."""

    TYPE: ClassVar[str] = "reply"
    data: dict = spec_field(Json(), default_factory=dict)


# Explicit registry: type name -> class. Adding a message means adding it here.
MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        Observation, ActionChunk, StepRequest, StepResult, Frame, Snapshot, PolicyRequest, ValueRequest, ValueScore, SkillDescription,
        JudgeRequest, JudgeVerdict, EpisodeEvent, CheckpointAnnouncement, ErrorReply, Command, Reply,
    )
}


def encode(message: Message) -> bytes:
    """Message -> msgpack bytes."""
    return codec.packb(message.to_wire())


def decode(data: bytes | bytearray | memoryview, expected: type[M] | None = None) -> M | Message:
    """msgpack bytes -> validated message; ``expected`` restricts the accepted type.

    An :class:`ErrorReply` is always accepted so a client can surface a server's failure.
    """
    raw = codec.unpackb(data)
    if not isinstance(raw, dict):
        raise WireError(f"payload is a {type(raw).__name__}, not a message map")
    type_name = raw.get("type")
    cls = MESSAGE_TYPES.get(type_name) if isinstance(type_name, str) else None
    if cls is None:
        raise WireError(f"unknown message type {type_name!r}", "type")
    if expected is not None and cls is not expected and cls is not ErrorReply:
        raise WireError(f"expected a {expected.TYPE} message, got {type_name!r}", "type")
    return cls.from_wire(raw)
