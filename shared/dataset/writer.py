"""DatasetWriter: durable, crash-safe episode recording in the LeRobot v3.0 layout.

Commit protocol (one episode; every step is fsynced before the next):

1. while recording, camera frames are encoded incrementally into ``.staging/episode-NNNNNN/``;
   per-frame columns are buffered in memory (small: no images);
2. on commit: flush the encoders, write the data parquet into the staging dir, rename data and video
   files to their final ``data/…`` and ``videos/…`` paths (new names only: nothing committed is touched);
3. rewrite meta/tasks.parquet (if the task is new), the newest meta/episodes file (or start the next one),
   meta/stats.json, each atomically
   (write tmp + fsync + rename);
4. rewrite meta/info.json atomically -- **the commit point**: an episode exists iff its index is
   below ``info["total_episodes"]``.

A crash anywhere leaves the previously committed episodes and their metadata intact; what a crash can
leave behind (staging files, renamed files or an episodes row beyond total_episodes, an extra task, a
stats.json counting the lost episode) is ignored by readers, reported as a warning by ``validate`` and
removed by :meth:`DatasetWriter.open`, which logs one line per dropped episode.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from shared.dataset import layout as L
from shared.dataset.layout import DatasetError
from shared.dataset.meta import (
    ARROW_DTYPES,
    episode_stats,
    episodes_location,
    read_episode_rows,
    read_tasks,
    stat_features,
    stats_columns,
    write_episodes,
    write_tasks,
)
from shared.dataset.stats import ImageStatsAccumulator, Stats, aggregate, column_stats, to_stats_json
from shared.dataset.video import VideoEncoder, encoder_settings, video_info

log = logging.getLogger("shared.dataset")

_NUMPY_DTYPES = {"float32": np.float32, "int64": np.int64, "bool": np.bool_}


def _json(obj: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not JSON serialisable")

    try:
        return json.dumps(obj, default=default)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"episode field is not JSON serialisable: {exc}") from None


class _Episode:
    """The episode being recorded: buffered columns, live encoders, image stats."""

    def __init__(self, index: int, task_index: int, task: str, kind: str, fields: dict[str, Any],
                 staging: Path, encoders: dict[str, VideoEncoder]):
        self.index, self.task_index, self.task, self.kind = index, task_index, task, kind
        self.fields = fields
        self.staging = staging
        self.encoders = encoders
        self.image_stats = {key: ImageStatsAccumulator() for key in encoders}
        self.columns: dict[str, list[Any]] = {}
        self.length = 0


class DatasetWriter:
    """Appends episodes to one dataset directory. One writer per dataset (an flock enforces it).

    Use :meth:`create` or :meth:`open`; then ``begin_episode`` → ``add_frame``… → ``commit_episode``
    (or ``discard_episode``); finally ``close``. Not thread-safe: call from one thread.
    """

    def __init__(self, root: Path, info: dict[str, Any], tasks: list[str], rows: list[dict[str, Any]],
                 lock_fd: int):
        self.root = root
        self._info = info
        self._tasks = tasks
        self._rows = rows
        self._lock_fd: int | None = lock_fd
        self._stats: Stats = aggregate([episode_stats(r, self.features) for r in rows]) if rows else {}
        self._episode: _Episode | None = None
        video_feats = [self.features[k] for k in L.video_keys(self.features)]
        first_info = video_feats[0]["info"] if video_feats else {}
        self._codec = first_info.get("video.codec", "h264")
        self._lossless = first_info.get("video.pix_fmt") == "rgb24"

    # ------------------------------------------------------------ construction

    @classmethod
    def create(cls, root: str | os.PathLike, *, fps: int, features: dict[str, dict[str, Any]],
               robot_type: str | None = None, video_codec: str | None = None, lossless: bool = False,
               chunks_size: int = L.DEFAULT_CHUNKS_SIZE) -> DatasetWriter:
        """Make a new, empty dataset at ``root`` (which must not exist or be empty).

        ``video_codec``: "h264" (default) or "av1"; ``lossless=True`` stores cameras bit-exactly.
        """
        root = Path(root)
        if root.exists() and any(root.iterdir()):
            raise DatasetError(f"{root}: exists and is not empty; use DatasetWriter.open to append")
        if int(fps) != fps or fps <= 0:
            raise DatasetError(f"fps must be a positive integer, got {fps!r}")
        full = L.normalize_features(features)
        codec = video_codec or "h264"
        for key in L.video_keys(full):
            height, width, _ = full[key]["shape"]
            _, pix_fmt, _ = encoder_settings(codec, lossless, width, height)
            full[key]["names"] = ["height", "width", "channels"]
            full[key]["info"] = video_info(codec, pix_fmt, int(fps))
        root.mkdir(parents=True, exist_ok=True)
        lock_fd = cls._lock(root)
        info = L.build_info(fps=int(fps), robot_type=robot_type, features=full, total_episodes=0,
                            total_frames=0, total_tasks=0, chunks_size=chunks_size)
        write_tasks(root, [])
        write_episodes(root, [], full)
        L.atomic_write_json(root / L.STATS_PATH, {})
        L.atomic_write_json(root / L.INFO_PATH, info)  # last: a dataset exists once info.json does
        return cls(root, info, [], [], lock_fd)

    @classmethod
    def open(cls, root: str | os.PathLike) -> DatasetWriter:
        """Reopen an existing dataset for appending; drops (and logs) whatever a crash left uncommitted."""
        root = Path(root)
        info = L.load_json(root / L.INFO_PATH)
        lock_fd = cls._lock(root)
        try:
            tasks, rows = _recover(root, info)
        except BaseException:
            os.close(lock_fd)
            raise
        return cls(root, info, tasks, rows, lock_fd)

    @staticmethod
    def _lock(root: Path) -> int:
        fd = os.open(root / L.LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DatasetError(f"{root}: another DatasetWriter holds this dataset") from None
        return fd

    # ------------------------------------------------------------ properties

    @property
    def fps(self) -> int:
        return int(self._info["fps"])

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        return self._info["features"]

    @property
    def num_episodes(self) -> int:
        return int(self._info["total_episodes"])

    @property
    def num_frames(self) -> int:
        return int(self._info["total_frames"])

    @property
    def episode_open(self) -> bool:
        return self._episode is not None

    @property
    def current_length(self) -> int:
        """Frames added to the open episode so far (0 when none is open)."""
        return self._episode.length if self._episode else 0

    # ------------------------------------------------------------ recording

    def begin_episode(self, task: str, kind: str = "demo", meta: dict[str, Any] | None = None,
                      **episode_fields: Any) -> int:
        """Start recording episode ``num_episodes``; returns its index. ``episode_fields`` as in commit."""
        self._check_open()
        if self._episode is not None:
            raise DatasetError(f"episode {self._episode.index} is still open; commit or discard it first")
        if not isinstance(task, str) or not task:
            raise DatasetError("task must be a non-empty string")
        if kind not in L.EPISODE_KINDS:
            raise DatasetError(f"kind {kind!r} is not one of {L.EPISODE_KINDS}")
        index = self.num_episodes
        task_index = self._tasks.index(task) if task in self._tasks else len(self._tasks)
        staging = self.root / L.STAGING_DIR / f"episode-{index:06d}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        encoders: dict[str, VideoEncoder] = {}
        try:
            for key in L.video_keys(self.features):
                height, width, _ = self.features[key]["shape"]
                encoders[key] = VideoEncoder(staging / f"{key}.mp4", fps=self.fps, width=width, height=height,
                                             codec=self._codec, lossless=self._lossless)
        except BaseException:
            for enc in encoders.values():
                enc.abort()
            shutil.rmtree(staging, ignore_errors=True)
            raise
        fields = {"meta": dict(meta or {}), **episode_fields}
        self._episode = _Episode(index, task_index, task, kind, fields, staging, encoders)
        return index

    def add_frame(self, frame: dict[str, Any]) -> None:
        """Validate one control tick's values and append them; cameras are encoded right away.

        Every user feature is required; the extra columns (control_source, intervention, segment_index,
        segment_accepted, value, stage) take defaults. Raises DatasetError naming the offending field;
        a rejected frame leaves the episode unchanged.
        """
        ep = self._require_episode()
        where = f"episode {ep.index} frame {ep.length}"
        unknown = set(frame) - set(self.features) - {"task"}
        if unknown:
            raise DatasetError(f"{where}: unknown field(s) {sorted(unknown)}")
        if "task" in frame and frame["task"] != ep.task:
            raise DatasetError(f"{where}: field 'task' differs from the episode's task {ep.task!r}")
        set_by_writer = set(frame) & set(L.STANDARD_FEATURES)
        if set_by_writer:
            raise DatasetError(f"{where}: field(s) {sorted(set_by_writer)} are set by the writer")
        values: dict[str, Any] = {}
        images: dict[str, np.ndarray] = {}
        for name, spec in self.features.items():
            if name in L.STANDARD_FEATURES:
                continue
            if name in frame:
                raw = frame[name]
            elif name in L.EXTRA_DEFAULTS:
                raw = L.EXTRA_DEFAULTS[name]
            elif name == "intervention":
                raw = values["control_source"] not in L.NON_SKILL_SOURCES
            else:
                raise DatasetError(f"{where}: missing field {name!r}")
            if spec["dtype"] == "video":
                images[name] = _check_image(where, name, raw, spec)
            else:
                values[name] = _check_value(where, name, raw, spec)
        for name, image in images.items():
            ep.encoders[name].add(image)
            ep.image_stats[name].add(image)
        values.update({
            "timestamp": np.float32(ep.length / self.fps),  # the control tick, never the wall clock
            "frame_index": ep.length, "episode_index": ep.index,
            "index": self.num_frames + ep.length, "task_index": ep.task_index,
        })
        for name, value in values.items():
            ep.columns.setdefault(name, []).append(value)
        ep.length += 1

    def commit_episode(self, outcome: dict[str, Any] | None = None, **episode_fields: Any) -> int:
        """Durably append the open episode; returns its episode_index once it is committed.

        ``outcome``: {"success": bool, "progress": float, "failure_events": [...], ...other keys kept in
        meta["outcome"]}. ``episode_fields``: ``round`` (int), ``judge_verdict`` (any JSON),
        ``policy_checkpoint`` (str), ``meta`` (dict, merged into begin_episode's); any other keyword is
        stored in ``meta`` under its name.
        """
        ep = self._require_episode()
        if ep.length == 0:
            raise DatasetError(f"episode {ep.index} has no frames; add frames or discard it")
        location, file_rows = self._episodes_file_for_next()
        row = self._episode_row(ep, outcome or {}, episode_fields, location)
        for enc in ep.encoders.values():
            enc.finish()
        data_tmp = ep.staging / "data.parquet"
        pq.write_table(self._data_table(ep), data_tmp)
        stats = {key: column_stats(np.asarray(ep.columns[key]))
                 for key in stat_features(self.features) if key in ep.columns}
        stats.update({key: acc.result() for key, acc in ep.image_stats.items()})
        row.update(stats_columns(stats))
        chunks = int(self._info["chunks_size"])
        tasks = self._tasks + [ep.task] if ep.task_index == len(self._tasks) else self._tasks
        new_stats = aggregate([self._stats, stats]) if self._stats else stats
        new_info = {**self._info, "total_episodes": ep.index + 1, "total_frames": self.num_frames + ep.length,
                    "total_tasks": len(tasks), "splits": {"train": f"0:{ep.index + 1}"}}
        try:
            L.durable_move(data_tmp, self.root / L.data_relpath(ep.index, chunks))
            for key, enc in ep.encoders.items():
                L.durable_move(enc.path, self.root / L.video_relpath(key, ep.index, chunks))
            if tasks is not self._tasks:
                write_tasks(self.root, tasks)
            write_episodes(self.root, [*file_rows, row], self.features, location)
            L.atomic_write_json(self.root / L.STATS_PATH, to_stats_json(new_stats, self.features))
            L.atomic_write_json(self.root / L.INFO_PATH, new_info)  # the commit point
        except BaseException:
            self._episode = None
            self._tasks, self._rows = _recover(self.root, self._info)  # undo the partial commit on disk
            raise
        self._info, self._tasks, self._rows, self._stats = new_info, tasks, [*self._rows, row], new_stats
        self._episode = None
        shutil.rmtree(ep.staging, ignore_errors=True)
        return ep.index

    def discard_episode(self) -> None:
        """Drop the open episode; nothing of it stays on disk or in later episodes."""
        ep = self._require_episode()
        self._episode = None
        for enc in ep.encoders.values():
            enc.abort()
        shutil.rmtree(ep.staging, ignore_errors=True)

    def close(self) -> None:
        """Release the dataset. An episode still open is discarded (it was never committed)."""
        if self._episode is not None:
            log.warning("closing %s with episode %d open: discarding it", self.root, self._episode.index)
            self.discard_episode()
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        shutil.rmtree(self.root / L.STAGING_DIR, ignore_errors=True)

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if self._lock_fd is None:
            raise DatasetError(f"{self.root}: writer is closed")

    def _require_episode(self) -> _Episode:
        self._check_open()
        if self._episode is None:
            raise DatasetError("no episode is open; call begin_episode first")
        return self._episode

    def _episodes_file_for_next(self) -> tuple[tuple[int, int], list[dict[str, Any]]]:
        """Where the next episode's row goes, and the committed rows already in that file."""
        if not self._rows:
            return (0, 0), []
        newest = episodes_location(self._rows[-1])
        in_newest = 0
        while in_newest < len(self._rows) and episodes_location(self._rows[-1 - in_newest]) == newest:
            in_newest += 1
        if in_newest < L.EPISODES_PER_FILE:
            return newest, self._rows[-in_newest:]
        return L.next_episodes_file(newest, int(self._info["chunks_size"])), []

    def _data_table(self, ep: _Episode) -> pa.Table:
        arrays, names = [], []
        for name in L.data_keys(self.features):
            spec = self.features[name]
            column = ep.columns[name]
            if spec["shape"] == [1]:
                arrays.append(pa.array(column, type=ARROW_DTYPES[spec["dtype"]]))
            else:
                flat = pa.array(np.stack(column).reshape(-1), type=ARROW_DTYPES[spec["dtype"]])
                arrays.append(pa.FixedSizeListArray.from_arrays(flat, spec["shape"][0]))
            names.append(name)
        return pa.Table.from_arrays(arrays, names=names)

    def _episode_row(self, ep: _Episode, outcome: dict[str, Any], commit_fields: dict[str, Any],
                     location: tuple[int, int]) -> dict[str, Any]:
        fields = {**ep.fields, **commit_fields}
        meta = {**ep.fields.get("meta", {}), **(commit_fields.get("meta") or {})}
        known = {"meta", "round", "judge_verdict", "policy_checkpoint"}
        meta.update({k: v for k, v in fields.items() if k not in known})
        extra_outcome = {k: v for k, v in outcome.items() if k not in ("success", "progress", "failure_events")}
        if extra_outcome:
            meta["outcome"] = extra_outcome
        success = outcome.get("success")
        progress = outcome.get("progress")
        chunks = int(self._info["chunks_size"])
        chunk, file = L.chunk_and_file(ep.index, chunks)
        row: dict[str, Any] = {
            "episode_index": ep.index, "tasks": [ep.task], "length": ep.length,
            "data/chunk_index": chunk, "data/file_index": file,
            "dataset_from_index": self.num_frames, "dataset_to_index": self.num_frames + ep.length,
            "meta/episodes/chunk_index": location[0], "meta/episodes/file_index": location[1],
            "kind": ep.kind,
            "round": -1 if fields.get("round") is None else int(fields["round"]),
            "success": None if success is None else bool(success),
            "progress": math.nan if progress is None else float(progress),
            "failure_events": _json(list(outcome.get("failure_events") or [])),
            "judge_verdict": _json(fields.get("judge_verdict")),
            "policy_checkpoint": str(fields.get("policy_checkpoint") or ""),
            "meta": _json(meta),
        }
        for key in ep.encoders:
            row.update({f"videos/{key}/chunk_index": chunk, f"videos/{key}/file_index": file,
                        f"videos/{key}/from_timestamp": 0.0,
                        f"videos/{key}/to_timestamp": ep.length / self.fps})
        return row


def _check_value(where: str, name: str, raw: Any, spec: dict[str, Any]) -> Any:
    """One non-video value as stored: python scalar for shape [1], numpy vector otherwise."""
    dtype = spec["dtype"]
    if dtype == "string":
        if not isinstance(raw, str):
            raise DatasetError(f"{where}: field {name!r} must be a str, got {type(raw).__name__}")
        return raw
    arr = np.asarray(raw)
    if spec["shape"] == [1]:
        arr = arr.reshape(-1) if arr.size == 1 else arr
        want: tuple[int, ...] = (1,)
    else:
        want = tuple(spec["shape"])
    if arr.shape != want:
        raise DatasetError(f"{where}: field {name!r} has shape {list(np.shape(raw))}, expected {list(want)}")
    kind = arr.dtype.kind
    if dtype == "bool" and kind != "b":
        raise DatasetError(f"{where}: field {name!r} must be bool, got {arr.dtype}")
    if dtype == "int64" and kind not in "iub":
        raise DatasetError(f"{where}: field {name!r} must be an integer, got {arr.dtype}")
    if dtype == "float32":
        if kind not in "fiub":
            raise DatasetError(f"{where}: field {name!r} must be numeric, got {arr.dtype}")
        arr = arr.astype(np.float32)
        if name not in L.NAN_ALLOWED and not np.all(np.isfinite(arr)):
            raise DatasetError(f"{where}: field {name!r} has non-finite values")
    arr = arr.astype(_NUMPY_DTYPES[dtype], copy=False)
    return arr[0].item() if spec["shape"] == [1] else arr


def _check_image(where: str, name: str, raw: Any, spec: dict[str, Any]) -> np.ndarray:
    if not isinstance(raw, np.ndarray) or raw.dtype != np.uint8:
        got = raw.dtype if isinstance(raw, np.ndarray) else type(raw).__name__
        raise DatasetError(f"{where}: field {name!r} must be a uint8 array, got {got}")
    if list(raw.shape) != spec["shape"]:
        raise DatasetError(f"{where}: field {name!r} has shape {list(raw.shape)}, expected {spec['shape']}")
    return raw


def _recover(root: Path, info: dict[str, Any]) -> tuple[list[str], list[dict[str, Any]]]:
    """Bring ``root`` back to exactly its committed state (per info.json); returns (tasks, episode rows).

    Logs one warning per uncommitted episode dropped.
    """
    committed = int(info["total_episodes"])
    features = info["features"]
    chunks = int(info["chunks_size"])
    rows = read_episode_rows(root)
    tasks = read_tasks(root)
    kept = [r for r in rows if r["episode_index"] < committed]
    if [r["episode_index"] for r in kept] != list(range(committed)):
        raise DatasetError(f"{root / L.EPISODES_DIR}: committed episodes 0..{committed - 1} are not all present")
    dropped: dict[int, list[str]] = {}
    for r in rows[len(kept):]:
        dropped.setdefault(r["episode_index"], []).append("episodes row")
    staging = root / L.STAGING_DIR
    for ep_dir in sorted(staging.glob("episode-*")) if staging.exists() else []:
        episode = int(ep_dir.name.split("-")[1])
        if episode < committed:
            continue  # committed; the crash came before its emptied staging dir was removed
        files = sorted(p.name for p in ep_dir.iterdir())
        staged = f"staged {', '.join(files)}" if files else "begun, nothing staged yet"
        dropped.setdefault(episode, []).append(staged)
    shutil.rmtree(staging, ignore_errors=True)
    for path in [*root.glob("data/chunk-*/file-*.parquet"), *root.glob("videos/*/chunk-*/file-*.mp4")]:
        episode = int(path.parent.name.split("-")[1]) * chunks + int(path.stem.split("-")[1])
        if episode >= committed:
            dropped.setdefault(episode, []).append(str(path.relative_to(root)))
            path.unlink()
    for tmp in root.glob("meta/**/.*.tmp"):
        tmp.unlink()
    for episode, what in sorted(dropped.items()):
        log.warning("%s: dropped uncommitted episode %d left by an interrupted writer (%s)",
                    root, episode, "; ".join(what))
    total_frames = sum(int(r["length"]) for r in kept)
    stats = aggregate([episode_stats(r, features) for r in kept]) if kept else {}
    stats_stale = _stats_count(root) != total_frames
    if len(tasks) > int(info["total_tasks"]):
        tasks = tasks[: int(info["total_tasks"])]
        write_tasks(root, tasks)
    if len(kept) != len(rows):
        _rewrite_episodes_files(root, rows, committed, features)
    if stats_stale or dropped:
        L.atomic_write_json(root / L.STATS_PATH, to_stats_json(stats, features))
    return tasks, kept


def _rewrite_episodes_files(root: Path, rows: list[dict[str, Any]], committed: int,
                            features: dict[str, dict[str, Any]]) -> None:
    """Drop the rows of uncommitted episodes from the episodes files that hold them; a file left with
    none is removed (the first is kept, empty, as a new dataset has it)."""
    touched = {episodes_location(r) for r in rows if r["episode_index"] >= committed}
    for location in sorted(touched):
        left = [r for r in rows if episodes_location(r) == location and r["episode_index"] < committed]
        if left or location == (0, 0):
            write_episodes(root, left, features, location)
        else:
            (root / L.episodes_relpath(*location)).unlink()


def _stats_count(root: Path) -> int | None:
    """Frames counted by stats.json (its ``index`` entry), or None when unreadable or empty."""
    try:
        raw = json.loads((root / L.STATS_PATH).read_text())
        return int(raw["index"]["count"][0])
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        return None
