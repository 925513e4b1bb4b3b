"""Offscreen rendering with ``mujoco.Renderer`` (headless with ``MUJOCO_GL=egl``)."""

from __future__ import annotations

import mujoco
import numpy as np


class OffscreenRenderer:
    """Renders ``rgb_array`` frames from a named camera; the GL context is made on first use."""

    def __init__(self, model: mujoco.MjModel, width: int = 320, height: int = 240, camera: str | int = -1):
        self.model, self.width, self.height, self.camera = model, width, height, camera
        self._renderer: mujoco.Renderer | None = None
        self.option = mujoco.MjvOption()
        self.option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False  # rays would hide the maze

    def render(self, data: mujoco.MjData) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(data, camera=self.camera, scene_option=self.option)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def gl_available() -> bool:
    """True when an offscreen GL context can be made (tests skip rendering otherwise)."""
    try:
        ctx = mujoco.GLContext(16, 16)
        ctx.make_current()
        ctx.free()
        return True
    except Exception:  # no EGL/OSMesa/display: mujoco raises several kinds of error here
        return False
