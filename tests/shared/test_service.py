"""Service runtime: config from defaults < environment < flags, validation, clean shutdown."""

import dataclasses
import signal
import time

import pytest

from services.router.service import RouterConfig
from shared.bus import Bus, BusConfig
from shared.messages import Command, Reply
from shared.service import ServiceConfig, option, parse_config


@dataclasses.dataclass(frozen=True)
class DemoConfig(ServiceConfig):
    """A config with one of each kind of field."""

    rate_hz: float = option(10.0, "control rate")
    robots: int = option(1, "robot count")
    render: bool = option(True, "render cameras")
    cameras: tuple[str, ...] = option(("front", "wrist"), "camera names")

    def __post_init__(self):
        super().__post_init__()
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")


def test_defaults_env_and_flags_in_priority_order():
    env = {"SKILLSHOT_RATE_HZ": "20", "SKILLSHOT_RUN_ID": "fromenv", "SKILLSHOT_RENDER": "false"}
    config = parse_config(DemoConfig, ["--robots", "3", "--cameras", "front", "--run-id", "flag"], "x", env=env)
    assert (config.rate_hz, config.robots, config.render, config.cameras, config.run_id) == (
        20.0, 3, False, ("front",), "flag")
    assert parse_config(DemoConfig, ["--no-render"], "x", env={}).render is False


@pytest.mark.parametrize("argv,env,problem", [
    (["--rate-hz", "-1"], {}, "rate_hz must be positive"),
    ([], {"SKILLSHOT_ROBOTS": "many"}, "SKILLSHOT_ROBOTS='many' is not a valid int"),
    ([], {"SKILLSHOT_RENDER": "maybe"}, "not a boolean"),
    (["--run-id", "bad/id"], {}, "run id"),
    (["--mode", "client"], {}, "needs at least one --connect"),
    (["--mode", "satellite"], {}, "bus mode"),
    (["--connect", "localhost"], {}, "tcp/<host>:<port>"),
])
def test_invalid_config_names_the_problem(argv, env, problem):
    with pytest.raises(ValueError, match=problem):
        parse_config(DemoConfig, argv, "x", env=env)


def test_every_config_field_has_help():
    for cls in (ServiceConfig, DemoConfig, RouterConfig):
        for f in dataclasses.fields(cls):
            assert f.metadata.get("help"), f"{cls.__name__}.{f.name} has no help text"


def test_bad_config_exits_2_with_message(processes):
    proc = processes.start("-m", "services.router", "--mode", "peer")
    assert proc.wait(timeout=30) == 2
    processes.wait_for_line(proc, "must run in mode 'router'", timeout=5)


def test_service_answers_info_and_stops_on_sigterm(processes, run_id, port):
    proc = processes.start("-m", "services.router", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(proc, "live on run")
    with Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)), run_id) as bus:
        info = bus.client(bus.keys.service_op("router", "0", "info"), Reply, "router").call(Command(name="info")).data
        assert info["name"] == "router" and info["config"]["run_id"] == run_id and info["uptime_s"] >= 0
    started = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    assert time.monotonic() - started < 5


def test_a_service_stuck_in_shutdown_still_exits(processes, run_id, port, tmp_path):
    # A service whose close() never returns: the watchdog armed by SIGTERM ends the process anyway.
    script = tmp_path / "stuck.py"
    script.write_text(
        "import sys, threading\n"
        "from services.router.service import RouterConfig, RouterService\n"
        "from shared.service import run_service\n"
        "class Stuck(RouterService):\n"
        "    def close(self):\n"
        "        threading.Event().wait()\n"
        "sys.exit(run_service(Stuck, RouterConfig))\n")
    proc = processes.start(str(script), "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(proc, "live on run")
    started = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 1
    assert time.monotonic() - started < 20
    processes.wait_for_line(proc, "shutdown took longer than", timeout=5)


def test_a_burst_of_stop_signals_still_ends_the_service_cleanly(processes, run_id, port):
    # Signals that land inside the handler of the previous one (a launcher's death and its own SIGTERM
    # together): the handler must not wait for anything the interrupted handler holds.
    proc = processes.start("-m", "services.router", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(proc, "live on run")
    for _ in range(200):
        proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=15) == 0
