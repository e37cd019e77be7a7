"""How much of a run's gain is the repairs'? Its rounds against the same updates on D_0 alone.

``python bench/update_control.py RUN_DIR [--rounds K]``

Each round of a ``skillshot improve`` run fine-tunes the previous policy on D_0 u R_0 .. R_k. A policy whose
initial training stopped short of its plateau on D_0 also gains from those steps on D_0 alone, and one
update's success moves with its training seed by about as much as the loop is meant to add. This chains
the run's own update recipe (steps, learning rate, warm-up, seed) from its initial policy with no repairs
in the mix, evaluates every update as the run evaluates (its seeds, N, chunk execution and noise scale),
and prints both curves side by side. The difference is what the retained repairs added.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    from oracle_repairs import update_and_evaluate

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--rounds", type=int, default=0, help="updates to chain (0: as many as the run has)")
    args = parser.parse_args(argv)
    state = json.loads((args.run_dir / "state.json").read_text())
    rounds = [r for r in state["rounds"] if "eval" in r]
    count = args.rounds or len(rounds)
    if count < 1:
        parser.error(f"{args.run_dir} has no evaluated round: give --rounds")
    seed = int(state.get("config", {}).get("seed", 0))
    parent = state["phases"]["policy0"]["path"]
    control = []
    with tempfile.TemporaryDirectory(prefix="update-control-") as out:
        for k in range(count):
            parent, evaluation = update_and_evaluate(state, parent, [], seed=seed, out=Path(out))
            control.append(evaluation)
            print(f"update {k} on D_0 alone: success {evaluation['success']['mean']:.2f}", file=sys.stderr)

    def cell(evaluation: dict | None) -> str:
        if evaluation is None:
            return "-"
        success, progress = evaluation["success"], evaluation["progress"]
        low, high = success["ci95"]
        return f"{success['mean']:.2f} [{low:.2f}, {high:.2f}] / {progress['mean']:.2f}"

    initial = state["phases"]["eval0"]
    print(f"\n## Updates with and without the repairs ({args.run_dir}; success [95 % CI] / progress)\n")
    print("| round | the run (D_0 u R_0 .. R_k) | D_0 alone |")
    print("|---|---|---|")
    print(f"| initial | {cell(initial)} | {cell(initial)} |")
    for k, evaluation in enumerate(control):
        print(f"| {k} | {cell(rounds[k]['eval'] if k < len(rounds) else None)} | {cell(evaluation)} |")
    mean = lambda evs: sum(e["success"]["mean"] for e in evs) / len(evs)  # noqa: E731
    ran = [r["eval"] for r in rounds[:count]]
    if ran:
        print(f"\nMean success over the rounds: the run {mean(ran):.2f}, D_0 alone {mean(control):.2f}; "
              f"plateau (best of the last three) {max(e['success']['mean'] for e in ran[-3:]):.2f} against "
              f"{max(e['success']['mean'] for e in control[-3:]):.2f}.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
