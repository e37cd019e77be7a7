"""Reading and writing the parquet metadata: meta/tasks.parquet and meta/episodes/chunk-*/file-*.parquet.

Both are written with pyarrow only (no pandas), with the ``pandas`` schema metadata LeRobot's
``pd.read_parquet`` needs to restore tasks.parquet's index (the task string).
"""

from __future__ import annotations

import io
import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from shared.dataset.layout import (
    EPISODES_GLOB,
    JSON_EPISODE_COLUMNS,
    TASKS_PATH,
    DatasetError,
    atomic_write_bytes,
    episodes_relpath,
    video_keys,
)
from shared.dataset.stats import STAT_NAMES, Stats

_EPISODES_DIR_NAME = re.compile(r"chunk-(\d+)")
_EPISODES_FILE_NAME = re.compile(r"file-(\d+)\.parquet")
ARROW_DTYPES = {"float32": pa.float32(), "int64": pa.int64(), "bool": pa.bool_(), "string": pa.string()}


def arrow_type(spec: dict[str, Any]) -> pa.DataType:
    """Arrow type of a non-video feature: scalars are plain columns, vectors fixed-size lists (as LeRobot)."""
    base = ARROW_DTYPES[spec["dtype"]]
    return base if spec["shape"] == [1] else pa.list_(base, spec["shape"][0])


def read_parquet(path: Path, columns: list[str] | None = None) -> pa.Table:
    """Read a parquet file; any failure becomes a DatasetError naming the file."""
    return _parquet(path, lambda p: pq.read_table(p, columns=columns))


def read_schema(path: Path) -> pa.Schema:
    """A parquet file's schema, without reading its data; any failure becomes a DatasetError naming the file."""
    return _parquet(path, pq.read_schema)


def _parquet(path: Path, read: Callable[[Path], Any]) -> Any:
    try:
        return read(path)
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable or corrupt parquet ({exc})") from None


def table_bytes(table: pa.Table) -> bytes:
    sink = io.BytesIO()
    pq.write_table(table, sink)
    return sink.getvalue()


# ---------------------------------------------------------------- tasks

def _tasks_pandas_metadata() -> bytes:
    return json.dumps({
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }).encode()


def write_tasks(root: Path, tasks: list[str]) -> None:
    """tasks[i] is the string of task_index i."""
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())],
                       metadata={b"pandas": _tasks_pandas_metadata()})
    table = pa.table({"task_index": list(range(len(tasks))), "task": tasks}, schema=schema)
    atomic_write_bytes(root / TASKS_PATH, table_bytes(table))


def read_tasks(root: Path) -> list[str]:
    table = read_parquet(root / TASKS_PATH)
    if not {"task", "task_index"} <= set(table.column_names):
        raise DatasetError(f"{root / TASKS_PATH}: needs columns 'task' and 'task_index'")
    by_index = dict(zip(table.column("task_index").to_pylist(), table.column("task").to_pylist(), strict=True))
    if sorted(by_index) != list(range(len(by_index))):
        raise DatasetError(f"{root / TASKS_PATH}: task_index values are not 0..{len(by_index) - 1}")
    return [by_index[i] for i in range(len(by_index))]


# ---------------------------------------------------------------- episodes

def stat_features(features: dict[str, dict[str, Any]]) -> list[str]:
    """Features that get statistics: everything but strings."""
    return [k for k, f in features.items() if f["dtype"] != "string"]


def episodes_schema(features: dict[str, dict[str, Any]]) -> pa.Schema:
    fields: list[tuple[str, pa.DataType]] = [
        ("episode_index", pa.int64()), ("tasks", pa.list_(pa.string())), ("length", pa.int64()),
        ("data/chunk_index", pa.int64()), ("data/file_index", pa.int64()),
        ("dataset_from_index", pa.int64()), ("dataset_to_index", pa.int64()),
    ]
    for key in video_keys(features):
        fields += [(f"videos/{key}/chunk_index", pa.int64()), (f"videos/{key}/file_index", pa.int64()),
                   (f"videos/{key}/from_timestamp", pa.float64()), (f"videos/{key}/to_timestamp", pa.float64())]
    fields += [("meta/episodes/chunk_index", pa.int64()), ("meta/episodes/file_index", pa.int64())]
    fields += [(f"stats/{key}/{stat}", pa.list_(pa.float64()))
               for key in stat_features(features) for stat in STAT_NAMES]
    fields += [("kind", pa.string()), ("round", pa.int64()), ("success", pa.bool_()),
               ("progress", pa.float64()), ("failure_events", pa.string()), ("judge_verdict", pa.string()),
               ("policy_checkpoint", pa.string()), ("meta", pa.string())]
    return pa.schema(fields)


