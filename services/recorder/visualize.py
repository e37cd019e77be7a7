"""Rerun views of episodes: cameras, actions, proprio, value, who is in control, stage, judge decisions.

``skillshot view <dataset> [--episode N ...] [--out file.rrd] [--connect URL | --serve] [--no-images]``
writes one ``.rrd`` (default ``<dataset name>.rrd`` in the current directory), streams to a running
viewer (``--connect``, e.g. ``rerun+http://127.0.0.1:9876/proxy``) or serves a web viewer (``--serve``).

Entity tree, per episode ``episodes/<source>/<episode_index>/``: ``camera/<name>`` (images), ``action``,
``state/<feature>`` (scalar series), ``value``, ``stage``, ``intervention`` (1 while a skill acts),
``control`` and ``events`` (text logs: control hand-overs, failure events, outcome, judge verdict) and
``info`` (a text document with the episode metadata). Timelines: ``frame_index`` (control tick),
``time`` (frame_index / fps -- never wall clock) and ``index`` (frame index within the dataset).

:func:`log_episode` replays a stored episode: what ``skillshot view`` does and what the recorder does with
each episode it commits.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import rerun as rr

from shared.dataset import DatasetError, DatasetReader

APPLICATION_ID = "skillshot"
_EVENT_TIME_KEYS = ("frame_index", "frame", "step", "t")


def episode_path(source: int, episode_index: int) -> str:
    return f"episodes/{source}/{episode_index:06d}"


def set_frame_time(rec: rr.RecordingStream, frame_index: int, fps: int, index: int | None = None) -> None:
    rec.set_time("frame_index", sequence=int(frame_index))
    rec.set_time("time", duration=frame_index / fps)
    if index is not None:
        rec.set_time("index", sequence=int(index))


def _time_columns(frames: np.ndarray, fps: int, index: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("frame_index", sequence=frames), rr.TimeColumn("time", duration=frames / fps),
            rr.TimeColumn("index", sequence=index)]


def _send_series(rec: rr.RecordingStream, entity: str, values: np.ndarray, frames: np.ndarray, fps: int,
                 index: np.ndarray) -> None:
    """One entity's whole series in one call (a Stack-3 episode of ~200 ticks, idle machine: 3 ms of the
    recorder's CPU against 28 ms logged tick by tick). Series carry no ``log_time`` timeline (wall clock)."""
    if not len(frames):
        return
    values = np.asarray(values, np.float64).reshape(len(frames), -1)
    column = rr.Scalars.columns(scalars=values.reshape(-1)).partition([values.shape[1]] * len(frames))
    rec.send_columns(entity, indexes=_time_columns(frames, fps, index), columns=column)


