"""``skillshot improve``: bring up the stack, make the initial data and models, run K rounds, report.

    skillshot improve --task stack3            # the default experiment (~14-16 min on 2 cores, two robots)
    skillshot improve --task drawer --quick    # a short one (~3 min)
    skillshot improve --task stack3 --connect tcp/<router>:7447 --run-id R   # on a running stack, its robots

Re-running the same command resumes: finished phases and rounds are kept in ``<out>/state.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

from services.improve.config import QUICK, ImproveConfig
from services.improve.pipeline import Experiment, SettingsMismatch, StackIncomplete, StackMismatch
from services.improve.report import write
from shared.bus import Bus, BusConfig
from shared.launcher import StackFailed, launch
from shared.ports import free_port
from shared.services import live_robots, model_server_args, robot_instances

STACK = ["router", "sim", "policy", "skills", "value", "judge", "recorder", "trainer", "shooter"]
RUN_ID = "improve"


def _yes_no(text: str) -> bool:
    if text.lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a boolean (true / false)")
    return text.lower() in ("1", "true", "yes", "on")


def _names(text: str) -> tuple[str, ...]:
    return tuple(name.strip() for name in text.split(",") if name.strip())


def _parse(argv: list[str]) -> tuple[ImproveConfig, argparse.Namespace]:
    parser = argparse.ArgumentParser(prog="skillshot improve", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (2 rounds, small data, few steps)")
    parser.add_argument("--connect", help="use the running stack behind this router instead of starting one")
    parser.add_argument("--run-id", default=RUN_ID, help="run id of the stack (with --connect)")
    for f in dataclasses.fields(ImproveConfig):
        kind = _yes_no if isinstance(f.default, bool) else _names if isinstance(f.default, tuple) else type(f.default)
        parser.add_argument("--" + f.name.replace("_", "-"), type=kind, default=None,
                            help=f"{f.metadata.get('help', '')} (default: {f.default!r})")
    args = parser.parse_args(argv)
    values = {**(QUICK if args.quick else {})}
    values.update({f.name: getattr(args, f.name) for f in dataclasses.fields(ImproveConfig)
                   if getattr(args, f.name) is not None})
    if "out" not in values:
        values["out"] = f"runs/{values.get('task', 'stack3')}{'-quick' if args.quick else ''}"
    return ImproveConfig(**values), args


def _stack_args(cfg: ImproveConfig) -> dict[str, list[str]]:
    cameras = "" if cfg.obs_mode == "state" else "front,wrist"
    shooting = cfg.shooting()
    servers = model_server_args(cfg.n_robots)
    return {
        "sim": ["--task", cfg.task, "--cameras", cameras],
        "policy": ["--task", cfg.task, "--noise-scale", str(cfg.n_policy_noise_scale), *servers.get("policy", [])],
        "skills": ["--noise-scale", str(cfg.n_skill_noise_scale), *servers.get("skills", [])],
        "value": ["--task", cfg.task, *servers.get("value", [])],
        "judge": ["--backend", cfg.judge],
        "recorder": ["--root", str(cfg.root / "datasets"), "--rerun", "file"],
        "trainer": ["--torch-threads", str(cfg.threads)],
        "shooter": ["--task", cfg.task, "--n-exec", str(shooting.n_exec), "--consecutive-ok", str(shooting.consecutive_ok),
                    "--verify-every", str(shooting.verify_every), "--audit" if shooting.audit else "--no-audit",
                    "--complete-check-every", str(shooting.complete_check_every)],
    }


def on_connected_stack(cfg: ImproveConfig, live: list[tuple[str, str]]) -> ImproveConfig:
    """The run on a stack it did not start: robots left to the default (0) become every robot the stack has
    (``live``: its live (role, instance) pairs); with none live, one, and the run then names what is missing."""
    return dataclasses.replace(cfg, robots=max(1, live_robots(live))) if cfg.robots == 0 else cfg


def main(argv: list[str] | None = None) -> int:
    try:
        cfg, args = _parse(list(sys.argv[1:] if argv is None else argv))
    except ValueError as exc:
        print(f"skillshot improve: {exc}", file=sys.stderr)
        return 2
    cfg.root.mkdir(parents=True, exist_ok=True)
    # This process only runs batch-1 inference (labelled rollouts, trigger audit; training is the
    # trainer's): one torch thread, as the model servers use, is ~20x faster here than two
    # threads contending with the stack's processes for 2 cores.
    import torch

    torch.set_num_threads(1)
    started = time.monotonic()
    stack = None
    if args.connect:
        bus = Bus(BusConfig(mode="client", connect=(args.connect,)), args.run_id)
        cfg = on_connected_stack(cfg, bus.alive(2.0))
    else:
        port = cfg.port or free_port()
        print(f"skillshot improve: starting the stack (router tcp/127.0.0.1:{port}, logs in {cfg.root / 'logs'})")
        try:
            stack, bus = launch(STACK, RUN_ID, port=port, extra_args=_stack_args(cfg), timeout=120,
                                log_dir=cfg.root / "logs", instances=robot_instances(cfg.n_robots))
        except StackFailed as exc:
            print(f"skillshot improve: {exc}", file=sys.stderr)
            return 1
    try:
        state = Experiment(cfg, bus).run()
        config = {**cfg.recorded(), "n_demos": cfg.n_demos, "n_eval": cfg.n_eval}
        results = write(state, config, cfg.root)
    except KeyboardInterrupt:
        print("\nskillshot improve: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    except SettingsMismatch as exc:
        print(f"skillshot improve: {exc}", file=sys.stderr)
        return 2
    except (StackIncomplete, StackMismatch) as exc:
        print(f"skillshot improve: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.close()
        if stack is not None:
            stack.stop()
    elapsed = time.monotonic() - started
    curve = " -> ".join(f"{r['eval']['success']['mean']:.2f}" for r in results["rounds"])
    print(f"\nskillshot improve: {cfg.task} unaided success {curve} (plateau {results['plateau']['success']:.2f}); "
          f"report {cfg.root / 'report.md'}; {elapsed / 60:.1f} min")
    print(json.dumps({"final_success": results["final_success"], "initial_success": results["initial_success"]}))
    return 0
