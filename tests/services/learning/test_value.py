"""Value model: targets from failure times, a learnable good/bad signal, and the trigger audit."""

from __future__ import annotations

import numpy as np
import pytest
from learning_helpers import OBJECTS_DIM, PROPRIO, TASKS, make_windows, quick_train_config

from services.learning import (
    ArrayWindows,
    ScoredEpisode,
    SpecMismatch,
    ValueModel,
    ValueModelConfig,
    load_checkpoint,
    score_episode,
    train,
    trigger_report,
    value_targets,
    value_windows,
)
from services.learning.features import ACTION, ACTION_IS_PAD, OBJECTS, POST_CHUNK_STATE, STATE, VALUE_TARGET
from services.learning.train import stats_from_windows

H = 16


def test_value_targets_from_failure_times():
    np.testing.assert_array_equal(value_targets(30, [], H), np.full(30, 0.5, np.float32))
    targets = value_targets(60, [40], H)
    assert targets.dtype == np.float32 and targets.shape == (60,)
    assert np.all(targets[:24] == 0.5) and np.all(targets[24:] == -0.5)
    assert np.all(value_targets(60, [5], H) == -0.5)  # failure inside the first horizon: clipped at 0
    np.testing.assert_array_equal(value_targets(60, [50, 30], H), value_targets(60, [30], H))  # first failure rules
    with pytest.raises(ValueError, match="outside"):
        value_targets(60, [60], H)


def _episode(length: int, rng: np.random.Generator, fails: bool) -> tuple[dict, list[int]]:
    """A synthetic rollout: the EE descends; failing rollouts close the gripper too early (width -> 0)."""
    proprio = rng.uniform(-0.1, 0.1, (length, PROPRIO)).astype(np.float32)
    proprio[:, 2] = np.linspace(0.3, 0.0, length)
    actions = np.concatenate([proprio[:, :6], np.full((length, 1), 0.08)], axis=1).astype(np.float32)
    failure = []
    if fails:
        start = int(rng.integers(20, length - 10))
        actions[start:, 6] = 0.0
        failure = [min(length - 1, start + 8)]
    objects = rng.uniform(-0.2, 0.2, (length, OBJECTS_DIM)).astype(np.float32)
    return {STATE: proprio, OBJECTS: objects, ACTION: actions}, failure


def test_value_windows_hold_chunks_targets_and_post_chunk_state():
    rng = np.random.default_rng(0)
    episode, failure = _episode(40, rng, fails=True)
    windows = value_windows(episode, TASKS[0], failure, H, stride=4)
    assert len(windows) == 10
    targets = value_targets(40, failure, H)
    np.testing.assert_array_equal(windows.arrays[VALUE_TARGET], targets[::4])
    np.testing.assert_array_equal(windows.arrays[ACTION][0], episode[ACTION][:H])
    np.testing.assert_array_equal(windows.arrays[POST_CHUNK_STATE][0], episode[STATE][H])
    last = windows[9]  # starts at 36: 4 real steps, the rest padded with the final action
    assert last[ACTION_IS_PAD].sum() == H - 4
    np.testing.assert_array_equal(last[ACTION][-1], episode[ACTION][-1])
    np.testing.assert_array_equal(last[POST_CHUNK_STATE], episode[STATE][-1])


def test_value_model_separates_good_and_bad_chunks(tmp_path):
    rng = np.random.default_rng(1)
    train_eps = [_episode(48, rng, fails=i % 2 == 1) for i in range(16)]
    windows = ArrayWindows.concatenate([value_windows(ep, TASKS[0], f, H, stride=2) for ep, f in train_eps])
    config = ValueModelConfig(proprio_dim=PROPRIO, objects_dim=OBJECTS_DIM, text_encoder="hashed", hidden_dim=128,
                              cond_dim=128)
    result = train(windows, quick_train_config(steps=250, batch_size=64), tmp_path, kind="value", model_config=config)
    model = load_checkpoint(result.checkpoint_path, kind="value")
    assert isinstance(model, ValueModel)

    held_out = [_episode(48, rng, fails=i % 2 == 1) for i in range(8)]
    scored = [score_episode(model, ep, TASKS[0], f, stride=4) for ep, f in held_out]
    report = trigger_report(scored, H, threshold=model.config.value_threshold)
    assert report.accuracy >= 0.85, report
    assert report.failures_caught >= 0.75, report
    good = np.concatenate([s.values for s, (_, f) in zip(scored, held_out, strict=True) if not f])
    assert good.mean() > 0.25

    # One (observation, chunk) query from the sim's side; the same noise gives the same estimate.
    episode, _ = held_out[0]
    obs = {"cameras": {}, "state": {"proprio": episode[STATE][0], "objects": episode[OBJECTS][0]},
           "instruction": TASKS[0]}
    noise = np.random.default_rng(0).standard_normal((1, 8, PROPRIO + 1)).astype(np.float32)[0]
    first = model.score(obs, episode[ACTION][:H], noise)
    assert first.value.shape == (1,) and first.post_chunk_state.shape == (1, PROPRIO)
    assert first.value[0] == model.score(obs, episode[ACTION][:H], noise).value[0]
    assert first.trigger[0] == (first.value[0] < 0)


def test_trigger_report_against_ground_truth():
    failing = ScoredEpisode(length=64, failure_steps=(40,), chunk_starts=np.array([0, 8, 16, 24, 32, 40]),
                            values=np.array([0.4, 0.3, -0.1, -0.3, -0.4, -0.5]))  # labels: 24+ negative
    clean = ScoredEpisode(length=32, failure_steps=(), chunk_starts=np.array([0, 8, 16, 24]),
                          values=np.array([0.5, -0.2, 0.4, 0.4]))
    report = trigger_report([failing, clean], horizon=H)
    # Triggers at 16 (early: a false positive), 24, 32, 40 in the failing episode; 8 in the clean one.
    assert report.chunks == 10
    assert report.precision == pytest.approx(3 / 5)
    assert report.recall == pytest.approx(1.0)
    assert report.accuracy == pytest.approx(8 / 10)
    assert report.failures_caught == 1.0 and report.false_alarm_episodes == 1.0
    missed = ScoredEpisode(length=64, failure_steps=(40,), chunk_starts=np.array([0, 48]), values=np.array([0.5, -0.5]))
    assert trigger_report([missed], horizon=H).failures_caught == 0.0  # a trigger after the failure is too late
    assert np.isnan(trigger_report([clean], horizon=H).failures_caught)


def test_value_model_refuses_a_chunk_of_the_wrong_shape():
    rng = np.random.default_rng(0)
    episode, failure = _episode(40, rng, fails=False)
    model = ValueModel(ValueModelConfig(proprio_dim=PROPRIO, objects_dim=OBJECTS_DIM, text_encoder="hashed"))
    model.set_stats(stats_from_windows(value_windows(episode, TASKS[0], failure, H)))
    obs = {"cameras": {}, "state": {"proprio": episode[STATE][0], "objects": episode[OBJECTS][0]},
           "instruction": TASKS[0]}
    assert model.score(obs, episode[ACTION][:H]).value.shape == (1,)
    with pytest.raises(SpecMismatch, match="action"):
        model.score(obs, episode[ACTION][:8])


def test_training_a_value_model_on_policy_windows_names_what_is_missing(tmp_path):
    config = ValueModelConfig(proprio_dim=PROPRIO, objects_dim=OBJECTS_DIM, text_encoder="hashed")
    with pytest.raises(SpecMismatch, match="value.target: training windows lack it"):
        train(make_windows(8), quick_train_config(steps=1), tmp_path, kind="value", model_config=config)
