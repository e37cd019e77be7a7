"""`skillshot demos` writes expert episodes to a LeRobot-v3 dataset with the sim's features."""

from __future__ import annotations

import numpy as np
import pytest

from sim.demos import main
from sim.env import Env
from sim.features import build_features
from sim.spec import ACTION_DIM, PROPRIO_DIM

dataset = pytest.importorskip("shared.dataset")


def test_features_follow_the_env():
    env = Env("drawer", cameras=("front",), resolution=(32, 40))
    features = build_features(env.task, env.cameras, env.resolution)
    assert features["observation.state"]["shape"] == [PROPRIO_DIM]
    assert features["observation.environment_state"]["shape"] == [env.task.objects_dim]
    assert features["action"]["shape"] == [ACTION_DIM]
    assert features["observation.images.front"] == {"dtype": "video", "shape": [32, 40, 3],
                                                     "names": ["height", "width", "channels"]}
    assert "observation.images.wrist" not in features


def test_task_demos_are_written(tmp_path, capsys):
    out = tmp_path / "demos"
    assert main(["--task", "stack3", "--n", "1", "--out", str(out), "--cameras", "front", "--resolution", "32"]) == 0
    assert "succeeded=1" in capsys.readouterr().out
    reader = dataset.DatasetReader(out)
    assert len(reader.episodes) == 1 and reader.episodes[0]["kind"] == "demo"
    episode = reader.load_episode(0)
    assert episode["task"].startswith("stack the red cube")
    assert episode["observation.images.front"].shape[1:] == (32, 32, 3)
    assert episode["action"].shape[1] == ACTION_DIM and np.isfinite(episode["action"]).all()
    assert list(episode["stage"]) == sorted(episode["stage"])  # a clean demo moves through the stages in order


def test_skill_demos_use_the_stage_description(tmp_path):
    out = tmp_path / "skills"
    assert main(["--task", "drawer", "--n", "1", "--kind", "skill", "--stage", "close_drawer",
                 "--out", str(out), "--cameras", "none", "--seed", "3"]) == 0
    reader = dataset.DatasetReader(out)
    assert reader.episodes[0]["kind"] == "skill-demo"
    assert reader.task_of(0) == "push the drawer closed with the tape inside"
    assert reader.episodes[0]["meta"]["action_noise_m"] == 0.0
    assert reader.episodes[0]["meta"]["hold_steps"] == 24  # SKILL_HOLD_STEPS


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        main(["--task", "stack3", "--out", "/tmp/x", "--stage", "pick_red"])  # --stage needs --kind skill
    with pytest.raises(SystemExit):
        main(["--task", "stack3", "--out", "/tmp/x", "--action-noise", "0.01"])  # disturbs skill demos only
    with pytest.raises(SystemExit):
        main(["--task", "stack3", "--out", "/tmp/x", "--kind", "skill", "--action-noise", "-1"])
    with pytest.raises(SystemExit):
        main(["--task", "stack3", "--out", "/tmp/x", "--kind", "skill", "--hold-steps", "-1"])
    with pytest.raises(SystemExit):
        main(["--task", "stack3", "--out", "/tmp/x", "--workers", "0"])


@pytest.mark.parametrize("kind", ["task", "skill"])
def test_workers_write_the_same_dataset_as_one_process(tmp_path, kind):
    common = ["--task", "drawer", "--kind", kind, "--n", "3", "--cameras", "none", "--seed", "11", "--keep-failures"]
    assert main([*common, "--out", str(tmp_path / "one")]) == 0
    assert main([*common, "--out", str(tmp_path / "two"), "--workers", "2"]) == 0
    one, two = dataset.DatasetReader(tmp_path / "one"), dataset.DatasetReader(tmp_path / "two")
    assert [e["meta"]["seed"] for e in two.episodes] == [e["meta"]["seed"] for e in one.episodes] == [11, 12, 13]
    for index in range(3):
        assert two.task_of(index) == one.task_of(index)
        a, b = one.load_episode(index), two.load_episode(index)
        for key in ("action", "observation.state", "observation.environment_state", "stage"):
            np.testing.assert_array_equal(a[key], b[key])