def write_episodes(root: Path, rows: list[dict[str, Any]], features: dict[str, dict[str, Any]],
                   location: tuple[int, int] = (0, 0)) -> None:
    """Atomically replace the episodes file at ``location`` (chunk_index, file_index) with ``rows``
    (storage form: JSON columns as strings)."""
    table = pa.Table.from_pylist(rows, schema=episodes_schema(features))
    atomic_write_bytes(root / episodes_relpath(*location), table_bytes(table))


def episodes_files(root: Path) -> list[tuple[tuple[int, int], Path]]:
    """The episodes files of ``root`` as ((chunk_index, file_index), path), in that order."""
    found = []
    for path in root.glob(EPISODES_GLOB):
        chunk, file = _EPISODES_DIR_NAME.fullmatch(path.parent.name), _EPISODES_FILE_NAME.fullmatch(path.name)
        if chunk is None or file is None:
            raise DatasetError(f"{path}: not an episodes file name (chunk-CCC/file-FFF.parquet)")
        found.append(((int(chunk[1]), int(file[1])), path))
    return sorted(found)


def read_episode_rows(root: Path, start: tuple[int, int] = (0, 0)) -> list[dict[str, Any]]:
    """Rows of the episodes files at or after ``start`` (chunk_index, file_index), in storage form, sorted
    by episode_index (may include uncommitted). Every row names the file it is in."""
    rows: list[tuple[dict[str, Any], Path]] = []
    for location, path in episodes_files(root):
        if location < start:
            continue
        table = read_parquet(path)
        for required in ("episode_index", "length", "dataset_from_index", "dataset_to_index"):
            if required not in table.column_names:
                raise DatasetError(f"{path}: missing column {required!r}")
        for row in table.to_pylist():
            named = (row.get("meta/episodes/chunk_index", location[0]), row.get("meta/episodes/file_index", location[1]))
            if named != location:
                raise DatasetError(f"{path}: episode {row['episode_index']} names episodes file {named}, "
                                   f"it is in {location}")
            rows.append((row, path))
    rows.sort(key=lambda pair: pair[0]["episode_index"])
    for (before, first), (after, second) in zip(rows, rows[1:], strict=False):
        if before["episode_index"] == after["episode_index"]:
            raise DatasetError(f"episode {after['episode_index']} has two rows: in {first} and in {second}")
    return [row for row, _ in rows]


def episodes_location(row: dict[str, Any]) -> tuple[int, int]:
    """The (chunk_index, file_index) of the episodes file holding ``row``."""
    return int(row["meta/episodes/chunk_index"]), int(row["meta/episodes/file_index"])


def episode_stats(row: dict[str, Any], features: dict[str, dict[str, Any]]) -> Stats:
    """The per-episode stats held in a row's ``stats/<feature>/<stat>`` columns."""
    stats: Stats = {}
    for key in stat_features(features):
        values = {stat: row.get(f"stats/{key}/{stat}") for stat in STAT_NAMES}
        if any(v is None for v in values.values()):
            continue
        stats[key] = {stat: np.asarray(v, dtype=np.float64) for stat, v in values.items()}
    return stats


def stats_columns(stats: Stats) -> dict[str, list[float]]:
    return {f"stats/{key}/{stat}": np.asarray(v, dtype=np.float64).reshape(-1).tolist()
            for key, s in stats.items() for stat, v in s.items()}


def episode_public(row: dict[str, Any]) -> dict[str, Any]:
    """A row as callers see it: JSON columns decoded, stats columns left out."""
    out = {k: v for k, v in row.items() if not k.startswith("stats/")}
    for key in JSON_EPISODE_COLUMNS:
        raw = out.get(key)
        try:
            out[key] = json.loads(raw) if raw else ([] if key == "failure_events" else None)
        except ValueError:
            raise DatasetError(f"episode {row['episode_index']}: column {key!r} is not valid JSON") from None
    if out.get("meta") is None:
        out["meta"] = {}
    out["task"] = (out.get("tasks") or [""])[0]
    if out.get("progress") is None:
        out["progress"] = math.nan
    return out
