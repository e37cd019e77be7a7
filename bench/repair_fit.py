"""Does each round's update take in the retained repairs? The policy's chunk error on every round's repairs.

``python bench/repair_fit.py RUN_DIR [--windows 600] [--checkpoint EXTRA ...]``

For the run's initial policy and each round's update (``state.json``), and any extra policy checkpoints, the
first ``n_exec`` actions of the chunk it samples (fixed noise, at the run's noise scale) on windows of each round's retained repairs R_k
and of the expert demos D_0 are compared with the actions executed there: mean TCP position error in cm. The
update after round k trained on R_0 ... R_k, so the cells right of the diagonal are repairs it never saw,
taken at the states the updated policy failed in: a drop there is the repairs carrying over; a drop on the
diagonal only is the update fitting what it trained on.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    import torch

    from services.improve.config import ImproveConfig
    from services.learning import load_checkpoint
    from services.learning.features import ACTION, ACTION_IS_PAD
    from services.trainer.data import DataPart, policy_windows

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--windows", type=int, default=600, help="windows drawn from each data set")
    parser.add_argument("--checkpoint", action="append", default=[], help="another policy checkpoint to compare")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    state = json.loads((args.run_dir / "state.json").read_text())
    rounds = [r for r in state["rounds"] if "update" in r]
    checkpoints = [("initial policy", state["phases"]["policy0"]["path"])]
    checkpoints += [(f"update {r['round']}", r["update"]["path"]) for r in rounds]
    checkpoints += [(Path(c).name, c) for c in args.checkpoint]
    sets = {f"R_{r['round']}": policy_windows([DataPart(p, take="repairs") for p in r["collect"]["datasets"]],
                                               16, False)[0] for r in rounds}
    sets["D_0"] = policy_windows([DataPart(state["phases"]["demos"]["path"])], 16, False)[0]
    rng = np.random.default_rng(0)
    drawn = {name: rng.choice(len(w), min(len(w), args.windows), replace=False) for name, w in sets.items() if len(w)}
    recorded = ImproveConfig.from_recorded(state.get("config", {}))  # none recorded: the settings as they ran then
    n_exec, noise_scale = recorded.n_policy_exec, recorded.n_policy_noise_scale
    print(f"\n## Chunk error on retained repairs ({args.run_dir}; first {n_exec} actions, TCP position, cm)\n")
    print("| checkpoint | " + " | ".join(drawn) + " |")
    print("|---|" + "---:|" * len(drawn))
    for label, path in checkpoints:
        policy = load_checkpoint(path, kind="policy").eval()
        cells = []
        for name, indices in drawn.items():
            batch = sets[name].get_batch(indices)
            noise = noise_scale * np.random.default_rng(1).standard_normal((len(indices), *policy.chunk_shape))
            noise = noise.astype(np.float32)
            sampled = policy.sample_features(batch, noise)[:, :n_exec, :3]
            executed = np.asarray(batch[ACTION])[:, :n_exec, :3]
            valid = ~np.asarray(batch[ACTION_IS_PAD], bool)[:, :n_exec]
            cells.append(f"{np.linalg.norm(sampled - executed, axis=-1)[valid].mean() * 100:.2f}")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
