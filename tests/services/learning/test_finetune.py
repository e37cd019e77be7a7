"""Fine-tuning starts from the parent's weights, keeps its stats and records where it came from."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learning_helpers import make_windows, quick_train_config, small_config

from services.learning import ArrayWindows, SkillModel, WindowSampler, load_checkpoint, train
from services.learning.train import stats_from_windows


def test_finetune_resumes_from_parent(tmp_path):
    d0 = make_windows(64, seed=0, source=0)
    parent = train(d0, quick_train_config(steps=200, batch_size=64), tmp_path, model_config=small_config())
    repairs = make_windows(16, seed=5, source=1)
    merged = ArrayWindows.concatenate([d0, repairs])

    # A vanishing learning rate: after fine-tuning the weights must still be the parent's.
    frozen = train(merged, quick_train_config(steps=2, lr=1e-12, warmup_steps=0), tmp_path, parent=parent.checkpoint_path)
    assert frozen.model.parent_checkpoint_id == parent.checkpoint_id
    reloaded = load_checkpoint(frozen.checkpoint_path)
    assert reloaded.parent_checkpoint_id == parent.checkpoint_id
    assert reloaded.checkpoint_meta["step"] == 202
    reloaded_parameters = dict(reloaded.named_parameters())
    for name, tensor in parent.model.named_parameters():
        torch.testing.assert_close(reloaded_parameters[name], tensor, rtol=0, atol=1e-6, msg=name)

    # A real fine-tune starts near the parent's loss, far below a fresh model's.
    tuned = train(merged, quick_train_config(steps=20, log_every=5), tmp_path, parent=parent.checkpoint_path)
    scratch = train(merged, quick_train_config(steps=20, log_every=5), tmp_path, model_config=small_config())
    assert tuned.losses[0][1] < 0.6 * scratch.losses[0][1]


def test_finetune_refuses_a_second_config(tmp_path):
    windows = make_windows(16)
    parent = train(windows, quick_train_config(steps=2), tmp_path, model_config=small_config())
    with pytest.raises(ValueError, match="parent's model config"):
        train(windows, quick_train_config(steps=2), tmp_path, parent=parent.checkpoint_path, model_config=small_config())


def test_skill_library_trains_on_several_tasks_and_gains_skills(tmp_path):
    windows = make_windows(32)  # two tasks' data, each labelled with its description
    skills = {"stack": "stack the red cube on the blue cube", "open": "open the drawer"}
    first = train(windows, quick_train_config(steps=5), tmp_path, kind="skill", model_config=small_config(),
                  model_extra={"skills": skills})
    second = train(windows, quick_train_config(steps=5), tmp_path, kind="skill", parent=first.checkpoint_path,
                   model_extra={"skills": {"wipe": "wipe the table with the sponge"}})
    library = load_checkpoint(second.checkpoint_path, kind="skill")
    assert isinstance(library, SkillModel)
    assert library.skills == {**skills, "wipe": "wipe the table with the sponge"}


def test_source_weights_steer_sampling():
    sources = np.array([0] * 50 + [1] * 50 + [2] * 100)
    weights = np.array([3.0, 1.0, 0.0])[sources]
    sampler = WindowSampler(weights, np.random.default_rng(0))
    drawn = sources[sampler.sample(20000)]
    assert not np.any(drawn == 2)
    assert np.mean(drawn == 0) == pytest.approx(0.75, abs=0.02)


def test_source_weights_reach_the_trainer(tmp_path):
    # Source 0's actions are poison (NaN): a finite loss proves a zero weight kept them out of every batch.
    poisoned, repairs = make_windows(16, source=0), make_windows(16, seed=3, source=1)
    poisoned.arrays["action"][:] = np.nan
    merged = ArrayWindows.concatenate([poisoned, repairs])
    config = quick_train_config(steps=5, log_every=1, source_weights=((0, 0.0),))
    result = train(merged, config, tmp_path, model_config=small_config(), stats=stats_from_windows(repairs))
    assert all(np.isfinite(loss) for _, loss in result.losses)
    assert load_checkpoint(result.checkpoint_path).checkpoint_meta["train_config"]["source_weights"] == [[0, 0.0]]


def test_ema_weights_are_what_gets_saved(tmp_path):
    windows = make_windows(32)
    plain = train(windows, quick_train_config(steps=10), tmp_path / "plain", model_config=small_config())
    averaged = train(windows, quick_train_config(steps=10, ema_decay=0.9), tmp_path / "ema", model_config=small_config())
    # Same seed, same batches: only the averaging differs, and the checkpoint holds the average.
    assert plain.losses == averaged.losses
    weight = "head.out.weight"
    assert not torch.equal(plain.model.state_dict()[weight], averaged.model.state_dict()[weight])
    saved = load_checkpoint(averaged.checkpoint_path).state_dict()[weight]
    assert torch.equal(saved, averaged.model.state_dict()[weight])


def test_finetune_widens_the_clip_range_but_keeps_the_normalisation(tmp_path):
    d0 = make_windows(32, seed=0)
    parent = train(d0, quick_train_config(steps=2), tmp_path, model_config=small_config())
    repairs = make_windows(16, seed=4, source=1)
    repairs.arrays["action"][:, :, 0] += 1.0  # a repair that moved where the demos never went
    child = train(ArrayWindows.concatenate([d0, repairs]), quick_train_config(steps=2), tmp_path,
                  parent=parent.checkpoint_path)
    before, after = parent.model.normalizer.as_numpy()["action"], child.model.normalizer.as_numpy()["action"]
    assert after["mean"] == before["mean"] and after["std"] == before["std"]
    assert after["max"][0] >= repairs.arrays["action"][:, :, 0].max() - 1e-6 > before["max"][0]
