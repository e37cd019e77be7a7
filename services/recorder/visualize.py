"""Rerun views of episodes: cameras, actions, proprio, value, who is in control, stage, judge decisions.

``skillshot view <dataset> [--episode N ...] [--out file.rrd] [--connect URL | --serve] [--no-images]``
writes one ``.rrd`` (default ``<dataset name>.rrd`` in the current directory), streams to a running
viewer (``--connect``, e.g. ``rerun+http://127.0.0.1:9876/proxy``) or serves a web viewer (``--serve``).

Entity tree, per episode ``episodes/<source>/<episode_index>/``: ``camera/<name>`` (images), ``action``,
``state/<feature>`` (scalar series), ``value``, ``stage``, ``intervention`` (1 while a skill acts),
``control`` and ``events`` (text logs: control hand-overs, failure events, outcome, judge verdict) and
``info`` (a text document with the episode metadata). Timelines: ``frame_index`` (control tick),
``time`` (frame_index / fps -- never wall clock) and ``index`` (frame index within the dataset).

:func:`log_frame` is what a live recorder calls per control tick; :func:`log_episode` replays a stored one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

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


def log_frame(rec: rr.RecordingStream, path: str, frame: dict[str, Any], *, frame_index: int, fps: int,
              previous_controller: str | None = None, index: int | None = None) -> str | None:
    """Log one control tick under ``path``; returns its controller (pass it back as previous_controller).

    ``frame`` holds feature values as the writer takes them: ``observation.images.*`` uint8 [H, W, 3],
    other ``observation.*`` vectors, ``action``, and optionally value/stage/control_source/intervention.
    """
    set_frame_time(rec, frame_index, fps, index)
    for key, value in frame.items():
        if key.startswith("observation.images."):
            rec.log(f"{path}/camera/{key.removeprefix('observation.images.')}", rr.Image(np.asarray(value)))
        elif key.startswith("observation."):
            rec.log(f"{path}/state/{key.removeprefix('observation.')}", rr.Scalars(np.asarray(value, np.float64)))
    if "action" in frame:
        rec.log(f"{path}/action", rr.Scalars(np.asarray(frame["action"], np.float64)))
    value = frame.get("value")
    if value is not None and np.isfinite(value):  # NaN means "not scored": leave a gap
        rec.log(f"{path}/value", rr.Scalars(float(value)))
    if "stage" in frame:
        rec.log(f"{path}/stage", rr.Scalars(float(frame["stage"])))
    controller = frame.get("control_source")
    if controller is not None:
        skill = bool(frame.get("intervention", controller not in ("policy", "expert")))
        rec.log(f"{path}/intervention", rr.Scalars(float(skill)))
        if controller != previous_controller:
            rec.log(f"{path}/control", rr.TextLog(f"{controller} in control", level="WARN" if skill else "INFO"))
    return controller


def log_event(rec: rr.RecordingStream, path: str, text: str, level: str = "INFO") -> None:
    rec.log(f"{path}/events", rr.TextLog(text, level=level))


def log_episode(rec: rr.RecordingStream, reader: DatasetReader, episode: int, *, images: bool = True) -> str:
    """Replay stored episode ``episode`` (a position in reader.episodes) into ``rec``; returns its path."""
    meta = reader.episodes[episode]
    path = episode_path(meta["source"], meta["episode_index"])
    data = reader.load_episode(episode, images=images)
    fps = reader.fps
    length = int(meta["length"])
    rec.reset_time()  # no timeline value of the previous episode carries over
    set_frame_time(rec, 0, fps, int(meta["dataset_from_index"]))
    info = {k: meta.get(k) for k in ("task", "kind", "round", "success", "progress", "policy_checkpoint",
                                     "judge_verdict", "meta", "length", "source", "episode_index")}
    rec.log(f"{path}/info", rr.TextDocument(f"```json\n{json.dumps(info, indent=2, default=str)}\n```",
                                            media_type="text/markdown"))
    keys = [k for k in data if k.startswith("observation.")] + ["action", "value", "stage",
                                                                "control_source", "intervention"]
    controller = None
    for t in range(length):
        frame = {k: data[k][t] for k in keys if k in data}
        controller = log_frame(rec, path, frame, frame_index=t, fps=fps, previous_controller=controller,
                               index=int(data["index"][t]))
        segment = int(data["segment_index"][t])
        if segment >= 0 and (t == 0 or int(data["segment_index"][t - 1]) != segment):
            verdict = "accepted" if data["segment_accepted"][t] else "rejected"
            log_event(rec, path, f"repair segment {segment} ({controller}) starts: {verdict}", "WARN")
    for event in meta.get("failure_events") or []:
        at = next((event[k] for k in _EVENT_TIME_KEYS if isinstance(event, dict) and k in event), length - 1)
        set_frame_time(rec, min(int(at), length - 1), fps)
        log_event(rec, path, f"failure event: {json.dumps(event, default=str)}", "ERROR")
    set_frame_time(rec, length - 1, fps)
    success = meta.get("success")
    log_event(rec, path, f"outcome: success={success} progress={meta.get('progress')}",
              "INFO" if success else "WARN")
    if meta.get("judge_verdict") is not None:
        log_event(rec, path, f"judge verdict: {json.dumps(meta['judge_verdict'], default=str)}")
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
