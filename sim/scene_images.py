"""Render each registered task's initial scene from the front camera: ``python -m sim.scene_images``.

Writes ``docs/tasks/<task>.png`` (480 x 360) -- the pictures the README shows.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

from sim.env import Env
from sim.registry import TASKS

IMAGE_SIZE = (360, 480)  # height, width


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    out_dir = Path(args[0] if args else "docs/tasks")
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in TASKS:
        env = Env(name, cameras=("front", "wrist"), resolution=IMAGE_SIZE)
        obs, _ = env.reset(seed=0)
        for camera, image in obs["cameras"].items():
            suffix = "" if camera == "front" else f"_{camera}"
            cv2.imwrite(str(out_dir / f"{name}{suffix}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        env.close()
        print(f"wrote {out_dir / name}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
