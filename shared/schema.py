"""Field specs: what a message field may hold, checked on construction and on decode.

A spec's ``check(value, path)`` returns the value in canonical form (tuples for lists,
numpy arrays of the declared dtype) or raises :class:`WireError` naming ``path`` and the
problem; ``to_wire(value)`` gives what the codec sends. Messages declare one spec per
field (see :mod:`shared.messages`), so validation rules live next to the field they guard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.errors import WireError

JSON_SCALARS = (str, int, float, bool, type(None))


class Spec:
    """Contract: ``check`` validates and canonicalises; ``to_wire`` is its inverse for the codec.

    ``wire_as_is`` says :meth:`Message.to_wire` may hand a checked value to the codec as it is
    (``to_wire`` would return it unchanged, or a list for a tuple, which msgpack packs alike), so
    encoding skips the call. A spec that overrides ``to_wire`` is not, unless it says so."""

    @property
    def wire_as_is(self) -> bool:
        return type(self).to_wire is Spec.to_wire

    def check(self, value: Any, path: str) -> Any:
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class Str(Spec):
    choices: tuple[str, ...] | None = None  # allowed values; None = any string
    nonempty: bool = False  # refuse ""

    def check(self, value, path):
        if not isinstance(value, str):
            raise WireError(f"expected a string, got {type(value).__name__}", path)
        if self.nonempty and not value:
            raise WireError("must not be empty", path)
        if self.choices is not None and value not in self.choices:
            raise WireError(f"{value!r} is not one of {list(self.choices)}", path)
        return value


@dataclass(frozen=True)
class Int(Spec):
    min: int | None = None  # inclusive lower bound

    def check(self, value, path):
        if type(value) is int and (self.min is None or value >= self.min):
            return value
        if isinstance(value, np.integer):
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise WireError(f"expected an integer, got {type(value).__name__}", path)
        if self.min is not None and value < self.min:
            raise WireError(f"{value} is below the minimum {self.min}", path)
        return value


@dataclass(frozen=True)
class Float(Spec):
    finite: bool = True  # refuse NaN / inf

    def check(self, value, path):
        if type(value) is float and (not self.finite or math.isfinite(value)):
            return value
        if isinstance(value, np.floating | np.integer):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WireError(f"expected a number, got {type(value).__name__}", path)
        value = float(value)
        if self.finite and not math.isfinite(value):
            raise WireError(f"must be finite, got {value}", path)
        return value


@dataclass(frozen=True)
class Bool(Spec):
    def check(self, value, path):
        if isinstance(value, np.bool_):
            value = bool(value)
        if not isinstance(value, bool):
            raise WireError(f"expected a bool, got {type(value).__name__}", path)
        return value


@dataclass(frozen=True)
class Array(Spec):
    """A numpy array of one dtype; ``shape`` entries of ``None`` match any size."""

    dtype: str  # numpy dtype name, e.g. "float32"
    shape: tuple[int | None, ...] | None = None  # None = any rank
    finite: bool = True  # refuse NaN / inf (floats only)

    def __post_init__(self) -> None:
        # Built once per spec, not per checked array: arrays are checked on every message.
        dtype = np.dtype(self.dtype)
        object.__setattr__(self, "_dtype", dtype)
        object.__setattr__(self, "_check_finite", self.finite and dtype.kind == "f")
        fixed = () if self.shape is None else tuple((i, n) for i, n in enumerate(self.shape) if n is not None)
        object.__setattr__(self, "_fixed_sizes", fixed)  # (axis, size) of the axes whose size is given

    def check(self, value, path):
        if not isinstance(value, np.ndarray):
            raise WireError(f"expected a numpy array, got {type(value).__name__}", path)
        if value.dtype is not self._dtype and value.dtype != self._dtype:
            raise WireError(f"dtype {value.dtype} where {self.dtype} is required", path)
        if self.shape is not None:
            shape = value.shape
            ok = len(shape) == len(self.shape)
            if ok:
                for axis, size in self._fixed_sizes:
                    if shape[axis] != size:
                        ok = False
                        break
            if not ok:
                want = tuple("*" if n is None else n for n in self.shape)
                raise WireError(f"shape {value.shape} where {want} is required", path)
        if self._check_finite and not _all_finite(value):
            raise WireError("contains NaN or inf", path)
        return value


def _all_finite(value: np.ndarray) -> bool:
    # count_nonzero is C all the way down; ndarray.all() goes through a Python wrapper that
    # costs ~2x on the small arrays messages carry.
    return np.count_nonzero(np.isfinite(value)) == value.size


@dataclass(frozen=True)
class Optional(Spec):
    inner: Spec

    def check(self, value, path):
        return None if value is None else self.inner.check(value, path)

    def to_wire(self, value):
        return None if value is None else self.inner.to_wire(value)

    @property
    def wire_as_is(self) -> bool:
        return self.inner.wire_as_is


@dataclass(frozen=True)
class ListOf(Spec):
    item: Spec

    def check(self, value, path):
        if not isinstance(value, list | tuple):
            raise WireError(f"expected a list, got {type(value).__name__}", path)
        return tuple(self.item.check(v, f"{path}[{i}]") for i, v in enumerate(value))

    def to_wire(self, value):
        return [self.item.to_wire(v) for v in value]

    @property
    def wire_as_is(self) -> bool:
        return self.item.wire_as_is


@dataclass(frozen=True)
class MapOf(Spec):
    """A dict with string keys (e.g. camera name -> image)."""

    item: Spec

    def check(self, value, path):
        if not isinstance(value, dict):
            raise WireError(f"expected a map, got {type(value).__name__}", path)
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or not k:
                raise WireError(f"map key {k!r} is not a non-empty string", path)
            out[k] = self.item.check(v, f"{path}.{k}")
        return out

    def to_wire(self, value):
        return {k: self.item.to_wire(v) for k, v in value.items()}

    @property
    def wire_as_is(self) -> bool:
        return self.item.wire_as_is


@dataclass(frozen=True)
class Json(Spec):
    """Free-form JSON-like data (str/int/float/bool/None, lists, string-keyed maps), finite floats."""

    def check(self, value, path):
        if isinstance(value, dict):
            for k, v in value.items():
                if not isinstance(k, str):
                    raise WireError(f"map key {k!r} is not a string", path)
                self.check(v, f"{path}.{k}")
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                self.check(v, f"{path}[{i}]")
        elif isinstance(value, float) and not math.isfinite(value):
            raise WireError(f"must be finite, got {value}", path)
        elif not isinstance(value, JSON_SCALARS):
            raise WireError(f"{type(value).__name__} is not JSON-like data", path)
        return value


@dataclass(frozen=True)
class Tree(Json):
    """JSON-like data that may also hold numpy arrays of allowed dtypes (e.g. a sim snapshot)."""

    def check(self, value, path):
        if isinstance(value, np.ndarray):
            return value
        if isinstance(value, dict):
            for k, v in value.items():
                if not isinstance(k, str):
                    raise WireError(f"map key {k!r} is not a string", path)
                self.check(v, f"{path}.{k}")
            return value
        if isinstance(value, list | tuple):
            for i, v in enumerate(value):
                self.check(v, f"{path}[{i}]")
            return value
        return super().check(value, path)


@dataclass(frozen=True)
class Nested(Spec):
    """Another message class embedded as a field."""

    cls: type

    def check(self, value, path):
        if isinstance(value, self.cls):
            return value
        if isinstance(value, dict):
            try:
                return self.cls.from_wire(value)
            except WireError as exc:
                raise WireError(exc.problem, f"{path}.{exc.field}" if exc.field else path) from None
        raise WireError(f"expected a {self.cls.TYPE} message, got {type(value).__name__}", path)

    def to_wire(self, value):
        return value.to_wire()
