"""Scripted-expert success rates: ``python bench/experts.py [--tasks a,b] [--seeds N] [--jobs J]``.

Per task: the full-task demonstration from ``N`` seeded resets, and each stage's expert from ``N``
perturbed/failure starts (``make_stage_start``), as the slow tests in ``tests/sim/test_experts.py``
measure them (``sim.experts.rollout.expert_failures``). Prints a markdown table, then the failing
seeds. ``--jobs`` runs the (task, stage) cells in that many processes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

from sim.experts.rollout import expert_failures  # noqa: E402
from sim.registry import TASKS  # noqa: E402


def _cell(args: tuple[str, int | None, int]) -> list[int]:
    task, stage, seeds = args
    return expert_failures(task, range(seeds), stage)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma list of registered tasks (default: all)")
    parser.add_argument("--seeds", type=int, default=100, help="seeds per cell (0..N-1)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    args = parser.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = set(tasks) - set(TASKS)
    if unknown:
        parser.error(f"unknown tasks {sorted(unknown)}; registered: {sorted(TASKS)}")
    cells = [(task, stage, args.seeds) for task in tasks for stage in (None, *range(len(TASKS[task].stages)))]
    start = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            failures = dict(zip(cells, pool.map(_cell, cells), strict=True))
    else:
        failures = {cell: _cell(cell) for cell in cells}
    rate = {cell: 1.0 - len(failed) / args.seeds for cell, failed in failures.items()}
    print(f"\nExpert success over {args.seeds} seeds (stages: the stage's expert from perturbed starts)\n")
    print("| task | full task | stages |")
    print("|---|---|---|")
    for task in tasks:
        stages = " · ".join(f"`{s.name}` ({s.primitive}) {rate[(task, i, args.seeds)]:.2f}"
                            for i, s in enumerate(TASKS[task].stages))
        print(f"| {task} | {rate[(task, None, args.seeds)]:.2f} | {stages} |")
    print("\nfailing seeds:")
    for (task, stage, _), failed in failures.items():
        if failed:
            print(f"  {task} {'full task' if stage is None else TASKS[task].stages[stage].name}: {failed}")
    print(f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
