"""Write → read round trip: every column, images exact (lossless) or within codec tolerance (h264)."""

from __future__ import annotations

import math

import av
import numpy as np
import pytest
from dataset_helpers import FEATURES, make_frame, new_dataset, noise_image, smooth_image, write_episode

from shared.dataset import DatasetError, DatasetReader, validate


def _extras(t: int) -> dict:
    skill = 5 <= t < 9
    return {"control_source": "regrasp" if skill else "policy", "segment_index": 0 if skill else -1,
            "segment_accepted": skill, "value": float("nan") if t == 0 else t / 10, "stage": t // 6}


def test_round_trip_every_column_lossless_exact(tmp_path):
    with new_dataset(tmp_path / "ds", lossless=True) as w:
        write_episode(w, 12, seed=0, frame_extra=_extras, image=noise_image, round=2, judge_verdict={"done": True},
                      policy_checkpoint="ckpt-7", note="hello")
        write_episode(w, 5, seed=1, task="open the drawer", kind="shooting", image=noise_image)
    r = DatasetReader(tmp_path / "ds")
    assert r.num_episodes == 2 and r.num_frames == 17 and r.fps == 10
    ep = r.load_episode(0)
    for t in range(12):
        want = make_frame(t, 0, noise_image)
        for key in ("observation.state", "observation.environment_state", "action"):
            np.testing.assert_array_equal(ep[key][t], want[key])
        np.testing.assert_array_equal(ep["observation.images.front"][t], want["observation.images.front"])
    np.testing.assert_array_equal(ep["frame_index"], np.arange(12))
    np.testing.assert_allclose(ep["timestamp"], np.arange(12) / 10, atol=1e-6)
    assert ep["episode_index"].tolist() == [0] * 12 and ep["index"].tolist() == list(range(12))
    assert ep["control_source"][5] == "regrasp" and ep["control_source"][0] == "policy"
    assert ep["intervention"].tolist() == [5 <= t < 9 for t in range(12)]  # default: a skill acted
    assert ep["segment_index"].tolist() == [0 if 5 <= t < 9 else -1 for t in range(12)]
    assert math.isnan(ep["value"][0]) and ep["value"][3] == pytest.approx(0.3)
    assert ep["stage"].tolist() == [t // 6 for t in range(12)]
    assert ep["task"] == "stack the cubes"
    ep1 = r.load_episode(1)
    assert ep1["task"] == "open the drawer" and ep1["index"].tolist() == list(range(12, 17))
    assert ep1["task_index"].tolist() == [1] * 5
    meta0, meta1 = r.episodes
    assert meta0["kind"] == "demo" and meta0["round"] == 2 and meta0["success"] is True
    assert meta0["judge_verdict"] == {"done": True} and meta0["policy_checkpoint"] == "ckpt-7"
    assert meta0["meta"] == {"seed": 0, "note": "hello"} and meta0["failure_events"] == []
    assert meta1["kind"] == "shooting" and meta1["round"] == -1 and meta1["success"] is False


@pytest.mark.parametrize("codec", ["h264", "av1"])
def test_lossy_codecs_within_tolerance(tmp_path, codec):
    if codec == "av1" and "libsvtav1" not in av.codecs_available:
        pytest.skip("this PyAV build has no libsvtav1")
    with new_dataset(tmp_path / "ds", video_codec=codec) as w:
        write_episode(w, 20, seed=3)
    assert validate(tmp_path / "ds").ok
    frames = DatasetReader(tmp_path / "ds").load_episode(0)["observation.images.front"]
    want = np.stack([smooth_image(t, 3) for t in range(20)])
    assert frames.shape == want.shape
    assert np.abs(frames.astype(int) - want).mean() < 4.0


def test_stats_match_data(tmp_path):
    with new_dataset(tmp_path / "ds", lossless=True) as w:
        write_episode(w, 7, seed=0, frame_extra=_extras)
        write_episode(w, 9, seed=1, frame_extra=_extras)
    r = DatasetReader(tmp_path / "ds")
    actions = np.concatenate([r.load_episode(i)["action"] for i in range(2)]).astype(np.float64)
    s = r.stats["action"]
    np.testing.assert_allclose(s["mean"], actions.mean(0), rtol=1e-9)
    np.testing.assert_allclose(s["std"], actions.std(0), rtol=1e-9)
    np.testing.assert_array_equal(s["min"], actions.min(0))
    assert s["count"].tolist() == [16]
    values = np.concatenate([r.load_episode(i)["value"] for i in range(2)])
    assert r.stats["value"]["mean"][0] == pytest.approx(np.nanmean(values))
    images = np.concatenate([r.load_episode(i)["observation.images.front"] for i in range(2)]) / 255.0
    img = r.stats["observation.images.front"]
    assert img["mean"].shape == (3, 1, 1)
    np.testing.assert_allclose(img["mean"].reshape(3), images.reshape(-1, 3).mean(0), rtol=1e-9)
    np.testing.assert_allclose(img["std"].reshape(3), images.reshape(-1, 3).std(0), rtol=1e-7)


@pytest.mark.parametrize("field, value, match", [
    ("action", np.zeros(6, np.float32), "'action' has shape"),
    ("action", np.full(7, np.nan, np.float32), "'action' has non-finite"),
    ("observation.images.front", np.zeros((32, 48, 3), np.float32), "must be a uint8"),
    ("stage", 1.5, "'stage' must be an integer"),
    ("control_source", 3, "'control_source' must be a str"),
    ("timestamp", 0.0, "set by the writer"),
    ("bogus", 1, "unknown field"),
])
def test_invalid_frames_name_the_field(tmp_path, field, value, match):
    with new_dataset(tmp_path / "ds") as w:
        w.begin_episode(task="x")
        frame = make_frame(0)
        frame[field] = value
        with pytest.raises(DatasetError, match=match):
            w.add_frame(frame)
        w.add_frame(make_frame(0))  # the rejected frame left nothing behind
        assert w.current_length == 1


def test_missing_field_and_misuse(tmp_path):
    with new_dataset(tmp_path / "ds") as w:
        with pytest.raises(DatasetError, match="no episode is open"):
            w.add_frame(make_frame(0))
        w.begin_episode(task="x")
        frame = make_frame(0)
        del frame["observation.state"]
        with pytest.raises(DatasetError, match="missing field 'observation.state'"):
            w.add_frame(frame)
        with pytest.raises(DatasetError, match="no frames"):
            w.commit_episode()
        with pytest.raises(DatasetError, match="still open"):
            w.begin_episode(task="y")
    with pytest.raises(DatasetError, match="not empty"):
        new_dataset(tmp_path / "ds")
    with pytest.raises(DatasetError, match="dtype"):
        new_dataset(tmp_path / "other", features={**FEATURES, "x": {"dtype": "float16", "shape": [1]}})
