"""Recorder service fed by a real sim process; this test process plays the shooter."""

import time

import numpy as np

from shared.bus import Bus, BusConfig
from shared.dataset import DatasetReader, validate
from shared.messages import Command, EpisodeEvent, Frame, Observation, Reply
from shared.robot import RemoteRobot
from sim.env import Env
from sim.experts.rollout import run_task_demo


def test_recorder_writes_the_episodes_a_shooter_runs(processes, run_id, port, tmp_path):
    router = f"tcp/127.0.0.1:{port}"
    common = ["--run-id", run_id, "--connect", router, "--listen", "tcp/127.0.0.1:0"]
    procs = [processes.start("-m", "services.router", "--run-id", run_id, "--listen", router)]
    procs.append(processes.start("-m", "services.sim", *common, "--instance", "r0", "--resolution", "32"))
    procs.append(processes.start("-m", "services.recorder", *common, "--root", str(tmp_path), "--rerun", "file"))
    for proc in procs:
        processes.wait_for_line(proc, "live on run", timeout=60)
    actions = expert_actions(seed=4, limit=24)
    with Bus(BusConfig(mode="client", connect=(router,)), run_id) as bus:
        events = bus.publisher(bus.keys.events("r0"), lossless=True)
        robot = RemoteRobot(bus, "r0")
        assert robot.wait_available(10)
        time.sleep(0.5)  # let the recorder's subscriptions reach the router

        def emit(episode, event_kind, step=0, **data):
            events.put(EpisodeEvent(robot_id="r0", episode=episode, step=step, kind=event_kind, data=data))

        # episode 0: policy 8 steps, accepted skill segment 8 steps, policy 8 steps
        ep = robot.reset(seed=4).observation.episode
        emit(ep, "episode_start", task="stack the cubes", kind="shooting", round=0, dataset="round-0")
        robot.step(actions[:8], source="policy", value=0.3)
        emit(ep, "skill_start", step=8, segment=0, skill="pick")
        robot.step(actions[8:16], source="pick", segment=0, stage=0)
        emit(ep, "verify", step=16, segment=0, accepted=True)
        robot.step(actions[16:24], source="policy")
        emit(ep, "episode_end", step=24, frames=24, outcome={"success": False, "progress": 0.25})
        # episode 1: discarded
        ep1 = robot.reset(seed=5).observation.episode
        emit(ep1, "episode_start", task="stack the cubes", kind="shooting", dataset="round-0")
        robot.step(actions[:4])
        emit(ep1, "discard", reason="retries exhausted")

        flush = bus.client(bus.keys.service_op("recorder", "0", "flush"), Reply, "recorder", timeout=20)
        assert flush.call(Command(name="flush", args={"timeout_s": 15})).data["flushed"]
        stats = bus.client(bus.keys.service_op("recorder", "0", "stats"), Reply, "recorder").call(
            Command(name="stats")).data
    assert stats["robots"]["r0"]["committed"] == 1 and stats["robots"]["r0"]["discarded"] == 1
    assert stats["dropped"] == {}
    root = tmp_path / run_id / "round-0" / "r0"
    assert validate(root).ok
    reader = DatasetReader(root)
    assert reader.num_episodes == 1
    episode = reader.episodes[0]
    assert episode["kind"] == "shooting" and episode["round"] == 0 and episode["length"] == 24
    data = reader.load_episode(0)
    assert data["control_source"].tolist() == ["policy"] * 8 + ["pick"] * 8 + ["policy"] * 8
    assert data["segment_accepted"].tolist() == [False] * 8 + [True] * 8 + [False] * 8
    np.testing.assert_allclose(data["action"], actions, atol=1e-6)
    assert data["observation.images.front"].shape == (24, 32, 32, 3)
    windows = reader.windows(horizon=16, accepted_repairs_only=True, images=False)
    assert len(windows) == 8
    assert (tmp_path / run_id / "round-0" / "r0.rrd").stat().st_size > 0


def expert_actions(seed, limit):
    env = Env("stack3", cameras=())
    actions = []
    run_task_demo(env, seed, on_frame=lambda obs, action, stage: actions.append(action))
    return np.asarray(actions[:limit], np.float32)


def test_overflow_is_loud_and_marks_the_episode_incomplete(processes, run_id, port, tmp_path):
    router = f"tcp/127.0.0.1:{port}"
    common = ["--run-id", run_id, "--connect", router, "--listen", "tcp/127.0.0.1:0"]
    procs = [processes.start("-m", "services.router", "--run-id", run_id, "--listen", router),
             processes.start("-m", "services.recorder", *common, "--root", str(tmp_path),
                             "--queue-capacity", "16", "--end-timeout-s", "1")]
    for proc in procs:
        processes.wait_for_line(proc, "live on run", timeout=60)
    n = 1500
    rng = np.random.default_rng(0)
    cameras = {c: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8) for c in ("front", "wrist")}
    with Bus(BusConfig(mode="client", connect=(router,)), run_id) as bus:
        events = bus.publisher(bus.keys.events("r0"), lossless=True)
        frames = bus.publisher(bus.keys.frames("r0"), lossless=True, express=False)
        time.sleep(0.5)
        events.put(EpisodeEvent(robot_id="r0", episode=0, step=0, kind="episode_start",
                                data={"task": "stack", "kind": "eval"}))
        for step in range(n):  # a burst far faster than video encoding, into a queue of 16
            obs = Observation(robot_id="r0", step=step, time=step / 10, episode=0, cameras=cameras,
                              state={"proprio": np.zeros(9, np.float32), "objects": np.zeros(21, np.float32)})
            frames.put(Frame(observation=obs, action=np.zeros(7, np.float32), source="policy"))
        events.put(EpisodeEvent(robot_id="r0", episode=0, step=n, kind="episode_end",
                                data={"frames": n, "outcome": {"success": False}}))
        flush = bus.client(bus.keys.service_op("recorder", "0", "flush"), Reply, "recorder", timeout=30)
        assert flush.call(Command(name="flush", args={"timeout_s": 25})).data["flushed"]
        stats = bus.client(bus.keys.service_op("recorder", "0", "stats"), Reply, "recorder").call(
            Command(name="stats")).data
    assert stats["dropped"]["r0"] > 0
    processes.wait_for_line(procs[1], "RECORDER CANNOT KEEP UP", timeout=5)
    episode = DatasetReader(tmp_path / run_id / "default" / "r0").episodes[0]
    assert episode["meta"]["incomplete"] is True
    assert episode["meta"]["missing_frames"] == n - episode["length"] > 0
