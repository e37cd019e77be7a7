"""`skillshot up` / `skillshot status` as a user runs them."""

import re
import signal
import socket
import subprocess
import sys
import time

from shared.services import MODEL_SERVERS, SERVICES, model_server_args


def skillshot(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "shared.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_up_check_brings_every_service_live_and_stops(run_id, port):
    result = skillshot("up", "--check", "--run-id", run_id, "--port", str(port))
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"all {len(SERVICES)} services live" in result.stdout
    for name in SERVICES:
        assert f"\n{name} " in result.stdout
    assert "stack stopped" in result.stdout


def test_up_starts_a_sim_and_a_shooter_per_robot(run_id, port):
    result = skillshot("up", "--check", "--run-id", run_id, "--port", str(port), "--services", "router,sim,shooter",
                       "--robots", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "all 5 services live" in result.stdout
    for name in ("sim", "shooter"):
        for robot in ("r0", "r1"):
            assert re.search(rf"\n{name} +{robot} ", result.stdout), result.stdout
    refused = skillshot("up", "--check", "--run-id", run_id, "--robots", "0")
    assert refused.returncode == 2 and "--robots must be >= 1" in refused.stderr


def test_several_robots_get_model_servers_with_one_fixed_size_batch_slot_per_robot():
    from services.policy.service import PolicyConfig
    from services.skills.service import SkillsConfig
    from services.value.service import ValueConfig
    from shared.service import parse_config

    assert model_server_args(1) == {}
    args = model_server_args(3)
    assert set(args) == set(MODEL_SERVERS)
    for name, config_cls in (("policy", PolicyConfig), ("skills", SkillsConfig), ("value", ValueConfig)):
        config = parse_config(config_cls, args[name], name)
        assert config.max_batch == 3 and config.fixed_batch


def test_a_flag_the_caller_sets_replaces_the_default_stacks():
    from shared.launcher import merged_args

    assert merged_args(("--task", "stack3"), ["--task", "drawer", "--max-batch", "2"]) == \
        ["--task", "drawer", "--max-batch", "2"]
    assert merged_args(("--task", "stack3", "--audit"), ["--no-audit"]) == ["--task", "stack3", "--audit", "--no-audit"]
    assert merged_args(("--audit", "--task", "stack3"), ["--audit"]) == ["--task", "stack3", "--audit"]
    assert merged_args(("--task", "stack3"), []) == ["--task", "stack3"]


def test_up_names_a_service_that_fails_to_start(run_id, port):
    # The router's port is taken: it exits, and `up` must say so and exit non-zero.
    with socket.socket() as squatter:
        squatter.bind(("127.0.0.1", port))
        squatter.listen()
        result = skillshot("up", "--check", "--run-id", run_id, "--port", str(port), "--timeout", "20")
    assert result.returncode == 1
    assert "FAILED: router exited with code" in result.stderr


def test_unknown_service_is_refused(run_id):
    result = skillshot("up", "--services", "router,teleporter", "--run-id", run_id)
    assert result.returncode == 2 and "teleporter" in result.stderr


def test_status_lists_live_services_of_a_running_stack(processes, run_id, port):
    up = processes.start("-m", "shared.cli", "up", "--run-id", run_id, "--port", str(port),
                         "--services", "router,sim,recorder")
    processes.wait_for_line(up, "Ctrl-C stops the stack", timeout=60)
    result = skillshot("status", "--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "router" in result.stdout
    assert skillshot("status", "--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}",
                     "--require", "router/0").returncode == 0
    missing = skillshot("status", "--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}",
                        "--require", "router/0", "--require", "teleporter/0")
    assert missing.returncode == 1 and "teleporter/0" in missing.stdout
    up.send_signal(signal.SIGINT)
    assert up.wait(timeout=20) == 0
    time.sleep(0.2)
    result = skillshot("status", "--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}", "--timeout", "0.5")
    assert result.returncode == 1


def test_services_stop_when_the_launcher_is_killed(processes, run_id, port):
    up = processes.start("-m", "shared.cli", "up", "--run-id", run_id, "--port", str(port), "--services",
                         "router,sim")
    processes.wait_for_line(up, "Ctrl-C stops the stack", timeout=60)
    up.kill()  # SIGKILL: the launcher cannot clean up; its children must notice and stop by themselves
    up.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        # "--": the pattern starts with a dash; without it pgrep fails (rc 2) and finds nothing
        found = subprocess.run(["pgrep", "-f", "--", f"--run-id {run_id}"], capture_output=True, text=True)
        assert found.returncode in (0, 1), f"pgrep failed: {found.stderr}"
        leftovers = found.stdout
        if not leftovers.strip():
            break
        time.sleep(0.2)
    assert not leftovers.strip(), f"services outlived their launcher: {leftovers}"


def test_status_until_missing_sees_a_killed_service_however_fast_it_returns(processes, run_id, port):
    up = processes.start("-m", "shared.cli", "up", "--run-id", run_id, "--port", str(port),
                         "--services", "router,recorder")
    processes.wait_for_line(up, "Ctrl-C stops the stack", timeout=60)
    connect = ("--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}", "--require", "recorder/0")
    stays = skillshot("status", *connect, "--until-missing", "1")
    assert stays.returncode == 1 and "still live after 1 s" in stays.stdout
    watcher = processes.start("-m", "shared.cli", "status", *connect, "--until-missing", "30")
    processes.wait_for_line(watcher, "watching: recorder/0", timeout=30)
    found = subprocess.run(["pgrep", "-f", "--", f"services.recorder --run-id {run_id}"], capture_output=True,
                           text=True)
    (pid,) = found.stdout.split()
    subprocess.run(["kill", "-9", pid], check=True)
    assert watcher.wait(timeout=30) == 0
    assert "missing: recorder/0" in processes.text(watcher)
    assert skillshot("status", "--until-missing", "1", "--run-id", run_id).returncode == 2  # needs --require


def test_the_default_stacks_environment_gives_way_to_the_callers(tmp_path, monkeypatch):
    """`skillshot up` starts the chunk servers at the sampling temperature a default run connects at, unless
    the launching environment sets its own (as compose.yaml's `${SKILLSHOT_NOISE_SCALE:-0.3}`)."""
    from shared.launcher import Stack

    show = [sys.executable, "-c", "import os; print('scale', os.environ.get('SKILLSHOT_NOISE_SCALE'))"]

    def started_with(name: str) -> str:
        child = Stack(log_dir=tmp_path).start(name, show, width=8)
        child.process.wait(timeout=30)
        log = tmp_path / f"{name}.log"
        deadline = time.monotonic() + 10
        while "scale" not in (log.read_text() if log.exists() else "") and time.monotonic() < deadline:
            time.sleep(0.05)
        return log.read_text().split("scale", 1)[1].split()[0]

    monkeypatch.delenv("SKILLSHOT_NOISE_SCALE", raising=False)
    assert started_with("policy") == dict(SERVICES["policy"].env)["SKILLSHOT_NOISE_SCALE"] == "0.3"
    assert started_with("value") == "None"
    monkeypatch.setenv("SKILLSHOT_NOISE_SCALE", "1")
    assert started_with("skills") == "1"
