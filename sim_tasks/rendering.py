"""Offscreen camera rendering with settings that are cheap in software (EGL on llvmpipe) rendering.

Renderers left open (an env dropped without ``close()``) are closed at interpreter exit, before EGL's own
exit hook terminates the display: otherwise ``mujoco.Renderer.__del__`` runs during the interpreter's
teardown, after ``eglTerminate``, and prints an ``EGLError`` traceback.
"""

from __future__ import annotations

import atexit
import os
import weakref

# Headless default; a user's explicit MUJOCO_GL (e.g. osmesa, glfw) wins. MuJoCo reads it when it is first
# imported, so ``sim_tasks/__init__`` sets the same default before anything imports mujoco; this line
# covers importing this module on its own.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

#: renderers not closed yet (weak: a dropped renderer is freed by the garbage collector as usual)
_OPEN: weakref.WeakSet[CameraRenderer] = weakref.WeakSet()
_exit_hook_registered = False


def _close_open_renderers() -> None:
    for renderer in list(_OPEN):
        renderer.close()


def _track(renderer: CameraRenderer) -> None:
    global _exit_hook_registered
    _OPEN.add(renderer)
    if not _exit_hook_registered:
        # Registered after the first GL context exists, hence after mujoco's EGL module registered its
        # eglTerminate hook: atexit runs hooks last-in first-out, so the renderers close first.
        atexit.register(_close_open_renderers)
        _exit_hook_registered = True


class CameraRenderer:
    """Renders named cameras of one model at one resolution; only the cameras asked for are drawn.

    ``depth=True`` renders depth images (float32, metres) instead of colour; the model's multisampling and
    the scene's effect flags are then left as they are (they cost nothing a depth image sees).
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, depth: bool = False) -> None:
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        # The offscreen buffer must hold the image; multisampling off is the biggest software-render win.
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        if not depth:
            model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        if depth:
            self._renderer.enable_depth_rendering()
        else:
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
        _track(self)

    def render(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """An (H, W, 3) uint8 image from ``camera`` (with ``depth``: an (H, W) float32 depth image, m)."""
        self._renderer.update_scene(data, camera=camera, scene_option=self._option)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        self._renderer.close()
        _OPEN.discard(self)
