"""Small real datasets: Stack-3 expert demos, and shooting rollouts with labelled repair segments."""

from __future__ import annotations

import pytest

from shared.dataset import DatasetWriter
from sim.env import Env
from sim.experts.rollout import run_task_demo
from sim.features import build_features, frame_from


def _expert_frames(seed: int, limit: int = 40):
    env = Env("stack3", cameras=())
    frames = []
    run_task_demo(env, seed, on_frame=lambda obs, action, stage: frames.append((obs, action, stage)))
    return env, frames[:limit]


@pytest.fixture(scope="session")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    env = Env("stack3", cameras=())
    features = build_features(env.task, (), (96, 96))
    demos = DatasetWriter.create(root / "d0", fps=10, features=features)
    for seed in range(2):
        _, frames = _expert_frames(seed)
        demos.begin_episode(task=env.task.instruction, kind="demo")
        for obs, action, stage in frames:
            demos.add_frame(frame_from(obs, action, stage, "expert"))
        demos.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []})
    demos.close()
    # Shooting rollouts: frames 0-9 policy, 10-19 an accepted "pick_red" repair, 20-29 a rejected one.
    shots = DatasetWriter.create(root / "r0", fps=10, features=features)
    for seed, complete in ((10, True), (11, False)):
        _, frames = _expert_frames(seed, 30)
        shots.begin_episode(task=env.task.instruction, kind="shooting", round=0)
        for t, (obs, action, stage) in enumerate(frames):
            frame = frame_from(obs, action, stage, "policy" if t < 10 else "pick_red")
            frame.update(segment_index=-1 if t < 10 else (0 if t < 20 else 1), segment_accepted=10 <= t < 20)
            shots.add_frame(frame)
        shots.commit_episode(outcome={"success": complete, "failure_events": [{"kind": "dropped", "step": 25}]},
                             judge_verdict={"complete": complete})
    shots.close()
    return {"d0": str(root / "d0"), "r0": str(root / "r0")}