def log_episode(rec: rr.RecordingStream, reader: DatasetReader, episode: int, *, images: bool = True) -> str:
    """Replay stored episode ``episode`` (a position in reader.episodes) into ``rec``; returns its path.

    The scalar series (``state/*``, ``action``, ``value``, ``stage``, ``intervention``) go as columns;
    images and the text logs (control hand-overs, segment verdicts, failures, outcome) one by one.
    """
    meta = reader.episodes[episode]
    path = episode_path(meta["source"], meta["episode_index"])
    data = reader.load_episode(episode, images=images)
    fps = reader.fps
    length = int(meta["length"])
    frames = np.arange(length, dtype=np.int64)
    index = np.asarray(data["index"], np.int64)
    rec.reset_time()  # no timeline value of the previous episode carries over
    set_frame_time(rec, 0, fps, int(meta["dataset_from_index"]))
    info = {k: meta.get(k) for k in ("task", "kind", "round", "success", "progress", "policy_checkpoint",
                                     "judge_verdict", "meta", "length", "source", "episode_index")}
    rec.log(f"{path}/info", rr.TextDocument(f"```json\n{json.dumps(info, indent=2, default=str)}\n```",
                                            media_type="text/markdown"))
    for key in data:
        if key.startswith("observation.images."):
            camera = f"{path}/camera/{key.removeprefix('observation.images.')}"
            for t in range(length):
                set_frame_time(rec, t, fps, int(index[t]))
                rec.log(camera, rr.Image(np.asarray(data[key][t])))
        elif key.startswith("observation."):
            _send_series(rec, f"{path}/state/{key.removeprefix('observation.')}", data[key], frames, fps, index)
    for key in ("action", "stage"):
        if key in data:
            _send_series(rec, f"{path}/{key}", data[key], frames, fps, index)
    if "value" in data:
        scored = np.isfinite(np.asarray(data["value"], np.float64))  # NaN means "not scored": leave a gap
        _send_series(rec, f"{path}/value", data["value"][scored], frames[scored], fps, index[scored])
    texts: list[tuple[int, str, str, str]] = []  # (frame, entity, text, level)
    if "control_source" in data:
        controllers = [str(c) for c in data["control_source"]]
        skill = (np.asarray(data["intervention"], bool) if "intervention" in data
                 else np.array([c not in ("policy", "expert") for c in controllers], bool))
        _send_series(rec, f"{path}/intervention", skill.astype(np.float64), frames, fps, index)
        for t in range(length):
            if t == 0 or controllers[t] != controllers[t - 1]:
                texts.append((t, "control", f"{controllers[t]} in control", "WARN" if skill[t] else "INFO"))
    segments = np.asarray(data["segment_index"], np.int64)
    for t in range(length):
        if segments[t] >= 0 and (t == 0 or segments[t - 1] != segments[t]):
            verdict = "accepted" if data["segment_accepted"][t] else "rejected"
            controller = data["control_source"][t] if "control_source" in data else "skill"
            texts.append((t, "events", f"repair segment {segments[t]} ({controller}) starts: {verdict}", "WARN"))
    for event in meta.get("failure_events") or []:
        at = next((event[k] for k in _EVENT_TIME_KEYS if isinstance(event, dict) and k in event), length - 1)
        texts.append((max(0, min(int(at), length - 1)), "events", f"failure event: {json.dumps(event, default=str)}", "ERROR"))
    success = meta.get("success")
    texts.append((length - 1, "events", f"outcome: success={success} progress={meta.get('progress')}",
                  "INFO" if success else "WARN"))
    if meta.get("judge_verdict") is not None:
        texts.append((length - 1, "events", f"judge verdict: {json.dumps(meta['judge_verdict'], default=str)}",
                      "INFO"))
    for t, entity, text, level in texts:
        set_frame_time(rec, t, fps, int(index[t]))
        rec.log(f"{path}/{entity}", rr.TextLog(text, level=level))
    return path


def write_rrd(dataset: str | Path, out: str | Path, episodes: list[int] | None = None, images: bool = True) -> Path:
    """Write the chosen episodes (positions; None: all) of ``dataset`` to the .rrd file ``out``."""
    reader = DatasetReader(dataset)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"view-{Path(dataset).name}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec.save(out)
    for pos in _episodes(reader, episodes):
        log_episode(rec, reader, pos, images=images)
    rec.flush()
    rec.disconnect()  # closes the file sink: the .rrd is complete once this returns
    return out


def _episodes(reader: DatasetReader, episodes: list[int] | None) -> list[int]:
    chosen = list(range(reader.num_episodes)) if episodes is None else episodes
    for pos in chosen:
        if not 0 <= pos < reader.num_episodes:
            raise DatasetError(f"episode {pos} out of range (dataset has {reader.num_episodes})")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillshot view", description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--episode", type=int, action="append", help="episode to show (repeatable; default all)")
    parser.add_argument("--out", type=Path, help="write this .rrd file (default <dataset name>.rrd)")
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--connect", metavar="URL", nargs="?", const="", help="stream to a running Rerun viewer")
    sink.add_argument("--serve", action="store_true", help="serve a web viewer and keep running (Ctrl-C stops)")
    parser.add_argument("--no-images", action="store_true", help="leave the cameras out")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    images = not args.no_images
    try:
        if args.connect is None and not args.serve:
            out = write_rrd(args.dataset, args.out or Path(f"{args.dataset.resolve().name}.rrd"), args.episode, images)
            print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB); open it with: rerun {out}")
            return 0
        reader = DatasetReader(args.dataset)
        chosen = _episodes(reader, args.episode)
        rec = rr.RecordingStream(APPLICATION_ID)
        if args.serve:
            url = rec.serve_grpc()
            rr.serve_web_viewer(connect_to=url, open_browser=False)
            print(f"serving {url} (web viewer on http://127.0.0.1:9090); Ctrl-C to stop", flush=True)
        else:
            rec.connect_grpc(args.connect or None)
        for pos in chosen:
            log_episode(rec, reader, pos, images=images)
        rec.flush()
        if args.serve:
            while True:
                time.sleep(3600)
    except DatasetError as exc:
        print(f"skillshot view: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
