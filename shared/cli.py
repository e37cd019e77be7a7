"""The `skillshot` command: one entry point, subcommands dispatched through an explicit table.

Each subcommand names the module and function that implements it as ``"module:function"``;
the function takes the remaining argv and returns an exit code. Modules are imported only
when their subcommand runs, so `skillshot status` never pays for torch or MuJoCo.
"""

from __future__ import annotations

import importlib
import sys

# subcommand -> (implementation "module:function", one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "up": ("shared.launcher:up", "start the whole stack as local processes and wait until all are live"),
    "status": ("shared.launcher:status", "list the live services of a run"),
    "demos": ("sim.demos:main", "generate scripted-expert task or skill demonstrations"),
    "dataset": ("shared.dataset.cli:main", "inspect or validate a dataset (info | validate)"),
    "view": ("services.recorder.visualize:main", "write or open a Rerun recording of a stored episode"),
    "improve": ("services.improve.cli:main", "the main job: autonomous improvement rounds and a report"),
    "eval": ("services.shooter.cli:eval_main", "unaided evaluation of a task policy (in-process or on a running stack)"),
    "shoot": ("services.shooter.cli:shoot_main", "shooting rollouts on a running stack, recorded by its recorder"),
    "train": ("services.trainer.cli:main", "train or fine-tune a policy, skill library or value model"),
}


def _usage() -> str:
    from shared.services import SERVICES

    width = max(len(n) for n in [*SUBCOMMANDS, *SERVICES])
    lines = ["usage: skillshot <command> [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in SUBCOMMANDS.items()]
    lines += ["", "services (each also runs as `python -m services.<name>`):"]
    lines += [f"  {name:<{width}}  {entry.help}" for name, entry in SERVICES.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from shared.services import SERVICES

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command, rest = argv[0], argv[1:]
    if command in SUBCOMMANDS:
        target = SUBCOMMANDS[command][0]
    elif command in SERVICES:
        target = f"{SERVICES[command].module}.__main__:main"
    else:
        print(f"skillshot: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, func_name = target.split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    return int(func(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
