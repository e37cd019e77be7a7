"""The trainer reads shared.dataset's real training windows and stats, unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from learning_helpers import quick_train_config, small_config

from services.learning import load_checkpoint, train
from services.learning.features import ACTION, OBJECTS, STATE
from services.learning.train import window_weights
from shared.dataset import DatasetReader, DatasetWriter

SIZE = 96
FEATURES = {
    STATE: {"dtype": "float32", "shape": [9], "names": None},
    OBJECTS: {"dtype": "float32", "shape": [6], "names": None},
    "observation.images.front": {"dtype": "video", "shape": [SIZE, SIZE, 3], "names": None},
    ACTION: {"dtype": "float32", "shape": [7], "names": None},
}


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "demos"
    writer = DatasetWriter.create(root, fps=10, features=FEATURES, robot_type="floating_gripper")
    rng = np.random.default_rng(0)
    for episode, task in enumerate(["stack the cubes", "open the drawer"]):
        writer.begin_episode(task=task, kind="demo")
        for t in range(24):
            writer.add_frame({
                STATE: rng.standard_normal(9).astype(np.float32),
                OBJECTS: rng.standard_normal(6).astype(np.float32),
                "observation.images.front": np.full((SIZE, SIZE, 3), 10 * t + episode, np.uint8),
                ACTION: np.full(7, 0.01 * t, np.float32),
            })
        writer.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []})
    writer.close()
    return root


def test_state_policy_trains_on_reader_windows(dataset_root, tmp_path):
    reader = DatasetReader(dataset_root)
    windows = reader.windows(horizon=16, images=False)
    result = train(windows, quick_train_config(steps=4, batch_size=8), tmp_path, model_config=small_config(),
                   stats=reader.stats, dataset_ids=["demos"])
    policy = load_checkpoint(result.checkpoint_path, kind="policy")
    window = windows[0]
    obs = {"cameras": {}, "state": {"proprio": window[STATE], "objects": window[OBJECTS]},
           "instruction": window["task"]}
    assert policy.sample(obs).shape == (16, 7)
    np.testing.assert_allclose(policy.normalizer.as_numpy()[ACTION]["mean"], reader.stats[ACTION]["mean"], rtol=1e-6)


def test_rgb_policy_trains_on_decoded_camera_windows(dataset_root, tmp_path):
    reader = DatasetReader(dataset_root)
    windows = reader.windows(horizon=16)
    config = small_config(obs_mode="rgb", cameras=("front",), cnn_channels=(8, 8, 8, 8), cnn_keypoints=4)
    result = train(windows, quick_train_config(steps=2, batch_size=4), tmp_path, model_config=config,
                   stats=reader.stats)
    assert np.isfinite(result.losses[-1][1])


def test_merge_shares_and_source_weights_combine(dataset_root, tmp_path):
    merged = DatasetReader.merge([dataset_root, dataset_root], weights=[3.0, 1.0]).windows(horizon=16, images=False)
    sources = np.array([source for source, _, _ in merged.window_index()])
    weights = window_weights(merged, quick_train_config())
    assert weights[sources == 0].sum() / weights.sum() == pytest.approx(0.75)
    sirius = window_weights(merged, quick_train_config(source_weights=((1, 3.0),)))
    assert sirius[sources == 0].sum() / sirius.sum() == pytest.approx(0.5)
    # State windows are copied into memory once, which also lets the run fingerprint its data.
    result = train(merged, quick_train_config(steps=2, batch_size=8), tmp_path, model_config=small_config(),
                   stats=DatasetReader(dataset_root).stats)
    assert load_checkpoint(result.checkpoint_path).checkpoint_meta["dataset"]["hash"] is not None
