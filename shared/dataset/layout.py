"""The on-disk layout: LeRobot v3.0 paths, feature specs, our extra columns, atomic file writes.

Layout (LeRobot ``codebase_version`` "v3.0")::

    meta/info.json                               fps, features, totals, path templates  (commit point)
    meta/tasks.parquet                           task string (index) -> task_index
    meta/episodes/chunk-CCC/file-FFF.parquet     one row per committed episode, EPISODES_PER_FILE a file
    meta/stats.json                              per-feature mean/std/min/max/count
    data/chunk-CCC/file-FFF.parquet              per-frame columns
    videos/<camera>/chunk-CCC/file-FFF.mp4       one stream per camera

skillshot writes **one episode per data file and per video file** (file index = episode index modulo
``chunks_size``, chunk index = episode index // ``chunks_size``). LeRobot v3 readers accept any number
of files per chunk; this keeps a commit O(one episode) and means no committed byte is ever rewritten
(crash safety), at the price of more, smaller files. The episodes table is split the same way, in files
of ``EPISODES_PER_FILE`` rows (LeRobot splits it by size; its readers take every file): a commit rewrites
only the newest file, so a dataset's thousandth episode costs what its first did.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

CODEBASE_VERSION = "v3.0"
DEFAULT_CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 500

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
EPISODES_PATH = EPISODES_DIR + "/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_GLOB = EPISODES_DIR + "/chunk-*/file-*.parquet"
EPISODES_PER_FILE = 100  # rows of one episodes file: a commit rewrites at most this many
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
STAGING_DIR = ".staging"  # hidden: LeRobot's globs (data/*/*.parquet, meta/episodes/*/*) never see it
LOCK_FILE = ".writer.lock"

DTYPES = ("float32", "int64", "bool", "string", "video")

# Columns LeRobot itself requires in every data file.
STANDARD_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}

# skillshot's per-frame additions; add_frame fills the default when a frame omits one.
EXTRA_FEATURES: dict[str, dict[str, Any]] = {
    "control_source": {"dtype": "string", "shape": [1], "names": None},
    "intervention": {"dtype": "bool", "shape": [1], "names": None},
    "segment_index": {"dtype": "int64", "shape": [1], "names": None},
    "segment_accepted": {"dtype": "bool", "shape": [1], "names": None},
    "value": {"dtype": "float32", "shape": [1], "names": None},
    "stage": {"dtype": "int64", "shape": [1], "names": None},
}
EXTRA_DEFAULTS: dict[str, Any] = {
    "control_source": "policy",
    "segment_index": -1,
    "segment_accepted": False,
    "value": float("nan"),
    "stage": 0,
    # "intervention" defaults to: control_source is neither "policy" nor "expert" (a skill acted)
}
NON_SKILL_SOURCES = ("policy", "expert")
NAN_ALLOWED = frozenset({"value"})  # every other float feature must be finite

EPISODE_KINDS = ("demo", "skill-demo", "shooting", "eval")
# Per-episode columns we add to meta/episodes (JSON-valued ones are stored as JSON strings).
EPISODE_EXTRA_COLUMNS = (
    "kind", "round", "success", "progress", "failure_events",
    "judge_verdict", "policy_checkpoint", "meta",
)
JSON_EPISODE_COLUMNS = ("failure_events", "judge_verdict", "meta")


class DatasetError(Exception):
    """Anything wrong with a dataset or with how it is used; the message names the field or file."""


def chunk_and_file(episode_index: int, chunks_size: int) -> tuple[int, int]:
    """(chunk_index, file_index) holding ``episode_index`` under the one-episode-per-file layout."""
    return episode_index // chunks_size, episode_index % chunks_size


def episodes_relpath(chunk_index: int, file_index: int) -> str:
    return EPISODES_PATH.format(chunk_index=chunk_index, file_index=file_index)


def next_episodes_file(location: tuple[int, int], chunks_size: int) -> tuple[int, int]:
    """The (chunk_index, file_index) of the episodes file after the one at ``location``."""
    chunk, file = location
    return (chunk + 1, 0) if file + 1 >= chunks_size else (chunk, file + 1)


def data_relpath(episode_index: int, chunks_size: int) -> str:
    chunk, file = chunk_and_file(episode_index, chunks_size)
    return DATA_PATH.format(chunk_index=chunk, file_index=file)


def video_relpath(video_key: str, episode_index: int, chunks_size: int) -> str:
    chunk, file = chunk_and_file(episode_index, chunks_size)
    return VIDEO_PATH.format(video_key=video_key, chunk_index=chunk, file_index=file)


def normalize_features(user_features: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Check the caller's feature specs and return the full feature table (user + standard + extras).

    A user spec may repeat a standard or extra column only with the same dtype (it is then ignored).
    Non-video features are scalars (shape [1]) or vectors (shape [n]); videos are [H, W, 3] uint8.
    """
    features: dict[str, dict[str, Any]] = {}
    reserved = {**STANDARD_FEATURES, **EXTRA_FEATURES}
    for name, spec in user_features.items():
        if "/" in name:
            raise DatasetError(f"feature {name!r}: names must not contain '/'")
        dtype = spec.get("dtype")
        if dtype not in DTYPES:
            raise DatasetError(f"feature {name!r}: dtype {dtype!r} is not one of {DTYPES}")
        shape = [int(d) for d in spec.get("shape", [1])]
        if name in reserved:
            if dtype != reserved[name]["dtype"]:
                raise DatasetError(f"feature {name!r} is reserved with dtype {reserved[name]['dtype']!r}")
            continue
        if dtype == "video":
            if len(shape) != 3 or shape[2] != 3 or min(shape) <= 0:
                raise DatasetError(f"feature {name!r}: video shape must be [H, W, 3], got {shape}")
        elif len(shape) != 1 or shape[0] <= 0:
            raise DatasetError(f"feature {name!r}: non-video shape must be [n], got {shape}")
        elif dtype == "string" and shape != [1]:
            raise DatasetError(f"feature {name!r}: string features must have shape [1]")
        features[name] = {"dtype": dtype, "shape": shape, "names": spec.get("names")}
    if "action" not in features:
        raise DatasetError("features must include 'action'")
    features.update({k: dict(v) for k, v in STANDARD_FEATURES.items()})
    features.update({k: dict(v) for k, v in EXTRA_FEATURES.items()})
    return features


