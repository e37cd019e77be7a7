"""Observation and action representations: gripper-relative object positions, yaw features, relative action
chunks, state-noise augmentation and which padded chunk steps are trained on."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch

from services.learning import load_checkpoint, train
from services.learning.config import ModelConfig, relative_position_indices
from services.learning.encoders import derived_state_features
from services.learning.features import ACTION, STATE, ArrayWindows, to_absolute, to_relative
from services.learning.policy import FlowPolicy, SkillModel
from services.learning.train import stats_from_windows
from tests.services.learning.learning_helpers import (
    make_windows,
    observation_of,
    quick_train_config,
    small_config,
)


def test_relative_position_indices_find_xyz_runs():
    names = ("red_x", "red_y", "red_z", "red_qw", "opening", "handle_x", "handle_y", "handle_z", "tape_x", "tape_q")
    assert relative_position_indices(names) == (0, 5)
    assert relative_position_indices(("a_x", "b_y", "a_z")) == ()


def test_relative_positions_must_fit_the_object_state():
    with pytest.raises(ValueError, match="relative_positions"):
        ModelConfig(objects_dim=6, relative_positions=(4,))
    with pytest.raises(ValueError, match="relative_positions"):
        ModelConfig(obs_mode="rgb", objects_dim=6, relative_positions=(0,))


def test_derived_features_are_object_minus_tcp_and_wrap_free_yaw():
    config = ModelConfig(objects_dim=6, relative_positions=(0, 3), yaw_features=True, relative_scale=0.1)
    proprio = torch.zeros(2, 9)
    proprio[:, :3] = torch.tensor([0.1, -0.1, 0.2])
    proprio[0, 5], proprio[1, 5] = np.pi - 1e-4, -np.pi + 1e-4  # the same yaw, either side of the wrap
    objects = torch.tensor([[0.2, -0.1, 0.0, 0.1, 0.1, 0.2]] * 2)
    features = derived_state_features(config, proprio, objects)
    assert features.shape == (2, config.derived_state_dim) == (2, 10)
    np.testing.assert_allclose(features[0, :6], [1.0, 0.0, -2.0, 0.0, 2.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(features[0, 6:], features[1, 6:], atol=1e-3)  # continuous across +-pi


def test_relative_and_absolute_chunks_round_trip_across_the_yaw_wrap():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (3, 16, 7)).astype(np.float32)
    actions[..., 5] = 3.1
    proprio = rng.uniform(-0.3, 0.3, (3, 9)).astype(np.float32)
    proprio[:, 5] = -3.1  # 0.08 rad away from the actions' yaw, the long way round in raw numbers
    relative = to_relative(actions, proprio)
    assert np.abs(relative[..., 5]).max() < 0.1
    np.testing.assert_allclose(relative[..., :3], actions[..., :3] - proprio[:, None, :3], atol=1e-6)
    np.testing.assert_allclose(to_absolute(relative, proprio), actions, atol=1e-5)


def test_relative_action_policy_learns_and_returns_absolute_actions(tmp_path):
    windows = make_windows(256, seed=3)
    config = small_config(relative_actions=True, relative_positions=(0, 3), yaw_features=True)
    result = train(windows, quick_train_config(steps=400, batch_size=64), tmp_path, model_config=config)
    losses = [loss for _, loss in result.losses]
    assert losses[-1] < losses[0] / 3
    policy = result.model
    errors = [np.abs(policy.sample(observation_of(windows, i))[:, :3] - windows.arrays[ACTION][i, :, :3]).mean()
              for i in range(16)]
    # returned as absolute targets that move toward the expert's, not as TCP-relative numbers or a held TCP
    held = np.abs(windows.arrays[ACTION][:16, :, :3] - windows.arrays[STATE][:16, None, :3]).mean()
    assert np.mean(errors) < 0.75 * held
    loaded = load_checkpoint(result.checkpoint_path, kind="policy")
    obs, noise = observation_of(windows, 0), np.zeros((16, 7), np.float32)
    np.testing.assert_array_equal(loaded.sample(obs, noise), policy.sample(obs, noise))


def test_state_noise_changes_training_but_not_sampling(tmp_path):
    windows = make_windows(64, seed=1)
    quiet = train(windows, quick_train_config(steps=20), tmp_path / "a", model_config=small_config()).model
    noisy = train(windows, quick_train_config(steps=20), tmp_path / "b",
                  model_config=small_config(state_noise=0.3)).model
    again = train(windows, quick_train_config(steps=20), tmp_path / "c",
                  model_config=small_config(state_noise=0.3)).model
    assert any(not torch.equal(value, noisy.state_dict()[key]) for key, value in quiet.state_dict().items())
    for key, value in noisy.state_dict().items():
        assert torch.equal(value, again.state_dict()[key]), key  # reproducible from the seed
    obs, noise = observation_of(windows, 0), np.zeros((16, 7), np.float32)
    np.testing.assert_array_equal(noisy.sample(obs, noise), noisy.sample(obs, noise))


@pytest.mark.parametrize(("cls", "choice", "supervised"), [
    (FlowPolicy, None, False), (SkillModel, None, True), (FlowPolicy, True, True), (SkillModel, False, False)])
def test_padded_steps_are_trained_on_by_skills_and_masked_for_policies(cls, choice, supervised, monkeypatch):
    windows = make_windows(8, seed=2, pad_last=6)
    model = cls(small_config(supervise_padding=choice))
    model.set_stats(stats_from_windows(windows))
    seen = {}
    original = model.head.loss

    def spy(target, cond, rng, alpha, beta, weights=None):
        seen["weights"] = weights
        return original(target, cond, rng, alpha, beta, weights)

    monkeypatch.setattr(model.head, "loss", spy)
    model.loss(windows.get_batch(np.arange(8)), np.random.default_rng(0))
    if supervised:
        assert seen["weights"] is None
    else:
        per_step = seen["weights"].view(8, 16, 7)
        assert bool((per_step[:, -6:] == 0).all()) and bool((per_step[:, :-6] == 1).all())


def test_ema_warms_up_and_forgets_the_initialisation():
    from services.learning.train import ema_decay_at

    assert ema_decay_at(1, 0.999) == pytest.approx(2 / 11)
    assert ema_decay_at(100_000, 0.999) == 0.999
    kept = np.prod([ema_decay_at(step, 0.999) for step in range(1, 3001)])  # weight left on the init
    assert kept < 1e-3 < 0.999 ** 3000


def test_a_config_written_before_the_new_fields_loads_as_it_was_trained():
    old = small_config().to_dict()
    for name in ("relative_actions", "supervise_padding", "relative_positions", "relative_scale", "yaw_features",
                 "state_noise"):
        old.pop(name)
    config = ModelConfig.from_dict(old)
    assert config.relative_actions is False and config.supervise_padding is False
    # today's defaults leave it to the kind: skills predict relative chunks with yaw features, task policies not
    assert small_config().relative_actions is None
    assert SkillModel(small_config()).config.relative_actions and SkillModel(small_config()).config.yaw_features
    assert not FlowPolicy(small_config()).config.relative_actions and not FlowPolicy(small_config()).config.yaw_features
    assert ModelConfig.from_dict(small_config().to_dict()) == small_config()


def test_a_fresh_job_expresses_object_positions_relative_to_the_gripper():
    from types import SimpleNamespace

    from services.trainer.data import DataPart
    from services.trainer.jobs import TrainJob, _fresh_config

    names = ["red_x", "red_y", "red_z", "red_qw", "handle_x", "handle_y", "handle_z"]
    reader = SimpleNamespace(features={"observation.state": {"shape": [9]},
                                       "observation.environment_state": {"shape": [7], "names": names}})
    job = TrainJob.__new__(TrainJob)  # the fields only: no dataset on disk for this check
    for kind, model, expected in (("policy", {}, ()), ("skill", {}, (0, 4)), ("value", {}, ()),
                                  ("skill", {"relative_positions": []}, ()),
                                  ("policy", {"relative_actions": True}, (0, 4)),  # the skills' representation
                                  ("skill", {"relative_actions": False}, ())):
        object.__setattr__(job, "kind", kind)
        object.__setattr__(job, "model", model)
        object.__setattr__(job, "data", (DataPart("unused"),))
        assert _fresh_config(job, reader).relative_positions == expected, (kind, model)


def test_end_of_episode_windows_are_drawn_more_often_for_skills_only(tmp_path, monkeypatch):
    train_module = importlib.import_module("services.learning.train")
    from services.learning.train import end_window_weights

    last = make_windows(4, seed=5, pad_last=15)  # each window an episode's last frame: the final command held
    middle = make_windows(12, seed=6, pad_last=3)
    windows = ArrayWindows.concatenate([last, middle])
    np.testing.assert_array_equal(end_window_weights(windows, 8.0), [8.0] * 4 + [1.0] * 12)
    np.testing.assert_array_equal(end_window_weights(windows, 1.0), np.ones(16))
    drawn = []

    class Recording(train_module.WindowSampler):
        def __init__(self, weights, rng):
            drawn.append(np.asarray(weights))
            super().__init__(weights, rng)

    monkeypatch.setattr(train_module, "WindowSampler", Recording)
    train(windows, quick_train_config(steps=2, end_weight=8.0), tmp_path / "s", kind="skill",
          model_config=small_config(), model_extra={"skills": {}})
    train(windows, quick_train_config(steps=2, end_weight=8.0), tmp_path / "p", model_config=small_config())
    np.testing.assert_array_equal(drawn[0], [8.0] * 4 + [1.0] * 12)  # the skill holds what it finished
    np.testing.assert_array_equal(drawn[1], np.ones(16))  # a task policy masks padding: uniform


def test_masked_proprio_inputs_do_not_reach_the_encoder():
    from services.learning.encoders import ObservationEncoder

    torch.manual_seed(0)
    encoder = ObservationEncoder(ModelConfig(objects_dim=3, text_encoder="hashed", masked_proprio=(6,)))
    text = (torch.zeros(1, 384), torch.zeros(2, dtype=torch.long))
    proprio, objects = torch.zeros(2, 9), torch.zeros(2, 3)
    proprio[1, 6] = 3.0  # only the masked width differs
    out = encoder(proprio, objects, {}, text)
    torch.testing.assert_close(out[0], out[1])
    proprio[1, 5] = 3.0  # an input that is read
    assert not torch.allclose(*encoder(proprio, objects, {}, text))
    assert "proprio_keep" not in encoder.state_dict(), "a checkpoint's tensors do not depend on the mask"
    with pytest.raises(ValueError, match="masked_proprio"):
        ModelConfig(masked_proprio=(9,))


def test_object_inputs_keep_the_named_objects_features_and_positions():
    from services.learning.config import object_inputs

    names = ("tape_x", "tape_y", "tape_z", "drawer_opening", "handle_x", "handle_y", "handle_z")
    assert object_inputs(names, ("handle", "drawer"), (0, 4)) == {"masked_objects": (0, 1, 2), "relative_positions": (4,)}
    assert object_inputs(names, ("tape",), (0, 4)) == {"masked_objects": (3, 4, 5, 6), "relative_positions": (0,)}
    with pytest.raises(ValueError, match=r"no object-state feature of \['hand'\]"):
        object_inputs(names, ("hand",), ())  # a prefix must end at an underscore: "hand" is not "handle"


def test_masked_objects_are_checked_against_the_layout():
    from services.learning import ModelConfig

    with pytest.raises(ValueError, match="masked_objects indices must lie in"):
        ModelConfig(objects_dim=4, masked_objects=(4,))
    with pytest.raises(ValueError, match="masked_objects needs an obs_mode with object state"):
        ModelConfig(obs_mode="rgb", objects_dim=4, masked_objects=(0,))
