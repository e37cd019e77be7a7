"""The episodes table in several files: a commit rewrites only the newest, readers take them all."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from dataset_helpers import new_dataset, write_episode

from shared.dataset import DatasetError, DatasetReader, DatasetWriter
from shared.dataset import layout as L
from shared.dataset.meta import episodes_schema, read_episode_rows, read_tasks, write_episodes, write_tasks
from shared.dataset.validate import validate

EPISODES_DIR = "meta/episodes"


def episodes_files(root) -> dict[str, list[int]]:
    """Relative path of every episodes file -> the episode indices it holds."""
    return {str(p.relative_to(root)): pq.read_table(p).column("episode_index").to_pylist()
            for p in sorted((root / EPISODES_DIR).glob("chunk-*/file-*.parquet"))}


def written(root, episodes: int):
    """A dataset of ``episodes`` two-frame episodes."""
    with new_dataset(root) as w:
        for seed in range(episodes):
            write_episode(w, 2, seed=seed)
    return root


@pytest.fixture
def three_per_file(monkeypatch):
    monkeypatch.setattr(L, "EPISODES_PER_FILE", 3)


def test_rows_fill_files_of_episodes_per_file_and_roll_over_chunks(tmp_path, three_per_file):
    root = tmp_path / "ds"
    with new_dataset(root, chunks_size=2) as w:
        for seed in range(8):
            write_episode(w, 2, seed=seed)
    assert episodes_files(root) == {
        "meta/episodes/chunk-000/file-000.parquet": [0, 1, 2],
        "meta/episodes/chunk-000/file-001.parquet": [3, 4, 5],
        "meta/episodes/chunk-001/file-000.parquet": [6, 7],
    }
    rows = read_episode_rows(root)
    assert [(r["meta/episodes/chunk_index"], r["meta/episodes/file_index"]) for r in rows] == [
        (0, 0)] * 3 + [(0, 1)] * 3 + [(1, 0)] * 2
    assert validate(root).ok, validate(root).errors
    reader = DatasetReader(root)
    assert reader.num_episodes == 8 and reader.num_frames == 16
    assert reader.load_episode(7)["episode_index"].tolist() == [7, 7]


def test_a_commit_leaves_the_full_files_untouched(tmp_path, three_per_file):
    root = tmp_path / "ds"
    with new_dataset(root) as w:
        for seed in range(4):
            write_episode(w, 2, seed=seed)
        full = root / "meta/episodes/chunk-000/file-000.parquet"
        before = (full.stat().st_ino, full.stat().st_mtime_ns, full.read_bytes())
        write_episode(w, 2, seed=4)
        write_episode(w, 2, seed=5)
        assert (full.stat().st_ino, full.stat().st_mtime_ns, full.read_bytes()) == before
    assert episodes_files(root)["meta/episodes/chunk-000/file-001.parquet"] == [3, 4, 5]


def test_a_dataset_from_the_one_file_layout_appends_in_a_new_file(tmp_path, monkeypatch):
    """Datasets written before the split hold every row in file-000: they read as before, and a
    writer that reopens one starts the next file once file-000 is full."""
    root = written(tmp_path / "ds", 5)
    monkeypatch.setattr(L, "EPISODES_PER_FILE", 3)
    assert DatasetReader(root).num_episodes == 5
    with DatasetWriter.open(root) as w:
        write_episode(w, 2, seed=5)
    assert episodes_files(root) == {"meta/episodes/chunk-000/file-000.parquet": [0, 1, 2, 3, 4],
                                    "meta/episodes/chunk-000/file-001.parquet": [5]}
    assert validate(root).ok and DatasetReader(root).num_episodes == 6


def test_an_uncommitted_row_in_a_new_file_is_warned_of_and_dropped_on_reopen(tmp_path, three_per_file, caplog):
    root = written(tmp_path / "ds", 3)
    # What a writer killed after writing episode 3's row (its first in a new file) leaves: info.json
    # still says 3 episodes.
    row = {**read_episode_rows(root)[-1], "episode_index": 3, "dataset_from_index": 6, "dataset_to_index": 8,
           "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 1}
    write_episodes(root, [row], DatasetReader(root).features, (0, 1))
    report = validate(root)
    assert report.ok and any("uncommitted" in w for w in report.warnings)
    assert DatasetReader(root).num_episodes == 3
    with DatasetWriter.open(root) as w:
        assert "dropped uncommitted episode 3" in caplog.text
        assert not (root / "meta/episodes/chunk-000/file-001.parquet").exists()
        write_episode(w, 2, seed=3)
    assert episodes_files(root)["meta/episodes/chunk-000/file-001.parquet"] == [3]
    assert validate(root).ok


@pytest.mark.parametrize("episodes, row, error", [
    (4, 3, r"file-001.parquet: episode 3 names episodes file \(0, 0\)"),  # says file-000, sits in file-001
    (3, 2, "episode 2 has two rows"),  # a second row of episode 2, in file-001
])
def test_a_misplaced_or_duplicated_row_is_refused_by_name(tmp_path, three_per_file, episodes, row, error):
    root = written(tmp_path / "ds", episodes)
    bad = {**read_episode_rows(root)[row], "meta/episodes/file_index": 0 if row == 3 else 1}
    write_episodes(root, [bad], DatasetReader(root).features, (0, 1))
    with pytest.raises(DatasetError, match=error):
        DatasetReader(root)
    assert not validate(root).ok


def test_refresh_takes_in_new_commits_as_a_fresh_reader_sees_them(tmp_path, three_per_file):
    root = tmp_path / "ds"
    with new_dataset(root) as w:
        write_episode(w, 2, seed=0)
        write_episode(w, 3, seed=1)
        reader = DatasetReader(root)
        assert reader.refresh() == 0 and reader.stats["action"]["count"].tolist() == [5]
        for seed in range(2, 7):
            write_episode(w, 2 + seed % 2, seed=seed, task="open the drawer" if seed == 5 else "stack the cubes")
        assert reader.refresh() == 5
        write_episode(w, 2, seed=7)
        # the first file is full: a refresh reads from the second on, not the whole table again
        first = root / "meta/episodes/chunk-000/file-000.parquet"
        kept = first.read_bytes()
        first.write_bytes(b"not parquet")
        assert reader.refresh() == 1
        first.write_bytes(kept)
    fresh = DatasetReader(root)
    assert reader.episodes == fresh.episodes and reader.tasks == fresh.tasks
    assert reader.num_frames == fresh.num_frames == int(fresh.info["total_frames"])
    assert reader.stats["action"]["count"] == fresh.stats["action"]["count"]
    assert reader.load_episode(7)["episode_index"].tolist() == [7, 7]
    with pytest.raises(DatasetError, match="merges 2"):
        DatasetReader.merge([root, root]).refresh()


def test_an_empty_dataset_keeps_its_first_episodes_file(tmp_path):
    root = tmp_path / "ds"
    new_dataset(root).close()
    assert pq.read_schema(root / "meta/episodes/chunk-000/file-000.parquet").names == episodes_schema(
        DatasetReader(root).features).names
    assert DatasetReader(root).num_episodes == 0 and validate(root).ok


def test_a_task_of_an_interrupted_commit_is_not_read(tmp_path):
    """tasks.parquet may hold one task more than info.json counts (a commit killed between the two)."""
    root = written(tmp_path / "ds", 2)
    write_tasks(root, [*read_tasks(root), "a task never committed"])
    reader = DatasetReader(root)
    assert reader.tasks == [["stack the cubes"]]
    assert reader.refresh() == 0 and reader.tasks == [["stack the cubes"]]
