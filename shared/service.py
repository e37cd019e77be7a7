"""The runtime every skillshot service shares: config dataclass + CLI, liveliness, `info`,
and a clean shutdown on SIGINT / SIGTERM.

A service is a :class:`Service` subclass with a config dataclass (subclass of
:class:`ServiceConfig`, each field declared with :func:`option` so it has a help text). Its
``__main__.py`` is one line: ``sys.exit(run_service(MyService, MyConfig))``. Settings come,
in increasing priority, from the dataclass defaults, ``SKILLSHOT_<FIELD>`` environment
variables (how compose.yaml configures containers), and command-line flags.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import sys
import threading
import time
import types
import typing
from abc import ABC, abstractmethod
from typing import Any, ClassVar

from shared.bus import Bus, BusConfig, parse_endpoints
from shared.keys import check_segment
from shared.messages import Command, Reply
from shared.signals import StopSignal

VERSION = "0.1.0"
log = logging.getLogger("skillshot.service")


def option(default: Any, help: str, **kwargs: Any) -> Any:  # noqa: A002 - mirrors argparse
    """A config field with its help text (shown by ``--help``)."""
    if isinstance(default, list | dict | set):
        raise TypeError("use a tuple (immutable) for sequence defaults")
    return dataclasses.field(default=default, metadata={"help": help, **kwargs})


@dataclasses.dataclass(frozen=True)
class ServiceConfig:
    """Settings every service has: which run it belongs to and how it joins the bus."""

    # Run id: namespaces every key so parallel runs never cross.
    run_id: str = option("default", "run id; every key of the run lives under skillshot/<run_id>/")
    # Instance name, unique per role within a run (several sims: robot ids).
    instance: str = option("0", "instance name, unique within the role (e.g. the robot id)")
    mode: str = option("peer", "Zenoh mode: peer, client or router")
    connect: tuple[str, ...] = option((), "endpoints to connect to, comma-separated (e.g. tcp/<host>:7447)")
    listen: tuple[str, ...] = option((), "endpoints to listen on, comma-separated (e.g. tcp/0.0.0.0:7447)")
    multicast: bool = option(False, "enable Zenoh multicast scouting (LAN auto-discovery)")
    log_level: str = option("INFO", "logging level: DEBUG, INFO, WARNING, ERROR")

    def __post_init__(self) -> None:
        check_segment(self.run_id, "run id")
        check_segment(self.instance, "instance")
        if self.log_level.upper() not in ("DEBUG", "INFO", "WARNING", "ERROR"):
            raise ValueError(f"log level {self.log_level!r} must be DEBUG, INFO, WARNING or ERROR")
        self.bus_config()  # validates mode and endpoints

    def bus_config(self) -> BusConfig:
        return BusConfig(mode=self.mode, connect=self.connect, listen=self.listen, multicast=self.multicast)


def _field_type(cls: type, f: dataclasses.Field) -> Any:
    hints = typing.get_type_hints(cls)
    return hints[f.name]


def _parser_for(config_cls: type[ServiceConfig], prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=(config_cls.__doc__ or "").strip().split("\n")[0])
    for f in dataclasses.fields(config_cls):
        flag = "--" + f.name.replace("_", "-")
        kind = _field_type(config_cls, f)
        help_ = f.metadata.get("help", "")
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help_)
        elif typing.get_origin(kind) is tuple:
            parser.add_argument(flag, type=str, default=None, help=help_ + " [comma-separated]")
        else:
            base = kind if kind in (int, float, str) else str
            parser.add_argument(flag, type=base, default=None, help=f"{help_} (default: {f.default!r})")
    return parser


def _convert(kind: Any, raw: str, name: str) -> Any:
    if kind is bool:
        lowered = raw.strip().lower()
        if lowered not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
            raise ValueError(f"{name}={raw!r} is not a boolean")
        return lowered in ("1", "true", "yes", "on")
    if typing.get_origin(kind) is tuple:
        return parse_endpoints(raw)
    if kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            raise ValueError(f"{name}={raw!r} is not a valid {kind.__name__}") from None
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        return None if raw.lower() in ("", "none") else raw
    return raw


def parse_config(config_cls: type[ServiceConfig], argv: list[str], prog: str,
                 env: dict[str, str] | None = None) -> ServiceConfig:
    """Defaults < ``SKILLSHOT_<FIELD>`` environment < flags. Invalid values raise ValueError."""
    env = os.environ if env is None else env
    args = vars(_parser_for(config_cls, prog).parse_args(argv))
    values: dict[str, Any] = {}
    for f in dataclasses.fields(config_cls):
        kind = _field_type(config_cls, f)
        env_value = env.get(f"SKILLSHOT_{f.name.upper()}")
        if env_value is not None:
            values[f.name] = _convert(kind, env_value, f"SKILLSHOT_{f.name.upper()}")
        cli_value = args.get(f.name)
        if cli_value is not None:
            values[f.name] = cli_value if kind is bool or not isinstance(cli_value, str) else _convert(
                kind, cli_value, "--" + f.name.replace("_", "-"))
    return config_cls(**values)


class Service(ABC):
    """One skillshot process. Subclasses set ``role``, declare their keys in :meth:`setup`
    and may add fields to :meth:`describe` (model, checkpoint, spec...)."""

    role: ClassVar[str]

    def __init__(self, config: ServiceConfig, bus: Bus):
        self.config = config
        self.bus = bus
        self.started = time.time()

    @abstractmethod
    def setup(self) -> None:
        """Declare this service's servers, publishers and subscribers on ``self.bus``."""

    def describe(self) -> dict[str, Any]:
        """Extra, JSON-like facts for the ``info`` query."""
        return {}

    def info(self) -> dict[str, Any]:
        return {
            "name": self.role,
            "instance": self.config.instance,
            "version": VERSION,
            "pid": os.getpid(),
            "uptime_s": round(time.time() - self.started, 3),
            "config": {k: list(v) if isinstance(v, tuple) else v
                       for k, v in dataclasses.asdict(self.config).items()},
            **self.describe(),
        }

    def close(self) -> None:  # noqa: B027 - optional hook, most services hold nothing to release
        """Release what :meth:`setup` acquired (the bus itself is closed by the runtime)."""


