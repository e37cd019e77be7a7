"""The sim service driven over the bus by this test process (another process than the sim)."""

import time

import numpy as np
import pytest

from shared.errors import RemoteError
from shared.messages import ActionChunk, EpisodeEvent, Frame, Observation
from shared.robot import RemoteRobot
from sim.env import Env
from sim.experts.rollout import run_task_demo


def start_sim(processes, run_id, port, *extra):
    return processes.service("services.sim", run_id, port, "--instance", "r0", "--task", "stack3", *extra)


@pytest.fixture
def robot(processes, run_id, port, bus):
    start_sim(processes, run_id, port, "--cameras", "")
    remote = RemoteRobot(bus, "r0", timeout=10.0)
    assert remote.wait_available(10.0)
    return remote


def expert_actions(seed: int, limit: int = 80) -> np.ndarray:
    env = Env("stack3", cameras=())
    actions = []
    run_task_demo(env, seed, on_frame=lambda obs, action, stage: actions.append(action))
    return np.asarray(actions[:limit], np.float32)


def test_lockstep_rollout_matches_the_in_process_env(robot):
    actions = expert_actions(seed=5)
    local = Env("stack3", cameras=())
    local.reset(seed=5)
    for a in actions:
        local_obs, *_ = local.step(a)
    first = robot.reset(seed=5)
    assert first.observation.step == 0 and first.observation.cameras == {}
    assert first.observation.seed == 5 and robot.state()["seed"] == 5  # model servers seed its noise by it
    last = None
    for start in range(0, len(actions), 8):
        last = robot.step(actions[start:start + 8], source="expert")
    assert last.observation.step == len(actions)
    np.testing.assert_array_equal(last.observation.state["proprio"], local_obs["state"]["proprio"])
    np.testing.assert_array_equal(last.observation.state["objects"], local_obs["state"]["objects"])
    state = robot.state()
    assert state["stage_predicates"] == local.privileged_state()["stage_predicates"]


@pytest.mark.parametrize("mutate,problem", [
    (lambda a: a.__setitem__((3, 0), 5.0), r"actions\[3\]"),
    (lambda a: a.__setitem__((0, 6), -0.5), r"actions\[0\]"),
])
def test_bad_action_rejected_with_clear_error_and_state_untouched(robot, mutate, problem):
    robot.reset(seed=1)
    good = expert_actions(1, 1)
    robot.step(good)
    before = robot.snapshot()
    bad = np.repeat(good, 8, axis=0)
    mutate(bad)
    with pytest.raises(RemoteError, match=problem) as err:
        robot.step(bad)
    assert err.value.kind == "WireError"
    after = robot.snapshot()
    np.testing.assert_array_equal(before.data["env"]["physics"]["qpos"], after.data["env"]["physics"]["qpos"])
    assert robot.state()["step"] == before.data["env"]["step_count"]


def test_wrong_shape_and_step_before_reset(robot):
    with pytest.raises(RemoteError, match="has not been reset"):
        robot.step(np.zeros((1, 7), np.float32))
    robot.reset(seed=0)
    with pytest.raises(RemoteError, match="shape"):
        robot.step(np.zeros((2, 5), np.float32))


def test_snapshot_restore_replays_identically(robot):
    actions = expert_actions(seed=2, limit=40)
    robot.reset(seed=2)
    robot.step(actions[:16])
    snap = robot.snapshot()
    first = robot.step(actions[16:])
    robot.reset(seed=9)
    robot.restore(snap)
    again = robot.step(actions[16:])
    np.testing.assert_array_equal(first.observation.state["objects"], again.observation.state["objects"])
    assert first.observation.step == again.observation.step == 40
    assert (first.observation.episode, first.observation.seed) == (again.observation.episode, again.observation.seed)
    assert again.observation.seed == 2


def test_frames_published_for_every_executed_action(robot, bus):
    frames = bus.subscribe(bus.keys.frames("r0"), Frame, mode="queue", capacity=100)
    time.sleep(0.3)
    actions = expert_actions(seed=3, limit=12)
    robot.reset(seed=3)
    robot.step(actions, source="pick")
    got = [frames.recv(timeout=5.0) for _ in range(12)]
    assert [f.observation.step for f in got] == list(range(12))
    assert {f.source for f in got} == {"pick"}
    np.testing.assert_array_equal(np.stack([f.action for f in got]), actions)


def test_cameras_render_over_the_bus(processes, run_id, port, bus):
    start_sim(processes, run_id, port, "--resolution", "32")
    remote = RemoteRobot(bus, "r0")
    assert remote.wait_available(10.0)
    obs = remote.reset(seed=0).observation
    assert set(obs.cameras) == {"front", "wrist"}
    assert obs.cameras["front"].shape == (32, 32, 3) and obs.cameras["front"].std() > 0
    info = remote.describe()
    assert info["task"] == "stack3" and info["action_dim"] == 7 and info["state_dims"]["proprio"] > 0


def test_realtime_mode_holds_when_actions_stop(processes, run_id, port, bus):
    start_sim(processes, run_id, port, "--cameras", "", "--sim-mode", "realtime", "--hold-after-s", "0.3")
    events = bus.subscribe(bus.keys.events("r0"), EpisodeEvent, mode="queue")
    observations = bus.subscribe(bus.keys.obs("r0"), Observation, mode="latest")
    remote = RemoteRobot(bus, "r0")
    assert remote.wait_available(10.0)
    chunk = ActionChunk(actions=expert_actions(0, 8), source="policy")
    actions = bus.publisher(bus.keys.action("r0"), lossless=True)
    remote.reset(seed=0)
    actions.put(chunk)
    hold = events.recv(timeout=5.0)
    assert hold.kind == "hold"
    step_at_hold = observations.recv(timeout=2.0).step
    assert step_at_hold >= 8
    time.sleep(0.3)
    assert observations.recv(timeout=2.0).step > step_at_hold  # the clock keeps ticking while holding
