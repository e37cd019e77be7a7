"""``skillshot train``: one training job from the command line (the same job the service runs).

    skillshot train --kind policy --data runs/d0 --data runs/r0:repairs --out checkpoints \\
        [--parent CKPT] [--steps 3000] [--batch-size 256] [--seed 0] [--obs-mode state] \\
        [--skill NAME=DESCRIPTION ...] [--source-weight 1=2.0 ...]
"""

from __future__ import annotations

import argparse
import json
import sys

from services.trainer.data import DataPart
from services.trainer.jobs import KINDS, TrainJob, run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillshot train", description=__doc__.splitlines()[0])
    parser.add_argument("--kind", choices=KINDS, required=True)
    parser.add_argument("--data", action="append", required=True, metavar="PATH[:all|repairs[:WEIGHT]]",
                        help="a dataset of the mix (repeatable): all its frames, or only accepted repairs")
    parser.add_argument("--out", required=True, help="checkpoint root directory")
    parser.add_argument("--parent", help="fine-tune from this checkpoint")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--obs-mode", choices=("state", "rgb", "rgb+state"), help="fresh models only")
    parser.add_argument("--skill", action="append", default=[], metavar="NAME=DESCRIPTION")
    parser.add_argument("--per-skill", action="store_true",
                        help="kind skill, fresh: one model per skill instead of one multi-skill model")
    parser.add_argument("--source-weight", action="append", default=[], metavar="SOURCE=WEIGHT",
                        help="Sirius-style weight of one part of the mix (its 0-based position)")
    args = parser.parse_args(argv)
    try:
        skills = dict(s.split("=", 1) for s in args.skill)
        weights = [[int(k), float(v)] for k, v in (w.split("=", 1) for w in args.source_weight)]
        job = TrainJob(kind=args.kind, data=tuple(DataPart.parse(d) for d in args.data), out=args.out,
                       parent=args.parent, model={"obs_mode": args.obs_mode} if args.obs_mode else {},
                       train={"steps": args.steps, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                              "num_threads": args.threads, "source_weights": weights},
                       skills=skills, per_skill=args.per_skill)
    except ValueError as exc:
        print(f"skillshot train: {exc}", file=sys.stderr)
        return 2
    result = run(job)
    final = result.losses[-1][1] if result.losses else float("nan")
    print(json.dumps({"checkpoint_id": result.checkpoint_id, "path": str(result.checkpoint_path),
                      "final_loss": final, "samples_per_second": round(result.samples_per_second, 1)}))
    return 0
