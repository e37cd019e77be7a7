"""Benchmark the dataset writer the recorder uses: 10 Hz episodes of 300 frames, two 96×96 cameras.

Reports the frame rate the writer sustains (add_frame + commit, as fast as it can go), the time from
episode end to committed (commit_episode, including fsyncs), and bytes on disk per frame, against
the issue's targets: >= 20x a 10 Hz control rate (200 frames/s) and <= 0.5 s per 30 s episode.

    python bench/recorder.py [--episodes 5] [--frames 300] [--lossless] [--dir DIR] [--scaling 1000]

``--scaling N`` also commits N short episodes into one dataset twice, side by side: with the episodes
table in files of ``EPISODES_PER_FILE`` rows (the layout) and in one file (the layout before, every
commit rewriting every row). It reports a commit's cost and the recorder's per-commit read-back
(``DatasetReader.refresh``, and a new reader as the recorder made before) over the first and the last
episodes file's worth of episodes: the ratio late / early is what the layout is judged by (~1: a
commit's cost does not grow with the dataset).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shared.dataset import DatasetReader, DatasetWriter
from shared.dataset import layout as L
from shared.dataset.validate import validate

FPS = 10
SIZE = 96
TARGET_FPS = 20 * FPS
TARGET_COMMIT_S = 0.5
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": [8], "names": None},
    "observation.environment_state": {"dtype": "float32", "shape": [10], "names": None},
    "observation.images.front": {"dtype": "video", "shape": [SIZE, SIZE, 3], "names": None},
    "observation.images.wrist": {"dtype": "video", "shape": [SIZE, SIZE, 3], "names": None},
    "action": {"dtype": "float32", "shape": [7], "names": None},
}


def rendered_image(t: int, camera: int, rng: np.random.Generator) -> np.ndarray:
    """Renderer-like content: shaded background, a moving block, a little sensor noise."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    img = np.stack([xx * 2 + 30 * camera, yy * 2, np.full_like(xx, 90)], axis=-1).astype(np.int16)
    x0 = (t * 2 + 20 * camera) % (SIZE - 20)
    img[30:50, x0:x0 + 20] = (200, 60, 40)
    img += rng.integers(-2, 3, img.shape, dtype=np.int16)
    return np.clip(img, 0, 255).astype(np.uint8)


def run(root: Path, episodes: int, frames: int, lossless: bool) -> dict[str, float]:
    rng = np.random.default_rng(0)
    # pre-render so the benchmark times the writer, not the synthetic renderer
    images = [[rendered_image(t, cam, rng) for t in range(frames)] for cam in range(2)]
    writer = DatasetWriter.create(root, fps=FPS, features=FEATURES, robot_type="floating_gripper", lossless=lossless)
    add_s, commit_s = 0.0, []
    for ep in range(episodes):
        writer.begin_episode(task="put the cube in the bowl", kind="shooting")
        start = time.perf_counter()
        for t in range(frames):
            skill = 100 <= t < 140
            writer.add_frame({
                "observation.state": rng.standard_normal(8).astype(np.float32),
                "observation.environment_state": rng.standard_normal(10).astype(np.float32),
                "observation.images.front": images[0][t], "observation.images.wrist": images[1][t],
                "action": rng.standard_normal(7).astype(np.float32),
                "control_source": "regrasp" if skill else "policy", "segment_index": 0 if skill else -1,
                "segment_accepted": skill, "value": 0.5, "stage": t // 100,
            })
        add_s += time.perf_counter() - start
        start = time.perf_counter()
        writer.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []}, round=ep)
        commit_s.append(time.perf_counter() - start)
    writer.close()
    total = episodes * frames
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    report = validate(root)
    if not report.ok:
        raise SystemExit(f"benchmark dataset is invalid: {report.errors}")
    assert DatasetReader(root).num_frames == total
    return {
        "add_fps": total / add_s,
        "sustained_fps": total / (add_s + sum(commit_s)),
        "commit_median_s": statistics.median(commit_s),
        "commit_max_s": max(commit_s),
        "bytes_per_frame": size / total,
    }


SCALING_FEATURES = {k: v for k, v in FEATURES.items() if v["dtype"] != "video"}
SCALING_FRAMES = 20


