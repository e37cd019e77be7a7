"""Checkpoints: exact round trip, provenance, atomic writes, and refusal of anything corrupt or mismatched."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from learning_helpers import HORIZON, TASKS, make_windows, observation_of, quick_train_config, small_config

from services.learning import CheckpointError, CheckpointInfo, load_checkpoint, save_checkpoint, train
from services.learning import checkpoint as checkpoint_module
from services.learning.checkpoint import META_FILE, WEIGHTS_FILE


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    windows = make_windows(32, seed=0)
    root = tmp_path_factory.mktemp("ckpt")
    return windows, train(windows, quick_train_config(steps=20), root, model_config=small_config(),
                          dataset_ids=["d0"], dataset_hash="abc123")


def test_save_load_gives_identical_outputs(trained):
    windows, result = trained
    loaded = load_checkpoint(result.checkpoint_path, kind="policy")
    noise = np.random.default_rng(0).standard_normal((HORIZON, 7)).astype(np.float32)
    for i in range(3):
        obs = observation_of(windows, i)
        np.testing.assert_array_equal(loaded.sample(obs, noise), result.model.sample(obs, noise))
    for name, tensor in result.model.state_dict().items():
        assert torch.equal(tensor, loaded.state_dict()[name]), name
    # Known instructions come from the checkpoint's text table, not from re-running an encoder.
    assert set(loaded.text_table.texts) == set(TASKS)
    assert loaded.text_table._encoder is None


def test_metadata_records_provenance(trained):
    _, result = trained
    meta = json.loads((result.checkpoint_path / META_FILE).read_text())
    assert meta["kind"] == "policy" and meta["checkpoint_id"] == result.checkpoint_id
    assert meta["parent_checkpoint_id"] is None
    assert meta["dataset"] == {"ids": ["d0"], "hash": "abc123"}
    assert meta["step"] == 20 and meta["losses"] == [list(pair) for pair in result.losses]
    assert meta["model_config"]["obs_mode"] == "state" and meta["train_config"]["steps"] == 20
    assert set(meta["normalization"]) == {"observation.state", "observation.environment_state", "action"}
    assert meta["created_at"].endswith("+00:00")


def _copy(result, tmp_path):
    import shutil

    target = tmp_path / "copy"
    shutil.copytree(result.checkpoint_path, target)
    return target


def test_truncated_weights_refused(trained, tmp_path):
    path = _copy(trained[1], tmp_path)
    data = (path / WEIGHTS_FILE).read_bytes()
    (path / WEIGHTS_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path)


def test_garbled_weights_refused(trained, tmp_path):
    path = _copy(trained[1], tmp_path)
    data = bytearray((path / WEIGHTS_FILE).read_bytes())
    data[-100] ^= 0xFF  # a flipped bit inside a tensor: the file still parses, the hash does not match
    (path / WEIGHTS_FILE).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_checkpoint(path)


def test_garbled_or_missing_metadata_refused(trained, tmp_path):
    path = _copy(trained[1], tmp_path)
    (path / META_FILE).write_text('{"kind": "policy", ')
    with pytest.raises(CheckpointError, match="garbled"):
        load_checkpoint(path)
    (path / META_FILE).unlink()
    with pytest.raises(CheckpointError, match="no meta.json"):
        load_checkpoint(path)


def test_wrong_kind_refused(trained):
    with pytest.raises(CheckpointError, match="'value' was asked for"):
        load_checkpoint(trained[1].checkpoint_path, kind="value")


def test_config_not_matching_tensors_refused(trained, tmp_path):
    path = _copy(trained[1], tmp_path)
    meta = json.loads((path / META_FILE).read_text())
    meta["model_config"]["hidden_dim"] = 128
    (path / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"tensor .* has shape"):
        load_checkpoint(path)
    meta["model_config"]["obs_mode"] = "pixels"
    (path / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="obs_mode"):
        load_checkpoint(path)


def test_failed_write_leaves_nothing_behind(trained, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint_module, "save_file", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(trained[1].model, tmp_path / "root", CheckpointInfo())
    assert list((tmp_path / "root").iterdir()) == []
