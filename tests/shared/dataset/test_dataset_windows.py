"""Training windows, filters and merging several datasets."""

from __future__ import annotations

import numpy as np
import pytest
from dataset_helpers import make_frame, new_dataset, noise_image, write_episode

import shared.dataset.reader as reader_module
from shared.dataset import DatasetError, DatasetReader, WindowFilters


def _repair(t: int) -> dict:
    """Frames 3..6: accepted repair segment 0 by skill 'regrasp'; 8..9: rejected segment 1."""
    if 3 <= t < 7:
        return {"control_source": "regrasp", "segment_index": 0, "segment_accepted": True}
    if 8 <= t < 10:
        return {"control_source": "regrasp", "segment_index": 1, "segment_accepted": False}
    return {}


@pytest.fixture
def two_datasets(tmp_path):
    d0, r0 = tmp_path / "d0", tmp_path / "r0"
    with new_dataset(d0, lossless=True) as w:
        write_episode(w, 12, seed=0, image=noise_image)
        write_episode(w, 6, seed=1, kind="eval", image=noise_image)
    with new_dataset(r0, lossless=True) as w:
        write_episode(w, 12, seed=2, kind="shooting", frame_extra=_repair, image=noise_image, round=1)
    return d0, r0


def test_window_contents_and_padding(two_datasets):
    d0, _ = two_datasets
    ds = DatasetReader(d0).windows(horizon=4)
    assert len(ds) == 18
    w = ds[10]
    assert set(w) == {"observation.state", "observation.environment_state", "observation.images.front", "task",
                      "action", "action_is_pad", "stage", "value", "episode_index", "frame_index", "source"}
    frame = lambda t: make_frame(t, 0, noise_image)  # noqa: E731
    np.testing.assert_array_equal(w["observation.state"], frame(10)["observation.state"])
    np.testing.assert_array_equal(w["observation.images.front"], frame(10)["observation.images.front"])
    assert w["action"].shape == (4, 7) and w["action"].dtype == np.float32
    np.testing.assert_array_equal(w["action"], np.stack([frame(t)["action"] for t in (10, 11, 11, 11)]))
    assert w["action_is_pad"].tolist() == [False, False, True, True]
    assert (w["episode_index"], w["frame_index"], w["source"], w["task"]) == (0, 10, 0, "stack the cubes")
    assert ds[12]["episode_index"] == 1 and ds[12]["frame_index"] == 0


def test_episode_filters(two_datasets):
    d0, _ = two_datasets
    reader = DatasetReader(d0)
    assert len(reader.windows(horizon=2, episodes=[1])) == 6
    assert len(reader.windows(horizon=2, episodes=lambda e: e["kind"] == "demo")) == 12
    assert len(reader.windows(horizon=2, filters=WindowFilters(episodes=lambda e: e["kind"] == "shooting"))) == 0
    with pytest.raises(DatasetError, match="out of range"):
        reader.windows(episodes=[5])


def test_accepted_repairs_only(two_datasets):
    _, r0 = two_datasets
    ds = DatasetReader(r0).windows(horizon=3, accepted_repairs_only=True)
    assert [w["frame_index"] for w in ds] == [3, 4, 5, 6]
    last = ds[3]  # the chunk stops where the accepted segment stops
    assert last["action_is_pad"].tolist() == [False, True, True]
    np.testing.assert_array_equal(last["action"][2], make_frame(6, 2)["action"])


def test_state_only_never_decodes_video(two_datasets, monkeypatch):
    d0, _ = two_datasets

    def refuse(*args, **kwargs):
        raise AssertionError("video decoded in state-only mode")

    monkeypatch.setattr(reader_module, "decode_video", refuse)
    ds = DatasetReader(d0).windows(horizon=4, images=False)
    items = list(ds)
    assert len(items) == 18 and "observation.images.front" not in items[0]


def test_merge_keeps_sources_and_weights(two_datasets):
    d0, r0 = two_datasets
    merged = DatasetReader.merge([d0, r0], weights=[1.0, 3.0])
    assert merged.num_episodes == 3 and merged.num_frames == 30
    assert [e["source"] for e in merged.episodes] == [0, 0, 1]
    assert [e["episode_index"] for e in merged.episodes] == [0, 1, 0]
    ds = merged.windows(horizon=2)
    assert len(ds) == 30
    assert ds[18]["source"] == 1 and ds[18]["episode_index"] == 0 and ds[18]["task"] == "stack the cubes"
    assert ds.window_index()[18] == (1, 0, 0)
    weights = ds.sample_weights
    assert weights.sum() == pytest.approx(1.0)
    assert weights[:18].sum() == pytest.approx(0.25) and weights[18:].sum() == pytest.approx(0.75)
    np.testing.assert_array_equal(ds[18]["observation.images.front"], noise_image(0, 2))
    repairs = merged.windows(horizon=2, accepted_repairs_only=True, episodes=lambda e: e["source"] == 1)
    assert len(repairs) == 4


def test_merged_stats_pool_all_frames(two_datasets):
    d0, r0 = two_datasets
    merged = DatasetReader.merge([d0, r0])
    actions = np.concatenate([merged.load_episode(i, images=False)["action"] for i in range(3)]).astype(np.float64)
    stats = merged.stats["action"]
    np.testing.assert_allclose(stats["mean"], actions.mean(0), rtol=1e-9)
    np.testing.assert_allclose(stats["std"], actions.std(0), rtol=1e-9)
    np.testing.assert_array_equal(stats["max"], actions.max(0))
    assert stats["count"].tolist() == [30]
    assert merged.stats["observation.images.front"]["mean"].shape == (3, 1, 1)


def test_merge_rejects_different_features(tmp_path, two_datasets):
    d0, _ = two_datasets
    other = tmp_path / "other"
    features = {"observation.state": {"dtype": "float32", "shape": [2], "names": None},
                "action": {"dtype": "float32", "shape": [7], "names": None}}
    new_dataset(other, features=features).close()
    with pytest.raises(DatasetError, match="features differ"):
        DatasetReader.merge([d0, other])
    with pytest.raises(DatasetError, match="weights"):
        DatasetReader.merge([d0, d0], weights=[1.0])


def test_seek_decoding_matches_cached_decoding(two_datasets):
    d0, _ = two_datasets
    reader = DatasetReader(d0)
    cached, seeking = reader.windows(horizon=2), reader.windows(horizon=2, image_cache_mb=0)
    assert cached.caches_images and not seeking.caches_images
    for k in (17, 0, 11, 5, 12):  # out of order: random access
        np.testing.assert_array_equal(seeking[k]["observation.images.front"], cached[k]["observation.images.front"])
