"""`skillshot up` and `skillshot status`: the stack as local processes, no Docker needed.

`up` starts the router, then every other service of :data:`shared.services.SERVICES` as
``python -m services.<name>`` connected to it, prefixes their logs, and waits until each
has declared its liveliness token. A service that exits or stays silent past the timeout
is named and the whole stack is stopped (exit 1). With ``--check`` it stops the stack once
all are live (a health check); otherwise it runs until Ctrl-C / SIGTERM and reports any
service that dies.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from shared.bus import DEFAULT_ROUTER_PORT, Bus, BusConfig
from shared.messages import Command, Reply
from shared.service import PARENT_ENV, info_key
from shared.services import ROUTER, SERVICES, model_server_args, robot_instances
from shared.signals import StopSignal

STOP_GRACE_S = 5.0


@dataclass
class Launched:
    """One child process of the stack and the tail of its log."""

    name: str
    instance: str
    process: subprocess.Popen
    tail: deque = field(default_factory=lambda: deque(maxlen=20))

    @property
    def label(self) -> str:
        return _label(self.name, self.instance)


def _label(name: str, instance: str) -> str:
    """A service's name, with its instance when it is not the default stack's (``sim-r1``)."""
    return name if instance == SERVICES[name].instance else f"{name}-{instance}"


def _pump_logs(child: Launched, width: int, log_dir: Path | None) -> None:
    assert child.process.stdout is not None
    label = child.label
    sink = open(log_dir / f"{label}.log", "a") if log_dir else None  # noqa: SIM115 - closed below
    try:
        for line in child.process.stdout:
            child.tail.append(line.rstrip())
            if sink is not None:
                sink.write(line)
                sink.flush()
            else:
                sys.stdout.write(f"{label:>{width}} | {line}")
                sys.stdout.flush()
    finally:
        if sink is not None:
            sink.close()


def merged_args(defaults: tuple[str, ...] | list[str], extra: list[str]) -> list[str]:
    """The default stack's flags, less those ``extra`` sets again, then ``extra``: a service's command line (and
    its log) shows one ``--task drawer``, not ``--task stack3 --task drawer``."""
    given = {arg for arg in extra if arg.startswith("--")}
    merged, i = [], 0
    while i < len(defaults):
        takes_value = i + 1 < len(defaults) and not defaults[i + 1].startswith("--")
        if defaults[i] not in given:
            merged += defaults[i:i + 1 + takes_value]
        i += 1 + takes_value
    return merged + list(extra)


def _command(name: str, run_id: str, router: str, host: str, extra: list[str], instance: str | None = None) -> list[str]:
    entry = SERVICES[name]
    cmd = [sys.executable, "-m", entry.module, "--run-id", run_id, "--instance", instance or entry.instance]
    if name == ROUTER:
        cmd += ["--listen", router]
    else:
        cmd += ["--connect", router, "--listen", f"tcp/{host}:0"]
    return cmd + merged_args(entry.args, extra)


class Stack:
    """The running children; :meth:`stop` ends them all (TERM, then KILL after a grace period).

    Logs go to stdout prefixed with the service name, or to ``<log_dir>/<name>.log``
    (``<name>-<instance>.log`` for an instance other than the default stack's).
    """

    def __init__(self, log_dir: Path | None = None) -> None:
        self.children: list[Launched] = []
        self.log_dir = log_dir
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, cmd: list[str], width: int, instance: str | None = None) -> Launched:
        env = {**dict(SERVICES[name].env), **os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid())}
        process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   env=env, start_new_session=True)
        child = Launched(name, instance or SERVICES[name].instance, process)
        threading.Thread(target=_pump_logs, args=(child, width, self.log_dir), daemon=True).start()
        self.children.append(child)
        return child

    def exited(self) -> list[Launched]:
        return [c for c in self.children if c.process.poll() is not None]

    def stop(self) -> None:
        for child in reversed(self.children):
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for child in self.children:
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"{child.name} did not stop within {STOP_GRACE_S:.0f} s; killing it", file=sys.stderr)
                child.process.kill()
                child.process.wait()


def _wait_live(bus: Bus, stack: Stack, expected: set[tuple[str, str]], timeout: float) -> set[tuple[str, str]]:
    """Block until every expected (role, instance) is live; returns those still missing."""
    live: set[tuple[str, str]] = set()
    lock = threading.Condition()

    def on_change(role: str, instance: str, alive: bool) -> None:
        with lock:
            (live.add if alive else live.discard)((role, instance))
            lock.notify_all()

    bus.watch_alive(on_change)
    deadline = time.monotonic() + timeout
    with lock:
        while not expected <= live and time.monotonic() < deadline:
            if stack.exited():
                break
            lock.wait(timeout=0.05)
        return expected - live


class StackFailed(RuntimeError):
    """A service of the stack exited or did not become live in time (the message names it)."""


def launch(names: list[str], run_id: str, host: str = "127.0.0.1", port: int = DEFAULT_ROUTER_PORT,
           extra_args: dict[str, list[str]] | None = None, timeout: float = 60.0,
           log_dir: Path | None = None, instances: dict[str, tuple[str, ...]] | None = None) -> tuple[Stack, Bus]:
    """Start ``names`` (the router first if listed) and wait until all are live.

    ``instances`` names the copies of a service to start (``{"sim": ("r0", "r1")}``: two robots);
    a service it does not list runs once, as the default stack's instance.

    Returns the stack and a Bus joined to it; the caller stops both. Raises :class:`StackFailed`
    naming the services that failed, after stopping what was started.
    """
    unknown = [n for n in names if n not in SERVICES]
    if unknown:
        raise ValueError(f"unknown service(s) {unknown}; known: {list(SERVICES)}")
    router = f"tcp/{host}:{port}"
    extra_args, instances = extra_args or {}, instances or {}
    copies = {n: tuple(instances.get(n) or (SERVICES[n].instance,)) for n in names}
    if ROUTER in names and len(copies[ROUTER]) != 1:
        raise ValueError("the stack has one router")
    width = max(len(_label(n, i)) for n, c in copies.items() for i in c)
    stack = Stack(log_dir)
    bus = None
    try:
        if ROUTER in names:
            stack.start(ROUTER, _command(ROUTER, run_id, router, host, extra_args.get(ROUTER, [])), width)
        bus = Bus(BusConfig(mode="peer", connect=(router,), listen=(f"tcp/{host}:0",)), run_id)
        for name in names:
            for instance in copies[name] if name != ROUTER else ():
                stack.start(name, _command(name, run_id, router, host, extra_args.get(name, []), instance), width,
                            instance)
        expected = {(n, i) for n in names for i in copies[n]}
        missing = _wait_live(bus, stack, expected, timeout)
        if missing or stack.exited():
            _report_failure(stack, missing, timeout)
            failed = sorted({c.label for c in stack.exited()} | {_label(role, i) for role, i in missing})
            raise StackFailed(f"service(s) failed to start: {', '.join(failed)}")
        return stack, bus
    except BaseException:
        if bus is not None:
            bus.close()
        stack.stop()
        raise


def _report_failure(stack: Stack, missing: set[tuple[str, str]], timeout: float) -> None:
    for child in stack.children:
        code = child.process.poll()
        if code is not None:
            print(f"\nFAILED: {child.label} exited with code {code}. Last log lines:", file=sys.stderr)
        elif (child.name, child.instance) in missing:
            print(f"\nFAILED: {child.label} is running but not live after {timeout:.0f} s. Last log lines:",
                  file=sys.stderr)
        else:
            continue
        for line in child.tail:
            print(f"    {line}", file=sys.stderr)


def up(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="skillshot up", description="Start the skillshot stack locally.")
    parser.add_argument("--run-id", default="default", help="run id namespacing every key")
    parser.add_argument("--services", default=",".join(SERVICES),
                        help=f"comma-separated services to start (default: all: {','.join(SERVICES)})")
    parser.add_argument("--host", default="127.0.0.1", help="address the router and services listen on")
    parser.add_argument("--port", type=int, default=DEFAULT_ROUTER_PORT, help="router port")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for all services to be live")
    parser.add_argument("--check", action="store_true", help="exit 0 once every service is live (health check)")
    parser.add_argument("--robots", type=int, default=1,
                        help="robots: a sim and a shooter each, instances r0, r1, ... (the other services are shared)")
    args = parser.parse_args(argv)
    if args.robots < 1:
        parser.error(f"--robots must be >= 1, got {args.robots}")

    names = [n.strip() for n in args.services.split(",") if n.strip()]
    unknown = [n for n in names if n not in SERVICES]
    if unknown:
        parser.error(f"unknown service(s) {unknown}; known: {list(SERVICES)}")
    with StopSignal() as stop:
        return _run_stack(args, names, stop)


def _run_stack(args: argparse.Namespace, names: list[str], stop: StopSignal) -> int:
    """Launch ``names``, report them live, and keep them up until ``stop`` or (``--check``) at once."""
    started = time.monotonic()
    try:
        stack, bus = launch(names, args.run_id, args.host, args.port, extra_args=model_server_args(args.robots),
                            timeout=args.timeout, instances=robot_instances(args.robots))
    except StackFailed:
        return 1
    try:
        elapsed = time.monotonic() - started
        members = sorted((child.name, child.instance) for child in stack.children)
        print(f"\nskillshot up: all {len(members)} services live on run {args.run_id!r} in {elapsed:.2f} s "
              f"(router tcp/{args.host}:{args.port})")
        _print_table(bus, members)
        if args.check:
            return 0
        print("Ctrl-C stops the stack.")
        reported: set[str] = set()
        while not stop.wait(0.5):
            for child in stack.exited():
                if child.label not in reported:
                    reported.add(child.label)
                    print(f"\nWARNING: {child.label} exited with code {child.process.returncode}", file=sys.stderr)
        return 0
    finally:
        bus.close()
        stack.stop()
        print("skillshot up: stack stopped")


def _print_table(bus: Bus, members: list[tuple[str, str]]) -> None:
    print(f"{'service':<12} {'instance':<10} {'pid':>8} {'uptime_s':>9}  version")
    for role, instance in members:
        try:
            info = bus.client(info_key(bus, role, instance), Reply, role, timeout=2.0).call(Command(name="info")).data
            print(f"{role:<12} {instance:<10} {info.get('pid', '?'):>8} {info.get('uptime_s', 0):>9.2f}  "
                  f"{info.get('version', '?')}")
        except Exception as exc:  # status must list what it can, even if one service misbehaves
            print(f"{role:<12} {instance:<10} {'-':>8} {'-':>9}  info failed: {exc}")


def _member(text: str) -> tuple[str, ...]:
    """``"role/instance"`` as the ``(role, instance)`` pair :meth:`Bus.alive` lists."""
    return tuple(text.split("/", 1))


def _until_missing(bus: Bus, required: list[str], timeout: float, seconds: float) -> int:
    """Wait for one of ``required`` to drop its liveliness token (a death, however short the outage: a
    service restarted before a poll would notice still drops its token)."""
    wanted = {_member(member) for member in required}
    live: set[tuple[str, str]] = set()
    gone: list[str] = []
    changed = threading.Condition()

    def on_change(role: str, instance: str, alive: bool) -> None:
        with changed:
            if alive:
                live.add((role, instance))
            elif (role, instance) in wanted:
                live.discard((role, instance))
                gone.append(f"{role}/{instance}")
            changed.notify_all()

    bus.watch_alive(on_change)  # its history reports who is live now, then every change
    with changed:
        if not changed.wait_for(lambda: wanted <= live, timeout):
            missing = sorted("/".join(m) for m in wanted - live)
            print(f"not live on run {bus.keys.run_id!r}: {', '.join(missing)}", flush=True)
            return 0
        print(f"watching: {', '.join(required)}", flush=True)
        if changed.wait_for(lambda: bool(gone), seconds):
            print(f"missing: {gone[0]}", flush=True)
            return 0
    print(f"still live after {seconds:g} s: {', '.join(required)}", flush=True)
    return 1


def status(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="skillshot status", description="List the live services of a run.")
    parser.add_argument("--run-id", default="default", help="run id")
    parser.add_argument("--connect", default=f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}", help="router endpoint")
    parser.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for liveliness replies")
    parser.add_argument("--require", action="append", default=[], metavar="ROLE/INSTANCE",
                        help="exit 1 unless this service is live (repeatable; a container healthcheck)")
    parser.add_argument("--until-missing", type=float, default=None, metavar="SECONDS",
                        help="with --require: print 'watching' once they are all live, then wait up to SECONDS "
                             "for one to go missing (its liveliness token dropped: it died or stopped); exit 0 "
                             "when one did, 1 if they all stayed live")
    args = parser.parse_args(argv)
    if args.until_missing is not None and not args.require:
        parser.error("--until-missing needs --require")
    with Bus(BusConfig(mode="client", connect=(args.connect,)), args.run_id) as bus:
        if args.until_missing is not None:
            return _until_missing(bus, args.require, args.timeout, args.until_missing)
        members = bus.alive(timeout=args.timeout)
        missing = [r for r in args.require if _member(r) not in members]
        if missing:
            print(f"not live on run {args.run_id!r}: {', '.join(missing)}")
            return 1
        if args.require:
            print(f"live: {', '.join(args.require)}")
            return 0
        if not members:
            print(f"no live services on run {args.run_id!r} via {args.connect}")
            return 1
        print(f"{len(members)} live service(s) on run {args.run_id!r}:")
        _print_table(bus, members)
    return 0


