"""msgpack with numpy arrays as raw bytes + dtype + shape. Never pickle.

An array travels as the map ``{"__ndarray__": true, "dtype": "<f4", "shape": [16, 7],
"data": <bytes>}``: readable from any language with a msgpack library. Decoding does not
copy the array again: it is a read-only view of the ``bytes`` msgpack unpacks its data into
(msgpack's one copy; Zenoh 1.10's Python ``ZBytes`` has no buffer protocol, so a received
payload is one ``to_bytes()`` copy before that). Only fixed-size numeric and bool
dtypes are accepted; object, string and structured dtypes are refused because they would
need pickle or a second schema.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from shared.errors import WireError

_ARRAY_TAG = "__ndarray__"
# Explicit allow-list: byte order is always written little-endian.
ALLOWED_DTYPES = frozenset(
    np.dtype(d).str
    for d in ("bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
              "float16", "float32", "float64")
)


# dtype -> (its wire string or None when refused, whether the array must be converted to it);
# filled as dtypes are met (a handful per process), so encoding builds no dtype string per array
_WIRE_DTYPE: dict[np.dtype, tuple[str | None, bool]] = {}


def _wire_dtype(dtype: np.dtype) -> tuple[str | None, bool]:
    known = _WIRE_DTYPE.get(dtype)
    if known is None:
        little = dtype.newbyteorder("<") if dtype.byteorder == ">" else dtype
        wire = little.str if little.str in ALLOWED_DTYPES else None
        known = _WIRE_DTYPE[dtype] = (wire, wire != dtype.str)
    return known


def _encode_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        wire, convert = _wire_dtype(obj.dtype)
        if wire is None:
            raise WireError(f"array dtype {obj.dtype} cannot be sent (allowed: numeric and bool)")
        if convert or not obj.flags.c_contiguous:
            obj = np.ascontiguousarray(obj, dtype=wire)
        return {_ARRAY_TAG: True, "dtype": wire, "shape": list(obj.shape), "data": obj.data}
    if isinstance(obj, np.generic):
        return obj.item()
    raise WireError(f"cannot encode a value of type {type(obj).__name__}")


# dtype string -> np.dtype, so decoding an array parses no dtype string (this runs per array, per frame)
_DTYPES = {d: np.dtype(d) for d in ALLOWED_DTYPES}


def _decode_hook(obj: dict) -> Any:
    if obj.get(_ARRAY_TAG) is not True:
        return obj
    dtype, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    known = _DTYPES.get(dtype) if isinstance(dtype, str) else None
    if known is None:
        raise WireError(f"array dtype {dtype!r} is not allowed")
    size = known.itemsize
    if type(shape) is not list:
        raise WireError(f"array shape {shape!r} is not a list of non-negative ints")
    for n in shape:
        if type(n) is not int or n < 0:
            raise WireError(f"array shape {shape!r} is not a list of non-negative ints")
        size *= n
    if type(data) is not bytes and not isinstance(data, bytearray | memoryview):
        raise WireError("array data is not bytes")
    if len(data) != size:
        raise WireError(f"array data has {len(data)} bytes, dtype {dtype} and shape {shape} need {size}")
    # one constructor call: a third of frombuffer + reshape's time (a camera frame's decode)
    return np.ndarray(shape, known, data)


def packb(obj: Any) -> bytes:
    """Encode ``obj`` (dicts, lists, scalars, str, bytes, numpy arrays) to msgpack bytes."""
    try:
        return msgpack.packb(obj, default=_encode_default, use_bin_type=True)
    except WireError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise WireError(f"cannot encode payload: {exc}") from exc


def unpackb(data: bytes | bytearray | memoryview) -> Any:
    """Decode msgpack bytes produced by :func:`packb`; any malformed input raises WireError."""
    try:
        return msgpack.unpackb(data, object_hook=_decode_hook, raw=False, strict_map_key=True)
    except WireError:
        raise
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as exc:
        raise WireError(f"payload is not valid msgpack ({type(exc).__name__}: {exc})") from exc
