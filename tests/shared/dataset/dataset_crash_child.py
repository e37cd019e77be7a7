"""Writer process for the kill -9 tests: ``python dataset_crash_child.py ROOT MODE [EPISODES_PER_FILE]``.

Commits two episodes, then, by MODE:
  mid-episode     begins a third, adds frames, prints READY and sleeps (the parent kills it)
  after-<step>    commits a third but SIGKILLs itself right after <step> of the commit protocol:
                  videos (files renamed into place), episodes (meta/episodes rewritten), stats
  loop            keeps committing episodes, printing each committed index, until killed
EPISODES_PER_FILE (default: the layout's) sets the rows of an episodes file, so that commits cross into new files.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from dataset_helpers import make_frame, new_dataset, write_episode  # noqa: E402

import shared.dataset.writer as writer_module  # noqa: E402


def die() -> None:
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def kill_after(name: str, when=lambda *a, **k: True) -> None:
    """Wrap writer_module.<name> so the process dies right after a matching call returns."""
    target = writer_module
    if name in ("durable_move", "atomic_write_json"):
        target = writer_module.L
    original = getattr(target, name)

    def wrapper(*args, **kwargs):
        result = original(*args, **kwargs)
        if when(*args, **kwargs):
            die()
        return result

    setattr(target, name, wrapper)


def main() -> None:
    root, mode = Path(sys.argv[1]), sys.argv[2]
    if len(sys.argv) > 3:
        writer_module.L.EPISODES_PER_FILE = int(sys.argv[3])
    writer = new_dataset(root, lossless=True)
    for seed in range(2):
        write_episode(writer, 8 + seed, seed=seed)
    print("COMMITTED 1", flush=True)
    if mode == "mid-episode":
        writer.begin_episode(task="a new task")
        for t in range(6):
            writer.add_frame(make_frame(t, 9))
        print("READY", flush=True)
        time.sleep(60)
    elif mode == "loop":
        seed = 2
        while True:
            print(f"COMMITTED {write_episode(writer, 5 + seed % 7, seed=seed, task=f'task {seed % 3}')}", flush=True)
            seed += 1
    else:
        step = mode.removeprefix("after-")
        if step == "videos":
            kill_after("durable_move", lambda src, dst: str(dst).endswith(".mp4"))
        elif step == "episodes":
            kill_after("write_episodes")
        elif step == "stats":
            kill_after("atomic_write_json", lambda path, obj: path.name == "stats.json")
        write_episode(writer, 7, seed=5, task="a new task")
        print("NOT KILLED", flush=True)


if __name__ == "__main__":
    main()