def scaling_run(root: Path, episodes: int, per_file: int, window: int) -> dict[str, float]:
    """Commit ``episodes`` short camera-less episodes with ``per_file`` rows an episodes file: median
    commit and read-back seconds over the first and the last ``window`` episodes."""
    rng = np.random.default_rng(0)
    frame = {"observation.state": rng.standard_normal(8).astype(np.float32),
             "observation.environment_state": rng.standard_normal(10).astype(np.float32),
             "action": rng.standard_normal(7).astype(np.float32)}
    saved, L.EPISODES_PER_FILE = L.EPISODES_PER_FILE, per_file
    try:
        writer = DatasetWriter.create(root, fps=FPS, features=SCALING_FEATURES, robot_type="floating_gripper")
        reader = DatasetReader(root)
        commit_s, reopen_s, refresh_s = [], [], []
        for ep in range(episodes):
            writer.begin_episode(task="put the cube in the bowl", kind="shooting")
            for _ in range(SCALING_FRAMES):
                writer.add_frame(frame)
            start = time.perf_counter()
            writer.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []}, round=0)
            commit_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            reader.refresh()
            refresh_s.append(time.perf_counter() - start)
            if ep < window or ep >= episodes - window:
                start = time.perf_counter()
                DatasetReader(root)
                reopen_s.append(time.perf_counter() - start)
        writer.close()
    finally:
        L.EPISODES_PER_FILE = saved
    if reader.num_episodes != episodes or not validate(root).ok:
        raise SystemExit(f"scaling dataset {root} is not what was written")
    early, late = slice(0, window), slice(-window, None)
    return {f"{name}_{end}": statistics.median(values[part]) for name, values in
            (("commit", commit_s), ("reopen", reopen_s), ("refresh", refresh_s))
            for end, part in (("early", early), ("late", late))}


def scaling_table(split: dict[str, float], one_file: dict[str, float], episodes: int, window: int) -> str:
    lines = [f"| per commit (median of {window}) | episodes 1-{window} ms | "
             f"episodes {episodes - window + 1}-{episodes} ms | late / early |", "|---|---:|---:|---:|"]
    rows = [(f"commit, episodes table in files of {window}", split, "commit"),
            ("commit, episodes table in one file (before)", one_file, "commit"),
            (f"recorder read-back: DatasetReader.refresh, files of {window}", split, "refresh"),
            ("recorder read-back: DatasetReader.refresh, one file", one_file, "refresh"),
            ("recorder read-back: a new DatasetReader, one file (before)", one_file, "reopen")]
    lines += [f"| {name} | {r[f'{key}_early'] * 1e3:.2f} | {r[f'{key}_late'] * 1e3:.2f} | "
              f"{r[f'{key}_late'] / r[f'{key}_early']:.2f} |" for name, r, key in rows]
    return "\n".join(lines)


def table(r: dict[str, float], frames: int) -> str:
    rows = [
        ("writer sustained frames/s (add + commit)", f"{r['sustained_fps']:.0f}", f">= {TARGET_FPS}",
         f"{r['sustained_fps'] / TARGET_FPS:.1f}x"),
        ("add_frame frames/s", f"{r['add_fps']:.0f}", f">= {TARGET_FPS}", f"{r['add_fps'] / TARGET_FPS:.1f}x"),
        (f"episode end -> committed, median ({frames} frames)", f"{r['commit_median_s'] * 1000:.0f} ms",
         f"<= {TARGET_COMMIT_S * 1000:.0f} ms", f"{TARGET_COMMIT_S / r['commit_median_s']:.1f}x better"),
        ("episode end -> committed, worst", f"{r['commit_max_s'] * 1000:.0f} ms",
         f"<= {TARGET_COMMIT_S * 1000:.0f} ms", f"{TARGET_COMMIT_S / r['commit_max_s']:.1f}x better"),
        ("bytes per frame (2 cameras + columns)", f"{r['bytes_per_frame']:.0f}", "-", "-"),
    ]
    lines = ["| metric | measured | target | ratio |", "|---|---|---|---|"]
    lines += [f"| {' | '.join(row)} |" for row in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--lossless", action="store_true", help="bit-exact cameras (libx264rgb qp 0)")
    parser.add_argument("--dir", type=Path, help="where to write (default: a temporary directory)")
    window = L.EPISODES_PER_FILE  # a full episodes file at each end
    parser.add_argument("--scaling", type=int, default=0, metavar="N",
                        help=f"also time commits early and late in a dataset of N short episodes (a multiple of "
                             f"{window}, >= {2 * window})")
    args = parser.parse_args(argv)
    if args.scaling and (args.scaling < 2 * window or args.scaling % window):
        parser.error(f"--scaling needs a multiple of {window} episodes, at least {2 * window}")
    with tempfile.TemporaryDirectory(prefix="skillshot-bench-") as tmp:
        root = args.dir or Path(tmp) / "dataset"
        results = run(root, args.episodes, args.frames, args.lossless)
    mode = "lossless" if args.lossless else "h264 crf 18"
    print(f"recorder writer benchmark: {args.episodes} episodes x {args.frames} frames at {FPS} Hz, "
          f"2 cameras {SIZE}x{SIZE}, {mode}\n")
    print(table(results, args.frames))
    if args.scaling:
        with tempfile.TemporaryDirectory(prefix="skillshot-bench-") as tmp:
            split = scaling_run(Path(tmp) / "split", args.scaling, window, window)
            one_file = scaling_run(Path(tmp) / "one-file", args.scaling, args.scaling + 1, window)
        print(f"\ndataset scaling: {args.scaling} episodes x {SCALING_FRAMES} frames, no cameras, each end a full "
              f"episodes file\n")
        print(scaling_table(split, one_file, args.scaling, window))
    ok = results["sustained_fps"] >= TARGET_FPS and results["commit_max_s"] <= TARGET_COMMIT_S
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