def video_keys(features: dict[str, dict[str, Any]]) -> list[str]:
    return [k for k, f in features.items() if f["dtype"] == "video"]


def data_keys(features: dict[str, dict[str, Any]]) -> list[str]:
    """Features stored in the data parquet (everything that is not a video)."""
    return [k for k, f in features.items() if f["dtype"] != "video"]


def build_info(
    *, fps: int, robot_type: str | None, features: dict[str, dict[str, Any]], total_episodes: int,
    total_frames: int, total_tasks: int, chunks_size: int,
) -> dict[str, Any]:
    """meta/info.json in LeRobot v3.0's shape."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": chunks_size,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if video_keys(features) else None,
        "features": features,
    }


def load_json(path: Path) -> Any:
    """Parse a JSON file, turning any failure into a DatasetError naming the file."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable or corrupt JSON ({exc})") from None


def fsync_dir(path: Path) -> None:
    """Make a rename/creation inside ``path`` durable (POSIX needs the directory itself fsynced)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def make_dirs(path: Path) -> None:
    """``mkdir -p`` whose new directories survive a power loss (each one's parent is fsynced)."""
    if path.is_dir():
        return
    make_dirs(path.parent)
    path.mkdir(exist_ok=True)
    fsync_dir(path.parent)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that a crash leaves either the old or the new file, never half."""
    make_dirs(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=4) + "\n").encode())


def durable_move(src: Path, dst: Path) -> None:
    """fsync ``src``, rename it onto ``dst`` (same filesystem) and fsync ``dst``'s directory."""
    fsync_file(src)
    make_dirs(dst.parent)
    os.replace(src, dst)
    fsync_dir(dst.parent)
