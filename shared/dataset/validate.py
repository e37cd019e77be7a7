"""Offline validation of a dataset directory against the v3.0 layout and skillshot's own columns.

``validate(root)`` returns errors (the dataset is not valid) and warnings (leftovers of an interrupted
writer, harmless to readers and removed by ``DatasetWriter.open``). Video/data alignment is checked
from packet timestamps, without decoding: every video must hold exactly one frame per data row, frame
``i`` at ``i / fps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.dataset import layout as L
from shared.dataset.layout import DatasetError
from shared.dataset.meta import (
    arrow_type,
    episodes_files,
    read_episode_rows,
    read_parquet,
    read_schema,
    read_tasks,
    stat_features,
)
from shared.dataset.stats import STAT_NAMES
from shared.dataset.video import probe_video

TIME_TOLERANCE_S = 1e-3
REQUIRED_INFO_KEYS = ("codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
                      "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
                      "data_path", "video_path", "features")
REQUIRED_EPISODE_COLUMNS = ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                            "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                            "meta/episodes/file_index", *L.EPISODE_EXTRA_COLUMNS)


@dataclass
class Report:
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors


def validate(root: str | Path) -> Report:
    """Check everything about ``root``; never raises for a broken dataset (problems go in the report)."""
    root = Path(root)
    report = Report()
    try:
        _validate(root, report)
    except DatasetError as exc:
        report.errors.append(str(exc))
    return report


def _validate(root: Path, report: Report) -> None:
    info = L.load_json(root / L.INFO_PATH)
    err = report.errors.append
    info_path = root / L.INFO_PATH
    missing = [k for k in REQUIRED_INFO_KEYS if k not in info]
    if missing:
        raise DatasetError(f"{info_path}: missing keys {missing}")
    if info["codebase_version"] != L.CODEBASE_VERSION:
        err(f"{info_path}: codebase_version {info['codebase_version']!r}, expected {L.CODEBASE_VERSION!r}")
    if info["data_path"] != L.DATA_PATH:
        err(f"{info_path}: data_path {info['data_path']!r}, expected {L.DATA_PATH!r}")
    features: dict[str, dict[str, Any]] = info["features"]
    _check_features(features, info_path, report)
    if L.video_keys(features) and info["video_path"] != L.VIDEO_PATH:
        err(f"{info_path}: video_path {info['video_path']!r}, expected {L.VIDEO_PATH!r}")
    if report.errors:
        return
    committed = int(info["total_episodes"])
    if info["splits"] != {"train": f"0:{committed}"}:
        err(f"{info_path}: splits {info['splits']} do not cover episodes 0:{committed}")
    tasks = read_tasks(root)
    if len(tasks) < int(info["total_tasks"]):
        err(f"{root / L.TASKS_PATH}: {len(tasks)} tasks, info.json says {info['total_tasks']}")
    elif len(tasks) > int(info["total_tasks"]):
        report.warnings.append(f"{root / L.TASKS_PATH}: {len(tasks) - int(info['total_tasks'])} task(s) of an "
                               "uncommitted episode (dropped when a writer reopens the dataset)")
    rows = _check_episodes(root, info, tasks, report)
    for row in rows:
        _check_episode_files(root, info, tasks, row, report)
    _check_stats(root, info, report)
    _check_leftovers(root, info, report)


def _check_features(features: dict[str, dict[str, Any]], info_path: Path, report: Report) -> None:
    for name, spec in {**L.STANDARD_FEATURES, **L.EXTRA_FEATURES}.items():
        if name not in features:
            report.errors.append(f"{info_path}: feature {name!r} missing")
        elif features[name].get("dtype") != spec["dtype"] or list(features[name].get("shape", [])) != spec["shape"]:
            report.errors.append(f"{info_path}: feature {name!r} must be {spec['dtype']} {spec['shape']}")
    for name, spec in features.items():
        if not {"dtype", "shape", "names"} <= set(spec):
            report.errors.append(f"{info_path}: feature {name!r} needs dtype, shape and names")
        elif spec["dtype"] not in L.DTYPES:
            report.errors.append(f"{info_path}: feature {name!r} has unsupported dtype {spec['dtype']!r}")
        elif spec["dtype"] == "video" and ("info" not in spec or len(spec["shape"]) != 3):
            report.errors.append(f"{info_path}: video feature {name!r} needs shape [H, W, 3] and an info block")
    if "action" not in features:
        report.errors.append(f"{info_path}: feature 'action' missing")


def _check_episodes(root: Path, info: dict[str, Any], tasks: list[str], report: Report) -> list[dict[str, Any]]:
    path = root / L.EPISODES_DIR
    err = report.errors.append
    committed = int(info["total_episodes"])
    files = episodes_files(root)
    if not files:
        err(f"{path}: no episodes file (chunk-CCC/file-FFF.parquet)")
        return []
    columns = [*REQUIRED_EPISODE_COLUMNS]
    for key in L.video_keys(info["features"]):
        columns += [f"videos/{key}/{c}" for c in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
    columns += [f"stats/{k}/{s}" for k in stat_features(info["features"]) for s in STAT_NAMES]
    for _, file in files:
        names = set(read_schema(file).names)
        absent = [c for c in columns if c not in names]
        if committed and absent:
            err(f"{file}: missing columns {absent[:8]}{' …' if len(absent) > 8 else ''}")
            return []
    rows = read_episode_rows(root)
    kept = [r for r in rows if r["episode_index"] < committed]
    if len(rows) > len(kept):
        report.warnings.append(f"{path}: {len(rows) - len(kept)} row(s) of uncommitted episodes "
                               "(dropped when a writer reopens the dataset)")
    if [r["episode_index"] for r in kept] != list(range(committed)):
        err(f"{path}: episode_index values are not 0..{committed - 1}")
        return []
    expected_from = 0
    for r in kept:
        where = f"{path}: episode {r['episode_index']}"
        if r["dataset_from_index"] != expected_from or r["dataset_to_index"] - r["dataset_from_index"] != r["length"]:
            err(f"{where}: dataset_from/to_index {r['dataset_from_index']}..{r['dataset_to_index']} "
                f"do not follow the previous episode or match length {r['length']}")
        if r["length"] <= 0:
            err(f"{where}: length {r['length']}")
        if not r["tasks"] or any(t not in tasks for t in r["tasks"]):
            err(f"{where}: tasks {r['tasks']} not in {root / L.TASKS_PATH}")
        if r["kind"] not in L.EPISODE_KINDS:
            err(f"{where}: kind {r['kind']!r} is not one of {L.EPISODE_KINDS}")
        expected_from = r["dataset_to_index"]
    if expected_from != int(info["total_frames"]):
        err(f"{root / L.INFO_PATH}: total_frames {info['total_frames']}, episodes hold {expected_from}")
    return kept


def _check_episode_files(root: Path, info: dict[str, Any], tasks: list[str], row: dict[str, Any],
                         report: Report) -> None:
    features, fps, chunks = info["features"], int(info["fps"]), int(info["chunks_size"])
    ep, length = int(row["episode_index"]), int(row["length"])
    err = report.errors.append
    errors_before = len(report.errors)
    path = root / L.data_relpath(ep, chunks)
    try:
        table = read_parquet(path)
    except DatasetError as exc:
        err(str(exc))
        return
    for name in L.data_keys(features):
        if name not in table.column_names:
            err(f"{path}: column {name!r} missing")
        elif table.schema.field(name).type != arrow_type(features[name]):
            err(f"{path}: column {name!r} has type {table.schema.field(name).type}, "
                f"expected {arrow_type(features[name])}")
    if table.num_rows != length:
        err(f"{path}: {table.num_rows} rows, episode {ep} has length {length}")
    if len(report.errors) > errors_before or not row["tasks"] or row["tasks"][0] not in tasks:
        return
    col = {n: table.column(n).to_numpy() for n in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
    frames = np.arange(length)
    if not np.array_equal(col["frame_index"], frames):
        err(f"{path}: frame_index is not 0..{length - 1}")
    if not np.all(col["episode_index"] == ep):
        err(f"{path}: episode_index column is not {ep} throughout")
    if not np.array_equal(col["index"], row["dataset_from_index"] + frames):
        err(f"{path}: index column does not run {row['dataset_from_index']}..{row['dataset_to_index'] - 1}")
    if np.abs(col["timestamp"] - frames / fps).max() > TIME_TOLERANCE_S:
        err(f"{path}: timestamp is not frame_index / fps")
    if not np.all(col["task_index"] == tasks.index(row["tasks"][0])):
        err(f"{path}: task_index does not match the episode's task {row['tasks'][0]!r}")
    for key in L.video_keys(features):
        _check_video(root / L.video_relpath(key, ep, chunks), key, row, features[key], fps, report)


def _check_video(path: Path, key: str, row: dict[str, Any], spec: dict[str, Any], fps: int, report: Report) -> None:
    length = int(row["length"])
    try:
        probe = probe_video(path)
    except DatasetError as exc:
        report.errors.append(str(exc))
        return
    height, width, _ = spec["shape"]
    if (probe["height"], probe["width"]) != (height, width):
        report.errors.append(f"{path}: {probe['width']}x{probe['height']}, feature {key!r} is {width}x{height}")
    stamps = probe["timestamps"]
    if len(stamps) != length:
        report.errors.append(f"{path}: {len(stamps)} video frames, data has {length} rows")
    elif np.abs(stamps - np.arange(length) / fps).max() > TIME_TOLERANCE_S:
        worst = int(np.abs(stamps - np.arange(length) / fps).argmax())
        report.errors.append(f"{path}: frame {worst} at {stamps[worst]:.4f}s, data timestamp {worst / fps:.4f}s")
    from_ts, to_ts = row.get(f"videos/{key}/from_timestamp"), row.get(f"videos/{key}/to_timestamp")
    if from_ts != 0.0 or to_ts is None or abs(to_ts - length / fps) > TIME_TOLERANCE_S:
        report.errors.append(f"episode {row['episode_index']}: videos/{key} from/to_timestamp {from_ts}..{to_ts}, "
                             f"expected 0..{length / fps}")


def _check_stats(root: Path, info: dict[str, Any], report: Report) -> None:
    path = root / L.STATS_PATH
    stats = L.load_json(path)
    if not info["total_episodes"]:
        return
    for key in stat_features(info["features"]):
        entry = stats.get(key)
        if not isinstance(entry, dict) or any(s not in entry for s in STAT_NAMES):
            report.errors.append(f"{path}: feature {key!r} lacks {list(STAT_NAMES)}")
            return
    counted = stats["index"]["count"][0]
    if counted != info["total_frames"]:
        report.warnings.append(f"{path}: counts {counted} frames, dataset has {info['total_frames']} "
                               "(stale after an interrupted commit; readers recompute, a reopening writer repairs)")


def _check_leftovers(root: Path, info: dict[str, Any], report: Report) -> None:
    committed, chunks = int(info["total_episodes"]), int(info["chunks_size"])
    staging = root / L.STAGING_DIR
    if staging.exists() and any(staging.iterdir()):
        report.warnings.append(f"{staging}: files of an episode being recorded or of an interrupted writer")
    for path in [*root.glob("data/chunk-*/file-*.parquet"), *root.glob("videos/*/chunk-*/file-*.mp4")]:
        try:
            episode = int(path.parent.name.split("-")[1]) * chunks + int(path.stem.split("-")[1])
        except (IndexError, ValueError):
            report.errors.append(f"{path}: unexpected file name")
            continue
        if episode >= committed:
            report.warnings.append(f"{path}: belongs to uncommitted episode {episode}")
