"""``skillshot eval`` and ``skillshot shoot``: the shooter's jobs from the command line.

    skillshot eval --task drawer --checkpoint runs/drawer/checkpoints/policy-...   # in-process
    skillshot eval --connect tcp/<router>:7447 --run-id R --episodes 20             # a running stack
    skillshot shoot --connect tcp/<router>:7447 --run-id R --seeds 0-3 --dataset try --flush

``eval`` scores the task policy alone (no critic, judge or skills) on the fixed evaluation seeds
that ``skillshot improve`` uses, with bootstrap 95 % CIs: in this process on a local sim and a
checkpoint, or through a running stack's shooter (whatever policy its policy server holds).
``shoot`` asks a running stack's shooter for shooting rollouts (``--no-shoot``: the policy alone),
recorded by its recorder. Both send one episode per request, so a dead service ends the job
with an error naming it after one request's timeout, and the progress bar moves per episode.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from services.shooter.evaluate import EpisodeOutcome, Evaluation, run_episode, summarize
from shared.bus import Bus, BusConfig
from shared.errors import BusError
from shared.messages import Command, Reply


def _seed_list(text: str) -> list[int]:
    """``"0-3,7"`` -> ``[0, 1, 2, 3, 7]``."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            seeds += list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds {text!r}: expected e.g. 0-3,7") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"seeds {text!r}: expected non-negative seeds")
    return seeds


def _bus_args(parser: argparse.ArgumentParser, required: bool) -> None:
    parser.add_argument("--connect", required=required, help="router endpoint of a running stack, e.g. tcp/host:7447")
    parser.add_argument("--run-id", default="default", help="run id of that stack")
    parser.add_argument("--robot", default="r0", help="robot (shooter instance) to use")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds one episode may take")


def _bus(args: argparse.Namespace) -> Bus:
    return Bus(BusConfig(mode="client", connect=(args.connect,)), args.run_id)


def _shooter(bus: Bus, args: argparse.Namespace, op: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    client = bus.client(bus.keys.service_op("shooter", args.robot, op), Reply, "shooter", args.timeout)
    return lambda payload: client.call(Command(name=op, args=payload)).data


def _write(evaluation: Evaluation, label: str, out: Path | None) -> None:
    s, p = evaluation.success, evaluation.progress
    table = ("| policy | N | success | 95 % CI | progress | 95 % CI |\n|---|---|---|---|---|---|\n"
             f"| {label} | {len(evaluation.episodes)} | {s.mean:.2f} | [{s.low:.2f}, {s.high:.2f}] "
             f"| {p.mean:.2f} | [{p.low:.2f}, {p.high:.2f}] |\n")
    print("\n" + table)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps({"policy": label, **evaluation.as_dict()}, indent=1))
        (out / "eval.md").write_text(f"# Unaided evaluation\n\n{table}")
        print(f"written {out / 'eval.json'} and {out / 'eval.md'}")


def _eval_local(args: argparse.Namespace, seeds: list[int]) -> tuple[Evaluation, str]:
    import torch

    from services.learning import load_checkpoint
    from services.serving.noise import EpisodeNoise
    from services.sim.robot import SimRobot
    from sim.env import Env

    torch.set_num_threads(args.torch_threads)
    policy = load_checkpoint(args.checkpoint, kind="policy")
    source = EpisodeNoise(policy, args.noise_scale)  # the noise a one-robot stack's policy server would draw
    env = Env(args.task, cameras=tuple(c for c in args.cameras.split(",") if c))
    robot = SimRobot("eval", env)
    outcomes = []
    try:
        for seed in (bar := tqdm(seeds, desc=f"eval {args.task}", unit="ep")):
            outcomes.append(run_episode(robot, source, env.task.instruction, seed, args.n_exec))
            bar.set_postfix(success=f"{sum(o.success for o in outcomes)}/{len(outcomes)}")
    finally:
        env.close()
    return summarize(outcomes), policy.checkpoint_id


def _eval_remote(args: argparse.Namespace, seeds: list[int]) -> tuple[Evaluation, str]:
    with _bus(args) as bus:
        evaluate = _shooter(bus, args, "evaluate")
        outcomes, checkpoints = [], set()
        for seed in (bar := tqdm(seeds, desc=f"eval via shooter/{args.robot}", unit="ep")):
            reply = evaluate({"seeds": [seed], "n_exec": args.n_exec})
            outcomes += [EpisodeOutcome.from_dict(e) for e in reply["episodes"]]
            checkpoints.add(reply.get("checkpoint") or "?")
            bar.set_postfix(success=f"{sum(o.success for o in outcomes)}/{len(outcomes)}")
    if len(checkpoints) > 1:
        print(f"note: the policy server reloaded during the evaluation: {sorted(checkpoints)}", file=sys.stderr)
    return summarize(outcomes), ",".join(sorted(checkpoints))


