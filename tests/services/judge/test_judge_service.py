"""The judge service as a real process, beside a real sim process, through a router; a test Bus asks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from fake_model_apis import FakeModelAPI
from judge_helpers import stack3_request

from services.judge.client import JudgeClient
from shared.bus import Bus, BusConfig
from shared.errors import RemoteError
from shared.messages import Command, Reply
from shared.robot import RemoteRobot
from sim.env import Env
from sim.experts.rollout import run_task_demo


def start(processes, role: str, run_id: str, port: int, *extra: str, env: dict[str, str] | None = None):
    proc = processes.start("-m", f"services.{role}", "--run-id", run_id, "--connect", f"tcp/127.0.0.1:{port}",
                           *extra, env=env or {})
    processes.wait_for_line(proc, "live on run", timeout=60)
    return proc


@pytest.fixture
def router(processes, run_id, port):
    proc = processes.start("-m", "services.router", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}")
    processes.wait_for_line(proc, "live on run", timeout=30)
    return proc


@pytest.fixture
def bus(router, run_id, port):
    with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",)), run_id) as b:
        yield b


def expert_actions(seed: int) -> np.ndarray:
    env = Env("stack3", cameras=())
    actions: list[np.ndarray] = []
    assert run_task_demo(env, seed, on_frame=lambda obs, action, stage: actions.append(action))["success"]
    env.close()
    return np.asarray(actions, np.float32)


def test_sim_truth_judge_answers_from_the_running_sim(processes, run_id, port, bus):
    start(processes, "sim", run_id, port, "--instance", "r0", "--task", "stack3", "--cameras", "",
          "--no-publish-frames")
    judge_proc = start(processes, "judge", run_id, port, "--backend", "sim-truth")
    robot = RemoteRobot(bus, "r0")
    judge = JudgeClient(bus, timeout=20.0)
    assert robot.wait_available(10) and judge.wait_available(10)

    robot.reset(seed=4)
    select = judge.ask(stack3_request("select", cameras={}))
    assert (select.answer, select.stage, select.skill, select.backend) == (True, 0, "pick", "sim-truth")
    assert not judge.ask(stack3_request("complete", cameras={})).answer
    assert not judge.ask(stack3_request("verify", stage=0, skill="pick", cameras={})).answer

    actions = expert_actions(seed=4)  # the same expert, replayed on the remote sim: it finishes the task
    for begin in range(0, len(actions), 16):
        robot.step(actions[begin:begin + 16], source="expert")
    assert robot.state()["success"]
    assert judge.ask(stack3_request("complete", cameras={})).answer
    assert judge.ask(stack3_request("verify", stage=3, skill="place", cameras={})).answer
    select = judge.ask(stack3_request("select", cameras={}))
    assert (select.answer, select.stage, select.skill) == (False, None, None)

    info = bus.client(bus.keys.service_op("judge", "0", "info"), Reply, "judge").call(Command(name="info")).data
    assert info["backend"] == "sim-truth" and info["config"]["backend"] == "sim-truth"
    with pytest.raises(RemoteError) as bad:  # a malformed request: a typed error, the service keeps serving
        judge.ask(stack3_request("verify", cameras={}))
    assert bad.value.kind == "JudgeRequestError"
    assert judge.ask(stack3_request("complete", cameras={})).answer
    assert "select robot=r0 -> answer=True stage=0 skill=pick" in processes.text(judge_proc)


def test_a_missing_sim_is_a_clear_remote_error_within_the_sim_timeout(processes, run_id, port, bus):
    start(processes, "judge", run_id, port, "--backend", "sim-truth", "--sim-timeout-s", "2")
    judge = JudgeClient(bus, timeout=20.0)
    assert judge.wait_available(10)
    started = time.monotonic()
    with pytest.raises(RemoteError) as missing:
        judge.ask(stack3_request("select", robot_id="r9", cameras={}))
    assert time.monotonic() - started < 5.0
    assert missing.value.kind == "SimStateUnavailable"
    assert "robot 'r9'" in missing.value.remote_message and "robot/r9/sim/state" in missing.value.remote_message


def test_openai_backend_configured_from_flags_and_environment(processes, run_id, port, bus):
    api = FakeModelAPI("openai")
    try:
        api.script(api.answer({"needs_repair": True, "stage": 1, "skill": "place", "reason": "red is held"}))
        key = "sk-service-secret-42"
        proc = start(processes, "judge", run_id, port, "--backend", "openai", "--model", "served-model",
                     "--base-url", api.url + "/v1", "--api-key-env", "MY_JUDGE_KEY", "--retries", "0",
                     env={"MY_JUDGE_KEY": key, "SKILLSHOT_TIMEOUT_S": "3", "SKILLSHOT_LOG_LEVEL": "DEBUG"})
        judge = JudgeClient(bus, timeout=20.0)
        assert judge.wait_available(10)
        verdict = judge.ask(stack3_request("select"))
        assert (verdict.answer, verdict.stage, verdict.skill, verdict.backend) == (True, 1, "place", "openai")
        assert api.requests[0].headers["authorization"] == f"Bearer {key}"
        assert api.requests[0].body["model"] == "served-model"
        verdict = judge.ask(stack3_request("complete"))  # the script is spent: HTTP 500, then a safe verdict
        assert verdict.safe_default and not verdict.answer
        info = bus.client(bus.keys.service_op("judge", "0", "info"), Reply, "judge").call(Command(name="info")).data
        assert info["model"] == "served-model" and key not in str(info)
        assert key not in processes.text(proc)
    finally:
        api.close()
