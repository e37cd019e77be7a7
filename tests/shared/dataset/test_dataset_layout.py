"""The on-disk layout against LeRobot v3.0, the validator, corrupt files and the CLI."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from dataset_helpers import new_dataset, write_episode

from shared.dataset import DatasetError, DatasetReader
from shared.dataset.cli import main as cli_main
from shared.dataset.validate import validate

V3_INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
                "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
                "features"}


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "ds"
    with new_dataset(root) as w:
        write_episode(w, 6, seed=0)
        write_episode(w, 4, seed=1, task="open the drawer", kind="eval",
                      frame_extra=lambda t: {"control_source": "regrasp", "segment_index": 0,
                                             "segment_accepted": True} if t >= 2 else {})
    return root


def test_v3_layout_and_fields(dataset):
    files = {str(p.relative_to(dataset)) for p in dataset.rglob("*") if p.is_file() and not p.name.startswith(".")}
    assert files == {
        "meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet",
        "videos/observation.images.front/chunk-000/file-000.mp4",
        "videos/observation.images.front/chunk-000/file-001.mp4",
    }
    info = json.loads((dataset / "meta/info.json").read_text())
    assert set(info) == V3_INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["robot_type"] == "floating_gripper"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 10, 2)
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    feats = info["features"]
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[name]["shape"] == [1] and feats[name]["names"] is None
    assert feats["timestamp"]["dtype"] == "float32" and feats["index"]["dtype"] == "int64"
    cam = feats["observation.images.front"]
    assert cam["dtype"] == "video" and cam["shape"] == [32, 48, 3] and cam["names"] == ["height", "width", "channels"]
    assert cam["info"]["video.codec"] == "h264" and cam["info"]["video.fps"] == 10
    assert {feats[k]["dtype"] for k in ("control_source", "intervention", "segment_index", "value")} == {
        "string", "bool", "int64", "float32"}

    tasks = pq.read_table(dataset / "meta/tasks.parquet")
    assert tasks.column("task").to_pylist() == ["stack the cubes", "open the drawer"]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]  # pandas index = task

    episodes = pq.read_table(dataset / "meta/episodes/chunk-000/file-000.parquet")
    row = episodes.to_pylist()[1]
    assert row["tasks"] == ["open the drawer"] and row["length"] == 4
    assert (row["dataset_from_index"], row["dataset_to_index"]) == (6, 10)
    assert (row["data/chunk_index"], row["data/file_index"]) == (0, 1)
    assert row["videos/observation.images.front/from_timestamp"] == 0.0
    assert row["videos/observation.images.front/to_timestamp"] == pytest.approx(0.4)
    assert row["stats/action/mean"] and row["stats/observation.images.front/mean"].__len__() == 3
    assert row["kind"] == "eval"

    data = pq.read_table(dataset / "data/chunk-000/file-001.parquet")
    assert data.schema.field("observation.state").type == pa.list_(pa.float32(), 4)
    assert data.schema.field("timestamp").type == pa.float32()
    assert data.column("index").to_pylist() == [6, 7, 8, 9]
    assert "observation.images.front" not in data.column_names  # cameras live in the videos

    stats = json.loads((dataset / "meta/stats.json").read_text())
    assert set(stats["action"]) == {"min", "max", "mean", "std", "count"}
    assert stats["observation.images.front"]["mean"].__len__() == 3
    assert validate(dataset).ok


def test_corrupt_files_name_the_file(dataset):
    data = dataset / "data/chunk-000/file-001.parquet"
    data.write_bytes(data.read_bytes()[:100])
    video = dataset / "videos/observation.images.front/chunk-000/file-000.mp4"
    video.write_bytes(b"\0" * 64)
    reader = DatasetReader(dataset)
    with pytest.raises(DatasetError, match="file-001.parquet"):
        reader.load_episode(1)
    with pytest.raises(DatasetError, match="file-000.mp4"):
        reader.load_episode(0)
    report = validate(dataset)
    assert not report.ok
    assert any("file-001.parquet" in e for e in report.errors) and any("file-000.mp4" in e for e in report.errors)
    (dataset / "meta/info.json").write_text("{not json")
    with pytest.raises(DatasetError, match="info.json"):
        DatasetReader(dataset)


def test_validate_catches_misalignment(dataset, tmp_path):
    # swap in a video with one frame fewer than the data rows
    short = tmp_path / "short"
    with new_dataset(short) as w:
        write_episode(w, 5, seed=0)
    src = short / "videos/observation.images.front/chunk-000/file-000.mp4"
    (dataset / "videos/observation.images.front/chunk-000/file-000.mp4").write_bytes(src.read_bytes())
    report = validate(dataset)
    assert any("5 video frames, data has 6 rows" in e for e in report.errors)


def test_cli_info_and_validate(dataset, capsys):
    assert cli_main(["info", str(dataset)]) == 0
    out = capsys.readouterr().out
    assert "episodes     2" in out and "regrasp" in out and "1 accepted segment(s), 2 frames" in out
    assert cli_main(["info", "--json", str(dataset)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["controllers"]["policy"]["frames"] == 8 and summary["kinds"] == {"demo": 1, "eval": 1}
    assert cli_main(["validate", str(dataset)]) == 0
    (dataset / "meta/episodes/chunk-000/file-000.parquet").write_bytes(b"garbage")
    assert cli_main(["validate", str(dataset)]) == 1
    err = capsys.readouterr().err
    assert "file-000.parquet" in err and "INVALID" in err
    assert cli_main(["info", str(dataset / "missing")]) == 1


def test_chunk_rollover(tmp_path):
    root = tmp_path / "ds"
    with new_dataset(root, chunks_size=2) as w:
        for seed in range(3):
            write_episode(w, 3, seed=seed)
    assert (root / "data/chunk-001/file-000.parquet").exists()
    assert (root / "videos/observation.images.front/chunk-001/file-000.mp4").exists()
    row = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()[2]
    assert (row["data/chunk_index"], row["data/file_index"]) == (1, 0)
    assert validate(root).ok and DatasetReader(root).load_episode(2)["episode_index"].tolist() == [2, 2, 2]
