"""skillshot datasets in the LeRobot v3.0 layout: a crash-safe writer, a reader of training windows.

    from shared.dataset import DatasetWriter, DatasetReader, DatasetError

    w = DatasetWriter.create(root, fps=10, features=FEATURES, robot_type="floating_gripper")
    w.begin_episode(task="put the cube in the bowl", kind="demo", meta={...})
    w.add_frame({"observation.state": ..., "observation.images.front": u8[H, W, 3], "action": ...,
                 "control_source": "expert", "stage": 0})
    w.commit_episode(outcome={"success": True, "progress": 1.0, "failure_events": []})
    w.close()

    r = DatasetReader(root)                      # or DatasetReader.merge([d0, r0, r1], weights=[1, 1, 2])
    r.episodes, r.load_episode(0), r.stats
    ds = r.windows(horizon=16, accepted_repairs_only=False, images=True, episodes=lambda e: e["kind"] != "eval")

See layout.py (files), writer.py (durability protocol), windows.py (the window dict).
"""

from shared.dataset.layout import EPISODE_KINDS, EXTRA_FEATURES, STANDARD_FEATURES, DatasetError
from shared.dataset.reader import DatasetReader
from shared.dataset.validate import Report, validate
from shared.dataset.windows import WindowDataset, WindowFilters
from shared.dataset.writer import DatasetWriter

__all__ = [
    "EPISODE_KINDS", "EXTRA_FEATURES", "STANDARD_FEATURES",
    "DatasetError", "DatasetReader", "DatasetWriter", "Report", "WindowDataset", "WindowFilters", "validate",
]
