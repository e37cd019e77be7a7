"""Render each registered task from the front camera: ``python -m sim.scene_images [DIR]``.

Writes ``DIR/<task>.png`` (initial scene, 480 x 360, the picture the docs show), ``<task>_wrist.png``
(the wrist camera's view of it) and ``<task>_done.png`` (the end of a successful expert demo).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

from sim.env import Env
from sim.experts.rollout import run_task_demo
from sim.registry import TASKS

IMAGE_SIZE = (360, 480)  # height, width


def _write(path: Path, image) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    out_dir = Path(args[0] if args else "docs/tasks")
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in TASKS:
        env = Env(name, cameras=("front", "wrist"), resolution=IMAGE_SIZE)
        obs, _ = env.reset(seed=0)
        for camera, image in obs["cameras"].items():
            suffix = "" if camera == "front" else f"_{camera}"
            _write(out_dir / f"{name}{suffix}.png", image)
        with env.cameras_off():
            run_task_demo(env, seed=0)
        _write(out_dir / f"{name}_done.png", env.render())
        env.close()
        print(f"wrote {out_dir / name}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
