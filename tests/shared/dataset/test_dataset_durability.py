"""Durability: kill -9 of a real writer process at chosen and random moments; discard leaves nothing."""

from __future__ import annotations

import logging
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dataset_helpers import make_frame, new_dataset, noise_image, smooth_image, write_episode

from shared.dataset import DatasetReader, DatasetWriter
from shared.dataset.validate import validate

CHILD = Path(__file__).parent / "dataset_crash_child.py"
REPO = Path(__file__).resolve().parents[3]


def _spawn(root: Path, mode: str, per_file: int | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    extra = [] if per_file is None else [str(per_file)]
    return subprocess.Popen([sys.executable, str(CHILD), str(root), mode, *extra], stdout=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)


def _assert_committed_intact(root: Path, count: int) -> None:
    reader = DatasetReader(root)
    assert reader.num_episodes == count
    for pos in range(count):
        ep = reader.load_episode(pos)
        assert len(ep["observation.images.front"]) == len(ep["action"]) == reader.episodes[pos]["length"]
    first = reader.load_episode(0)
    np.testing.assert_array_equal(first["observation.images.front"][3], smooth_image(3, 0))


def _reopen_and_continue(root: Path, caplog, dropped: bool | None) -> None:
    """Reopen (expecting a 'dropped' log line iff ``dropped``; None: either) and write one more episode."""
    before = DatasetReader(root).num_episodes
    with caplog.at_level(logging.WARNING, logger="shared.dataset"):
        writer = DatasetWriter.open(root)
    logged = [r.getMessage() for r in caplog.records if "dropped uncommitted episode" in r.getMessage()]
    assert dropped is None or bool(logged) == dropped, logged
    if logged:
        assert f"episode {before}" in logged[0]
    clean = validate(root)
    assert clean.ok and not clean.warnings, clean
    # the next episode takes the dropped one's index and nothing of the dropped one leaks into it
    index = write_episode(writer, 4, seed=7, task="after the crash", image=noise_image)
    writer.close()
    assert index == before
    reader = DatasetReader(root)
    ep = reader.load_episode(index)
    np.testing.assert_array_equal(ep["observation.images.front"][0], noise_image(0, 7))
    assert len(ep["action"]) == 4 and reader.episodes[index]["task"] == "after the crash"
    assert validate(root).ok


def test_kill_mid_episode(tmp_path, caplog):
    root = tmp_path / "ds"
    child = _spawn(root, "mid-episode")
    for line in child.stdout:
        if line.strip() == "READY":
            break
    child.send_signal(signal.SIGKILL)
    child.wait(10)
    report = validate(root)
    assert report.ok, report.errors
    assert any("staging" in w for w in report.warnings)
    _assert_committed_intact(root, 2)
    _reopen_and_continue(root, caplog, dropped=True)


# per_file 2: the third episode's row is the first of a new episodes file
@pytest.mark.parametrize("step, per_file", [("videos", None), ("episodes", None), ("stats", None), ("episodes", 2)])
def test_kill_inside_commit(tmp_path, caplog, step, per_file):
    root = tmp_path / "ds"
    child = _spawn(root, f"after-{step}", per_file)
    out, _ = child.communicate(timeout=60)
    assert child.returncode == -signal.SIGKILL and "NOT KILLED" not in out
    report = validate(root)
    assert report.ok, report.errors
    assert report.warnings  # the partial commit is visible as leftovers, not as corruption
    _assert_committed_intact(root, 2)
    if step == "stats":
        assert DatasetReader(root).stats["index"]["count"].tolist() == [17]  # stale stats.json not trusted
    new_file = root / "meta/episodes/chunk-000/file-001.parquet"
    assert new_file.exists() == (per_file == 2)
    _reopen_and_continue(root, caplog, dropped=True)
    assert not new_file.exists()  # the uncommitted row's file went with it


def test_kill_at_random_moments(tmp_path, caplog):
    rng = random.Random(1234)
    for attempt in range(3):
        root = tmp_path / f"ds{attempt}"
        child = _spawn(root, "loop", per_file=3 if attempt else None)  # episodes files of 3 rows: many new files
        committed = -1
        deadline = time.monotonic() + rng.uniform(0.3, 1.0)
        for line in child.stdout:
            committed = int(line.split()[1])
            if time.monotonic() > deadline and committed >= 2:
                break
        time.sleep(rng.uniform(0, 0.05))  # land anywhere inside the next episode or commit
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        assert validate(root).ok
        count = DatasetReader(root).num_episodes
        assert count >= committed + 1  # every episode the writer reported committed is there
        _assert_committed_intact(root, count)
        caplog.clear()
        _reopen_and_continue(root, caplog, dropped=None)


def test_discarded_episode_leaves_nothing(tmp_path):
    root = tmp_path / "ds"
    with new_dataset(root, lossless=True) as w:
        write_episode(w, 5, seed=0)
        w.begin_episode(task="discarded take")
        for t in range(9):
            w.add_frame(make_frame(t, 3, noise_image))
        w.discard_episode()
        files_after_discard = sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())
        index = write_episode(w, 6, seed=1, image=noise_image)
    assert index == 1
    assert all(".staging" not in str(p) for p in files_after_discard)
    reader = DatasetReader(root)
    assert reader.tasks == [["stack the cubes"]]  # the discarded take's new task is gone too
    ep = reader.load_episode(1)
    assert len(ep["observation.images.front"]) == 6  # LeRobot #4109: no discarded frames leak in
    np.testing.assert_array_equal(ep["observation.images.front"], np.stack([noise_image(t, 1) for t in range(6)]))
    report = validate(root)
    assert report.ok and not report.warnings


def test_second_writer_is_refused(tmp_path):
    root = tmp_path / "ds"
    with new_dataset(root):
        with pytest.raises(Exception, match="another DatasetWriter"):
            DatasetWriter.open(root)
    DatasetWriter.open(root).close()
