"""Offscreen camera rendering (``MUJOCO_GL=egl`` on headless machines; set by ``sim/__init__``)."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.physics import Physics


class CameraRenderer:
    """One MuJoCo renderer at a fixed resolution, shared by all named cameras of a scene."""

    def __init__(self, physics: Physics, resolution: tuple[int, int]) -> None:
        self.physics = physics
        height, width = resolution
        try:
            self._renderer = mujoco.Renderer(physics.model, height=height, width=width)
        except mujoco.FatalError as err:
            raise RuntimeError(
                f"offscreen rendering unavailable ({err}); on a headless machine set MUJOCO_GL=egl, or import "
                "sim before mujoco (MuJoCo picks its GL backend at import). cameras=() runs without rendering."
            ) from err

    def render(self, camera: str) -> np.ndarray:
        """uint8[H, W, 3] image of the current state seen from ``camera``."""
        self._renderer.update_scene(self.physics.data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()
