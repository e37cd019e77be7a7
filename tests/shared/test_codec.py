"""msgpack-numpy codec: round trips and refusals."""

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared.codec import ALLOWED_DTYPES, packb, unpackb
from shared.errors import WireError

dtypes = st.sampled_from(sorted(ALLOWED_DTYPES)).map(np.dtype)
arrays = dtypes.flatmap(lambda d: hnp.arrays(d, hnp.array_shapes(min_dims=0, max_dims=4, max_side=6)))
scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats(allow_nan=False) | st.text()
values = st.recursive(scalars | arrays | st.binary(max_size=64),
                      lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                      max_leaves=12)


def assert_same(a, b):
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    else:
        assert a == b


@given(values)
def test_round_trip_any_payload(value):
    assert_same(value, unpackb(packb(value)))


@given(arrays)
def test_decoded_arrays_are_read_only_views(arr):
    out = unpackb(packb(arr))
    assert not out.flags.writeable


def test_non_contiguous_and_big_endian_arrays_round_trip():
    base = np.arange(24, dtype=">f4").reshape(4, 6)
    view = base[:, ::2]
    out = unpackb(packb(view))
    np.testing.assert_array_equal(out, view)
    assert out.dtype == np.dtype("<f4")


@pytest.mark.parametrize("bad", [np.array(["a"], dtype=object), np.array(["ab"]), np.zeros(2, dtype="c16"),
                                 np.zeros(1, dtype=[("x", "f4")])])
def test_unsupported_dtypes_are_refused(bad):
    with pytest.raises(WireError, match="dtype"):
        packb({"x": bad})


def test_arbitrary_objects_are_refused():
    with pytest.raises(WireError, match="cannot encode"):
        packb({"x": object()})


def test_truncated_payload_raises_wire_error():
    data = packb({"a": np.zeros((4, 4), np.float32)})
    for cut in (1, len(data) // 2, len(data) - 1):
        with pytest.raises(WireError):
            unpackb(data[:cut])


def test_garbage_and_extra_data_raise_wire_error():
    with pytest.raises(WireError):
        unpackb(b"\xc1\xc1\xc1")
    with pytest.raises(WireError):
        unpackb(packb(1) + packb(2))


@pytest.mark.parametrize("header,problem", [
    ({"dtype": "|O", "shape": [1], "data": b"x" * 8}, "not allowed"),
    ({"dtype": "<f4", "shape": [3], "data": b"x" * 8}, "need 12"),
    ({"dtype": "<f4", "shape": [-1], "data": b""}, "non-negative"),
    ({"dtype": "<f4", "shape": [1], "data": "text"}, "not bytes"),
])
def test_forged_array_headers_raise_wire_error(header, problem):
    raw = msgpack.packb({"__ndarray__": True, **header}, use_bin_type=True)
    with pytest.raises(WireError, match=problem):
        unpackb(raw)