def eval_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillshot eval", description="Unaided evaluation of a task policy.")
    parser.add_argument("--checkpoint", help="policy checkpoint to evaluate in this process (else --connect)")
    parser.add_argument("--task", default="stack3", help="sim task (in-process evaluation)")
    parser.add_argument("--cameras", default="", help="cameras of the in-process sim (an rgb policy needs front,wrist)")
    parser.add_argument("--n-exec", type=int, default=0,
                        help="actions executed per chunk (0: as skillshot improve runs --task, 8)")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads of the in-process policy (1: batch-1 inference gains nothing from more)")
    parser.add_argument("--noise-scale", type=float, default=-1.0,
                        help="std of the in-process policy's initial noise (-1: as skillshot improve runs --task; "
                             "with --connect the policy server's own --noise-scale holds)")
    parser.add_argument("--episodes", type=int, default=0, help="N (0: the task's default, 30 Stack-3 / 20 else)")
    parser.add_argument("--seeds", type=_seed_list, help="explicit seeds instead of the evaluation range")
    parser.add_argument("--out", type=Path, help="also write eval.json and eval.md here")
    _bus_args(parser, required=False)
    args = parser.parse_args(argv)
    if bool(args.checkpoint) == bool(args.connect):
        parser.error("give exactly one of --checkpoint (in-process) or --connect (a running stack)")
    if args.n_exec < 0:
        parser.error(f"--n-exec must be >= 1 (0: the task's default), got {args.n_exec}")
    if not (args.noise_scale == -1.0 or 0.0 <= args.noise_scale <= 1.0):
        parser.error(f"--noise-scale must be in [0, 1] (-1: the task's default), got {args.noise_scale}")
    from services.improve.config import SEED_BASE, task_default, task_noise_scale

    n = args.episodes or task_default(args.task, "eval_episodes")
    args.n_exec = args.n_exec or task_default(args.task, "policy_exec")
    if args.noise_scale == -1.0:
        args.noise_scale = task_noise_scale(args.task, "policy")
    seeds = args.seeds or list(range(SEED_BASE["eval"], SEED_BASE["eval"] + n))  # the scenes improve scores
    try:
        evaluation, label = (_eval_local if args.checkpoint else _eval_remote)(args, seeds)
    except (BusError, ValueError, OSError) as exc:
        print(f"skillshot eval: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    _write(evaluation, label, args.out)
    return 0


def shoot_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillshot shoot", description="Shooting rollouts on a running stack.")
    _bus_args(parser, required=True)
    parser.add_argument("--seeds", type=_seed_list, default=[0], help="one rollout per seed, e.g. 0-3,7")
    parser.add_argument("--dataset", default="shoot", help="dataset the recorder writes the rollouts to")
    parser.add_argument("--round", type=int, default=0, help="round index stored with the episodes")
    parser.add_argument("--no-shoot", action="store_true", help="the policy alone: no critic, judge or skills")
    parser.add_argument("--flush", action="store_true", help="then wait until the recorder committed them")
    parser.add_argument("--keep-going", action="store_true",
                        help="a rollout request that fails (a dead service) is reported and the next one runs")
    args = parser.parse_args(argv)
    kind = "eval" if args.no_shoot else "shooting"
    rollouts: list[dict[str, Any]] = []
    errors = 0
    try:
        with _bus(args) as bus:
            collect = _shooter(bus, args, "collect")
            for seed in tqdm(args.seeds, desc=f"{kind} rollouts on {args.robot}", unit="ep"):
                try:
                    reply = collect({"seeds": [seed], "round": args.round, "dataset": args.dataset,
                                     "kind": kind, "shoot": not args.no_shoot})
                except BusError as exc:
                    if not args.keep_going:
                        raise
                    errors += 1
                    tqdm.write(f"seed {seed}: {type(exc).__name__}: {exc}")
                    continue
                rollouts += reply["rollouts"]
                r = reply["rollouts"][-1]
                tqdm.write(f"seed {seed}: {r['status']}, {r['steps']} steps, {r['triggers']} trigger(s), "
                           f"{r['retries']} retries, {sum(g['accepted'] for g in r['segments'])} accepted repair(s)"
                           + (f" ({r['error']})" if r.get("error") else ""))
            listing = None
            if args.flush:
                flush = bus.client(bus.keys.service_op("recorder", "0", "flush"), Reply, "recorder", 120.0)
                listing = flush.call(Command(name="flush", args={"timeout_s": 60})).data
    except BusError as exc:
        print(f"skillshot shoot: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    statuses: dict[str, int] = {}
    for r in rollouts:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    summary = {"rollouts": len(rollouts), "request_errors": errors, "statuses": statuses,
               "recorded": sum(statuses.get(s, 0) for s in ("complete", "incomplete")), "recorder": listing}
    print(json.dumps(summary))
    return 0
