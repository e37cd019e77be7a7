"""The recorder logs each committed episode to its Rerun recording, reading it back through one reader
per dataset that takes in each commit (the episodes table in several files)."""

from recorder_helpers import event, shooting_episode
from rerun.chunk import RrdReader

from services.recorder.service import Recorder
from shared.dataset import DatasetReader
from shared.dataset import layout as L


def test_every_committed_episode_reaches_the_recording(tmp_path, monkeypatch):
    monkeypatch.setattr(L, "EPISODES_PER_FILE", 2)  # five episodes span three episodes files
    recorder = Recorder(tmp_path, fps=10, end_timeout_s=2.0, lossless=True, rerun="file")
    for ep in range(5):
        frames = shooting_episode(ep)
        recorder.handle(event(ep, "episode_start", task="stack the cubes", kind="shooting", round=0,
                              dataset="round-0"))
        for frame in frames[:-2]:
            recorder.handle(frame)
        recorder.handle(event(ep, "verify", segment=0, accepted=True))
        end = event(ep, "episode_end", frames=10, outcome={"success": ep % 2 == 0, "progress": 1.0})
        # the end event ahead of the last frames (the service takes events first): a frame commits it
        for message in (frames[-2:] + [end] if ep % 2 else [end] + frames[-2:]):
            recorder.handle(message)
    recorder.close()
    root = tmp_path / "round-0" / "r0"
    assert DatasetReader(root).num_episodes == 5
    assert len(list((root / "meta/episodes").glob("chunk-*/file-*.parquet"))) == 3
    summary = RrdReader(str(tmp_path / "round-0" / "r0.rrd")).store().summary()
    for ep in range(5):
        assert f"/episodes/0/{ep:06d}/action " in summary, ep
    assert "/episodes/0/000005/" not in summary


def test_no_recording_with_rerun_off(tmp_path):
    recorder = Recorder(tmp_path, fps=10, end_timeout_s=2.0, lossless=True, rerun="off")
    recorder.handle(event(0, "episode_start", task="stack the cubes", kind="shooting", dataset="round-0"))
    for frame in shooting_episode(0):
        recorder.handle(frame)
    recorder.handle(event(0, "verify", segment=0, accepted=True))
    recorder.handle(event(0, "episode_end", frames=10, outcome={"success": True, "progress": 1.0}))
    recorder.close()
    assert DatasetReader(tmp_path / "round-0" / "r0").num_episodes == 1
    assert not list(tmp_path.rglob("*.rrd"))
