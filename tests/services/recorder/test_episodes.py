"""EpisodeAssembler against a real DatasetWriter: labels and order never depend on arrival order."""

import numpy as np
import pytest
from recorder_helpers import event, frame, shooting_episode

from services.recorder.episodes import EpisodeAssembler
from services.recorder.features import features_for_frame
from shared.dataset import DatasetReader, DatasetWriter, validate


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture
def setup(tmp_path):
    writers = {}

    def open_sink(start, first):
        if "w" not in writers:
            writers["w"] = DatasetWriter.create(tmp_path / "ds", fps=10, features=features_for_frame(first),
                                                lossless=True)
        return writers["w"]

    clock = Clock()
    assembler = EpisodeAssembler("r0", open_sink, end_timeout_s=2.0, clock=clock)
    yield assembler, clock, tmp_path / "ds", writers
    if "w" in writers:
        writers["w"].close()


def test_frames_before_start_and_verdict_after_frames(setup):
    assembler, _, root, writers = setup
    frames = shooting_episode(0)
    for f in frames[:6]:
        assembler.on_frame(f)  # the start event is late
    assembler.on_event(event(0, "episode_start", task="stack the cubes", kind="shooting", round=1))
    for f in frames[6:]:
        assembler.on_frame(f)
    assert assembler.stats.frames_written == 4  # segment 0 and what follows wait for its verdict
    assembler.on_event(event(0, "verify", segment=0, accepted=True))
    assert assembler.stats.frames_written == 10
    assembler.on_event(event(0, "episode_end", frames=10, outcome={"success": True, "progress": 1.0}))
    assert assembler.stats.committed == 1
    writers["w"].close()
    data = DatasetReader(root).load_episode(0, images=False)
    assert list(data["frame_index"]) == list(range(10))
    assert list(data["segment_index"]) == [-1] * 4 + [0] * 3 + [-1] * 3
    assert list(data["segment_accepted"]) == [False] * 4 + [True] * 3 + [False] * 3
    assert list(data["intervention"]) == [False] * 4 + [True] * 3 + [False] * 3
    assert list(data["control_source"]) == ["policy"] * 4 + ["pick"] * 3 + ["policy"] * 3
    assert data["value"][0] == pytest.approx(0.4) and np.isnan(data["value"][1])
    assert validate(root).ok
    events = DatasetReader(root).episodes[0]["meta"]["events"]
    assert [e["kind"] for e in events] == ["episode_start", "verify", "episode_end"]


def test_skill_frames_take_their_value_from_the_verdicts_checks(setup):
    assembler, _, root, writers = setup
    assembler.on_event(event(0, "episode_start", task="t", kind="shooting"))
    for f in shooting_episode(0):
        assembler.on_frame(f)
    # two checks cover steps 4-5 and 6; a malformed one is logged and ignored, not fatal
    assembler.on_event(event(0, "verify", segment=0, accepted=True, checks=[[4, 2, -0.25], [6, 1, 0.5], ["x"]]))
    assembler.on_event(event(0, "episode_end", frames=10, outcome={"success": True}))
    writers["w"].close()
    values = DatasetReader(root).load_episode(0, images=False)["value"]
    assert list(values[4:7]) == pytest.approx([-0.25, -0.25, 0.5])
    assert values[0] == pytest.approx(0.4) and np.isnan(values[1]) and np.isnan(values[7])
    assert not assembler.check_values  # forgotten with the episode


def test_end_before_last_frames_waits_for_them(setup):
    assembler, _, root, writers = setup
    frames = shooting_episode(0)
    assembler.on_event(event(0, "episode_start", task="t", kind="shooting"))
    assembler.on_event(event(0, "verify", segment=0, accepted=False))
    assembler.on_event(event(0, "episode_end", frames=10, outcome={"success": False}))
    for f in frames:
        assembler.on_frame(f)
    assert assembler.stats.committed == 1 and assembler.stats.incomplete == 0
    writers["w"].close()
    data = DatasetReader(root).load_episode(0, images=False)
    assert not data["segment_accepted"].any()


def test_segment_without_verdict_at_episode_end_is_rejected(setup):
    assembler, _, root, writers = setup
    assembler.on_event(event(0, "episode_start", task="t", kind="shooting"))
    for f in shooting_episode(0):
        assembler.on_frame(f)
    # the shooter's events arrive in order on one key: after episode_end no verdict can follow
    assembler.on_event(event(0, "episode_end", frames=10, outcome={"success": False}))
    assert assembler.stats.committed == 1
    writers["w"].close()
    assert not DatasetReader(root).load_episode(0, images=False)["segment_accepted"].any()


def test_missing_frames_commit_marked_incomplete_after_timeout(setup):
    assembler, clock, root, writers = setup
    assembler.on_event(event(0, "episode_start", task="t", kind="eval"))
    for f in shooting_episode(0)[:4]:
        assembler.on_frame(f)
    assembler.on_event(event(0, "episode_end", frames=10, outcome={"success": False}))
    assert assembler.stats.committed == 0
    clock.now = 3.0
    assembler.drain()
    assert assembler.stats.committed == 1 and assembler.stats.incomplete == 1
    writers["w"].close()
    meta = DatasetReader(root).episodes[0]["meta"]
    assert meta["incomplete"] is True and meta["missing_frames"] == 6


def test_discarded_episode_leaves_nothing_and_next_one_records(setup):
    assembler, _, root, writers = setup
    assembler.on_event(event(0, "episode_start", task="t", kind="shooting"))
    for f in shooting_episode(0)[:5]:
        assembler.on_frame(f)
    assembler.on_event(event(0, "discard", reason="retry budget exhausted"))
    for f in shooting_episode(0)[5:]:
        assembler.on_frame(f)  # late frames of the discarded episode
    assembler.on_event(event(1, "episode_start", task="t", kind="shooting"))
    for f in [frame(1, t) for t in range(3)]:
        assembler.on_frame(f)
    assembler.on_event(event(1, "episode_end", frames=3, outcome={"success": True}))
    assert assembler.stats.discarded == 1 and assembler.stats.committed == 1
    writers["w"].close()
    reader = DatasetReader(root)
    assert reader.num_episodes == 1
    assert reader.episodes[0]["meta"]["sim_episode"] == 1
    assert reader.load_episode(0, images=False)["frame_index"].tolist() == [0, 1, 2]


def test_unannounced_sim_episode_is_skipped(setup):
    assembler, _, root, writers = setup
    for f in [frame(0, t) for t in range(3)]:
        assembler.on_frame(f)  # someone reset and stepped the sim without an episode_start
    assembler.on_event(event(1, "episode_start", task="t", kind="eval"))
    for f in [frame(1, t) for t in range(2)]:
        assembler.on_frame(f)
    assembler.on_event(event(1, "episode_end", frames=2, outcome={}))
    writers["w"].close()
    assert DatasetReader(root).num_episodes == 1
