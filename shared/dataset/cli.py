"""`skillshot dataset info|validate <dir>`: summarise or check a dataset.

Exit codes: 0 fine, 1 the dataset has problems (printed one per line on stderr), 2 usage error.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from shared.dataset.layout import DatasetError
from shared.dataset.reader import DatasetReader
from shared.dataset.validate import validate


def summarize(root: str | Path) -> dict[str, Any]:
    """The numbers `dataset info` prints: totals, tasks, kinds, controllers' share, accepted repairs.

    Reads only the small per-frame columns (never a video).
    """
    reader = DatasetReader(root)
    controllers: Counter[str] = Counter()
    repair_frames = 0
    repair_segments = 0
    intervention_frames = 0
    for pos in range(reader.num_episodes):
        cols = reader.load_columns(pos, ["control_source", "intervention", "segment_index", "segment_accepted"])
        controllers.update(cols["control_source"].tolist())
        accepted = cols["segment_accepted"].astype(bool) & cols["intervention"].astype(bool)
        intervention_frames += int(cols["intervention"].sum())
        repair_frames += int(accepted.sum())
        repair_segments += len(np.unique(cols["segment_index"][accepted]))
    frames = reader.num_frames
    tasks = Counter(e["task"] for e in reader.episodes)
    size = sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
    return {
        "root": str(root), "fps": reader.fps, "robot_type": reader.info.get("robot_type"),
        "episodes": reader.num_episodes, "frames": frames,
        "cameras": reader.video_keys,
        "tasks": dict(tasks),
        "kinds": dict(Counter(e["kind"] for e in reader.episodes)),
        "success_rate": _mean([e["success"] for e in reader.episodes if e["success"] is not None]),
        "controllers": {k: {"frames": n, "share": n / frames} for k, n in controllers.most_common()},
        "intervention_frames": intervention_frames,
        "accepted_repairs": {"segments": repair_segments, "frames": repair_frames},
        "bytes": size, "bytes_per_frame": size / frames if frames else None,
    }


def _mean(values: list[bool]) -> float | None:
    return sum(values) / len(values) if values else None


def _print_info(s: dict[str, Any]) -> None:
    print(f"dataset      {s['root']}  (robot {s['robot_type']}, {s['fps']} fps, cameras: {', '.join(s['cameras']) or '-'})")
    print(f"episodes     {s['episodes']}   frames {s['frames']}   {s['bytes'] / 1e6:.1f} MB"
          + (f" ({s['bytes_per_frame']:.0f} B/frame)" if s["bytes_per_frame"] else ""))
    print(f"kinds        {', '.join(f'{k}: {n}' for k, n in s['kinds'].items()) or '-'}")
    if s["success_rate"] is not None:
        print(f"success      {s['success_rate']:.0%}")
    print(f"tasks        {len(s['tasks'])}")
    for task, n in s["tasks"].items():
        print(f"  {n:5d} × {task}")
    print("controllers  (share of frames)")
    for name, c in s["controllers"].items():
        print(f"  {c['share']:6.1%}  {name}  ({c['frames']} frames)")
    rep = s["accepted_repairs"]
    print(f"repairs      {rep['segments']} accepted segment(s), {rep['frames']} frames "
          f"({s['intervention_frames']} frames under a skill in all)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillshot dataset", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="episodes, frames, tasks, kinds, controllers' share, accepted repairs")
    info.add_argument("root", type=Path)
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    check = sub.add_parser("validate", help="check layout, fields and video/data alignment")
    check.add_argument("root", type=Path)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.command == "info":
        try:
            summary = summarize(args.root)
        except DatasetError as exc:
            print(f"skillshot dataset info: {exc}", file=sys.stderr)
            return 1
        if args.json:
            print(json.dumps(summary, indent=2))
        else:
            _print_info(summary)
        return 0
    report = validate(args.root)
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    for error in report.errors:
        print(f"error: {error}", file=sys.stderr)
    if not report.ok:
        print(f"{args.root}: INVALID ({len(report.errors)} error(s))", file=sys.stderr)
        return 1
    print(f"{args.root}: valid LeRobot v3.0 dataset" + (f" ({len(report.warnings)} warning(s))" if report.warnings else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