def info_key(bus: Bus, role: str, instance: str) -> str:
    return bus.keys.service_op(role, instance, "info")


PARENT_ENV = "SKILLSHOT_PARENT_PID"
SHUTDOWN_GRACE_S = 10.0  # a service asked to stop is gone by then, even if a handler or thread is stuck


def _exit_if_stuck(grace_s: float) -> None:
    """Arm a watchdog: a shutdown that hangs (a long job on a worker, a blocked session close) must not
    leave the process behind; what matters is already on disk (datasets and checkpoints commit atomically)."""
    def force() -> None:
        log.error("shutdown took longer than %.0f s: exiting now", grace_s)
        logging.shutdown()
        os._exit(1)

    timer = threading.Timer(grace_s, force)
    timer.daemon = True
    timer.start()


def _die_with_parent() -> None:
    """Started by a launcher (which sets SKILLSHOT_PARENT_PID): get SIGTERM if it dies, even by kill -9."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != int(parent):  # the launcher died before we asked
        os.kill(os.getpid(), signal.SIGTERM)


def run_service(service_cls: type[Service], config_cls: type[ServiceConfig],
                argv: list[str] | None = None) -> int:
    """Parse config, join the bus, serve until SIGINT/SIGTERM, close cleanly. Returns an exit code."""
    prog = f"skillshot {service_cls.role}"
    try:
        config = parse_config(config_cls, list(sys.argv[1:] if argv is None else argv), prog)
    except ValueError as exc:
        print(f"{prog}: invalid configuration: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=config.log_level.upper(),
                        format=f"%(asctime)s {service_cls.role}/{config.instance} %(levelname)s %(message)s")
    # The backstop: even a shutdown stuck where no Python runs ends once the watchdog's time is past.
    stop = StopSignal(backstop_s=SHUTDOWN_GRACE_S + 10)
    _die_with_parent()
    try:
        with Bus(config.bus_config(), config.run_id) as bus:
            service = service_cls(config, bus)
            try:
                service.setup()
                bus.serve(info_key(bus, service.role, config.instance),
                          lambda _cmd: Reply(data=service.info()), Command, service.role)
                bus.declare_alive(service.role, config.instance)
                log.info("%s/%s live on run %r (zid %s)", service.role, config.instance, config.run_id, bus.zid)
                stop.wait()
                log.info("shutting down")
                _exit_if_stuck(SHUTDOWN_GRACE_S)
            finally:
                service.close()
    except Exception as exc:
        log.exception("%s failed: %s", service_cls.role, exc)
        return 1
    finally:
        stop.close()
    return 0
