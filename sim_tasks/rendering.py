"""Offscreen camera rendering with settings that are cheap in software (EGL on llvmpipe) rendering."""

from __future__ import annotations

import os

import mujoco
import numpy as np

# Headless default; a user's explicit MUJOCO_GL (e.g. osmesa, glfw) wins.
os.environ.setdefault("MUJOCO_GL", "egl")


class CameraRenderer:
    """Renders named cameras of one model at one resolution; only the cameras asked for are drawn."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        # The offscreen buffer must hold the image; multisampling off is the biggest software-render win.
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        flags = self._renderer.scene.flags
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
            mujoco.mjtRndFlag.mjRND_FOG,
            mujoco.mjtRndFlag.mjRND_HAZE,
        ):
            flags[flag] = 0
        self._option = mujoco.MjvOption()
        # Site and tendon overlays are debugging aids; skip them.
        self._option.sitegroup[:] = 0
        self.height, self.width = height, width

    def render(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """An (H, W, 3) uint8 image from ``camera``."""
        self._renderer.update_scene(data, camera=camera, scene_option=self._option)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()
