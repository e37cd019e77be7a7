"""Pooled statistics: aggregating per-part stats equals the stats of all frames at once."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.dataset.stats import ImageStatsAccumulator, aggregate, column_stats


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 30), min_size=1, max_size=5), st.integers(0, 2**31 - 1))
def test_aggregate_equals_stats_of_concatenation(lengths, seed):
    rng = np.random.default_rng(seed)
    parts = [rng.normal(3.0, 2.0, (n, 4)) for n in lengths]
    whole = column_stats(np.concatenate(parts))
    pooled = aggregate([{"x": column_stats(p)} for p in parts])["x"]
    for name in ("min", "max", "mean", "std", "count"):
        np.testing.assert_allclose(pooled[name], whole[name], rtol=1e-9, atol=1e-12)


def test_nan_values_are_left_out():
    s = column_stats(np.array([1.0, np.nan, 3.0]))
    assert s["mean"][0] == 2.0 and s["count"].tolist() == [2]
    empty = aggregate([{"value": column_stats(np.array([np.nan]))}])["value"]
    assert np.isnan(empty["mean"][0]) and empty["count"].tolist() == [0]


def test_image_histogram_stats_are_exact():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (5, 8, 9, 3), dtype=np.uint8)
    acc = ImageStatsAccumulator()
    for image in images:
        acc.add(image)
    result = acc.result()
    flat = images.reshape(-1, 3) / 255.0
    np.testing.assert_allclose(result["mean"], flat.mean(0), rtol=1e-12)
    np.testing.assert_allclose(result["std"], flat.std(0), rtol=1e-9)
    np.testing.assert_array_equal(result["min"], flat.min(0))
    np.testing.assert_array_equal(result["max"], flat.max(0))
    assert result["count"].tolist() == [5]


def test_shared_dataset_does_not_import_torch():
    code = "import sys, shared.dataset; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
