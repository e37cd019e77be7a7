"""Flow policy: it learns, it is deterministic in its noise, it checks its inputs, the rgb path runs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learning_helpers import HORIZON, TASKS, make_windows, observation_of, quick_train_config, small_config

from services.learning import FlowPolicy, SkillModel, SpecMismatch, train
from services.learning.train import stats_from_windows


def _policy(config=None, windows=None) -> FlowPolicy:
    torch.manual_seed(0)
    policy = FlowPolicy(config or small_config())
    policy.set_stats(stats_from_windows(windows or make_windows(64)))
    return policy.eval()


def test_overfits_tiny_dataset(tmp_path):
    windows = make_windows(128, seed=0)
    result = train(windows, quick_train_config(steps=800, batch_size=128, lr=3e-3, log_every=20), tmp_path,
                   model_config=small_config())
    first, last = result.losses[0][1], result.losses[-1][1]
    assert first / last >= 10, result.losses
    # The chunk it samples for a training observation is close to the expert's.
    errors = [np.abs(result.model.sample(observation_of(windows, i)) - windows[i]["action"]).mean() for i in range(8)]
    assert np.mean(errors) < 0.05


def test_same_noise_same_chunk_and_noise_matters():
    policy = _policy()
    obs = observation_of(make_windows(4, seed=1), 0)
    noise = np.random.default_rng(3).standard_normal((HORIZON, 7)).astype(np.float32)
    first, second = policy.sample(obs, noise), policy.sample(obs, noise.copy())
    assert first.dtype == np.float32 and first.shape == (HORIZON, 7)
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first, policy.sample(obs, -noise))


def test_noise_none_is_seeded_from_config():
    obs = observation_of(make_windows(4, seed=1), 0)
    a, b = _policy(), _policy()
    np.testing.assert_array_equal(a.sample(obs), b.sample(obs))
    other = _policy(small_config(noise_seed=7))
    assert not np.array_equal(_policy().sample(obs), other.sample(obs))


def test_batched_sample_matches_single():
    windows = make_windows(5, seed=2)
    policy = _policy()
    noise = np.random.default_rng(0).standard_normal((3, HORIZON, 7)).astype(np.float32)
    observations = [observation_of(windows, i) for i in range(3)]
    batched = policy.sample_batch(observations, noise)
    single = np.stack([policy.sample(obs, noise[i]) for i, obs in enumerate(observations)])
    np.testing.assert_allclose(batched, single, atol=1e-5)


def test_training_is_deterministic_given_seed(tmp_path):
    windows = make_windows(32, seed=0)
    runs = [train(windows, quick_train_config(steps=15), tmp_path / str(i), model_config=small_config()) for i in range(2)]
    for (name, a), (_, b) in zip(runs[0].model.state_dict().items(), runs[1].model.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    assert runs[0].losses == runs[1].losses
    other = train(windows, quick_train_config(steps=15, seed=1), tmp_path / "other", model_config=small_config())
    assert other.losses != runs[0].losses


def test_observation_not_matching_spec_is_refused():
    policy = _policy()
    obs = observation_of(make_windows(2), 0)
    bad = {**obs, "state": {**obs["state"], "proprio": np.zeros(5, np.float32)}}
    with pytest.raises(SpecMismatch, match="state.proprio"):
        policy.sample(bad)
    nan = {**obs, "state": {**obs["state"], "proprio": np.full(9, np.nan, np.float32)}}
    with pytest.raises(SpecMismatch, match="NaN"):
        policy.sample(nan)
    with pytest.raises(SpecMismatch, match="instruction"):
        policy.sample({k: v for k, v in obs.items() if k != "instruction"})
    with pytest.raises(ValueError, match="noise"):
        policy.sample(obs, np.zeros((3, 7), np.float32))


@pytest.mark.parametrize("obs_mode", ["rgb", "rgb+state"])
def test_rgb_configs_run_on_96px_images(obs_mode, tmp_path):
    windows = make_windows(8, images=True)
    config = small_config(obs_mode=obs_mode, cnn_channels=(8, 16, 16, 32), cnn_keypoints=8)
    result = train(windows, quick_train_config(steps=2, batch_size=4), tmp_path, model_config=config)
    obs = observation_of(windows, 0)
    if obs_mode == "rgb":
        del obs["state"]["objects"]  # the rgb config must not need privileged object state
    chunk = result.model.sample(obs)
    assert chunk.shape == (HORIZON, 7) and np.isfinite(chunk).all()
    assert result.model.spec.cameras == {"front": (96, 96, 3), "wrist": (96, 96, 3)}
    with pytest.raises(SpecMismatch, match="cameras.wrist"):
        result.model.sample({**obs, "cameras": {"front": obs["cameras"]["front"]}})


def test_skill_library_binds_descriptions():
    skills = {"pick": TASKS[0], "open": TASKS[1]}
    library = SkillModel(small_config(), skills=skills)
    library.set_stats(stats_from_windows(make_windows(16)))
    library.eval()
    obs = observation_of(make_windows(2), 0)
    noise = np.zeros((HORIZON, 7), np.float32)
    bound = library.for_skill("open").sample({**obs, "instruction": "ignored"}, noise)
    np.testing.assert_array_equal(bound, library.sample({**obs, "instruction": TASKS[1]}, noise))
    assert library.for_skill("open").spec == library.spec
    with pytest.raises(KeyError, match="unknown skill"):
        library.for_skill("sweep")


def test_sampled_actions_stay_inside_the_demonstrated_range():
    windows = make_windows(64)
    policy = _policy(windows=windows)
    wild = np.full((HORIZON, 7), 50.0, np.float32)  # far outside anything the flow was trained from
    chunk = policy.sample(observation_of(windows, 0), wild)
    low, high = windows.arrays["action"].reshape(-1, 7).min(0), windows.arrays["action"].reshape(-1, 7).max(0)
    assert np.all(chunk >= low - 1e-6) and np.all(chunk <= high + 1e-6)
    unclipped = _policy(small_config(clip_actions=False), windows).sample(observation_of(windows, 0), wild)
    assert np.any(unclipped > high + 1e-3)
