"""Load a skillshot dataset with LeRobot's own LeRobotDataset: a manual compatibility probe, not a test.

    python3 -m venv /tmp/lrvenv
    /tmp/lrvenv/bin/pip install --no-deps lerobot==0.4.4      # 0.4.x is the first with codebase v3.0
    /tmp/lrvenv/bin/pip install -c constraints.txt --find-links /opt/wheels \
        "datasets>=4,<5" draccus==0.10.0 jsonlines deepdiff termcolor einops accelerate av torch
    python bench/recorder.py --episodes 2 --frames 30 --dir /tmp/lrds --lossless   # --episodes 120: two episodes files
    PYTHONPATH=. /tmp/lrvenv/bin/python tests/shared/dataset/lerobot_probe.py /tmp/lrds [pyav-shim]

On machines where torchvision / torchcodec from PyPI do not load against the local CPU torch build,
torchvision (imported by LeRobot at module level, for image transforms only) is replaced by a
permissive stub, and ``pyav-shim`` swaps LeRobot's video decoder for a PyAV one with the same
contract (frame nearest each query timestamp, asserted within LeRobot's tolerance_s).
"""

from __future__ import annotations

import importlib.machinery
import sys
import types


class _Stub(types.ModuleType):
    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return type(name, (), {"__init__": lambda self, *a, **k: None, "__call__": lambda self, x: x})


class _StubFinder:
    def find_spec(self, fullname, path=None, target=None):
        if fullname == "torchvision" or fullname.startswith("torchvision."):
            return importlib.machinery.ModuleSpec(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        module = _Stub(spec.name)
        module.__path__ = []
        return module

    def exec_module(self, module):
        pass


def _stub_torchvision_if_broken() -> None:
    try:
        import torchvision  # noqa: F401
    except Exception as exc:  # noqa: BLE001 -- any failure to load means: stub it
        print("torchvision unusable here, stubbing it:", type(exc).__name__, str(exc)[:80])
        for name in [k for k in sys.modules if k.startswith("torchvision")]:
            del sys.modules[name]
        sys.meta_path.insert(0, _StubFinder())


def pyav_decode(video_path, timestamps, tolerance_s, backend=None):
    """LeRobot's decode_video_frames contract: float [N, C, H, W] in [0, 1], one frame per timestamp."""
    import av
    import numpy as np
    import torch

    with av.open(str(video_path)) as container:
        frames = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in container.decode(video=0)]
    stamps = np.array([t for t, _ in frames])
    chosen = [int(np.abs(stamps - q).argmin()) for q in timestamps]
    worst = np.abs(stamps[chosen] - np.asarray(timestamps)).max()
    assert worst < tolerance_s, f"{video_path}: frame {worst}s off the query timestamps (tolerance {tolerance_s})"
    return torch.from_numpy(np.stack([frames[i][1] for i in chosen])).permute(0, 3, 1, 2).float() / 255


def main() -> None:
    _stub_torchvision_if_broken()
    import lerobot.datasets.lerobot_dataset as lerobot_dataset
    import numpy as np

    from shared.dataset import DatasetReader

    root = sys.argv[1]
    if sys.argv[2:3] == ["pyav-shim"]:
        lerobot_dataset.decode_video_frames = pyav_decode
    ds = lerobot_dataset.LeRobotDataset(repo_id="local/x", root=root, video_backend="pyav")
    print("len", len(ds), "episodes", ds.num_episodes, "fps", ds.fps)
    item = ds[35]
    for key, value in item.items():
        print(" ", key, tuple(value.shape) if hasattr(value, "shape") else repr(value), getattr(value, "dtype", ""))
    print("stats image mean shape", ds.meta.stats["observation.images.front"]["mean"].shape)
    chunked = lerobot_dataset.LeRobotDataset(repo_id="local/x", root=root, video_backend="pyav",
                                             delta_timestamps={"action": [0.0, 0.1, 0.2, 0.3]})
    last = chunked[29]
    print("delta action", tuple(last["action"].shape), last["action_is_pad"].tolist())
    ours = DatasetReader(root).load_episode(1)
    theirs = (item["observation.images.front"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    print("image equal to our reader's:", np.array_equal(theirs, ours["observation.images.front"][5]))
    print("state equal:", np.allclose(item["observation.state"].numpy(), ours["observation.state"][5]))
    # the last episode: its row is in the last meta/episodes file (several from EPISODES_PER_FILE episodes on)
    reader = DatasetReader(root)
    last_episode = reader.num_episodes - 1
    row = reader.episodes[last_episode]
    theirs_last = ds[int(row["dataset_from_index"]) + 5]
    ours_last = reader.load_episode(last_episode)
    print(f"episode {last_episode} (meta/episodes file {row['meta/episodes/chunk_index']}/"
          f"{row['meta/episodes/file_index']}) index equal:", int(theirs_last["episode_index"]) == last_episode,
          "image equal:", np.array_equal((theirs_last["observation.images.front"].permute(1, 2, 0).numpy() * 255)
                                         .round().astype(np.uint8), ours_last["observation.images.front"][5]))


if __name__ == "__main__":
    main()
