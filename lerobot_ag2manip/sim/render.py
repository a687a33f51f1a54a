"""Offscreen rendering of named cameras: RGB, depth, segmentation and the agent mask.

Defaults suit software rendering (EGL on llvmpipe here): shadows and multisampling off, which the project
measured 30-50x faster than MuJoCo's defaults. Both stay configurable.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from lerobot_ag2manip.sim.scene import AGENT_GROUP


@dataclass
class RenderSettings:
    """How images are rendered.

    Attributes:
        height: image height in pixels.
        width: image width in pixels.
        shadows: render shadows (slow in software rendering).
        multisamples: MSAA samples; 0 turns anti-aliasing off.
    """

    height: int = 128
    width: int = 128
    shadows: bool = False
    multisamples: int = 0

    def __post_init__(self):
        for name in ("height", "width"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 16 or value > 2048:
                raise ValueError(f"image {name}={value!r}: expected an integer between 16 and 2048 pixels")
        if self.multisamples < 0:
            raise ValueError(f"multisamples={self.multisamples}: expected >= 0")


class CameraRenderer:
    """Renders the scene's named cameras; one offscreen context, re-used for every camera and mode."""

    def __init__(self, model: mujoco.MjModel, cameras: Sequence[str], settings: RenderSettings, agent_geoms):
        known = [model.camera(i).name for i in range(model.ncam)]
        for cam in cameras:
            if cam not in known:
                raise ValueError(f"unknown camera {cam!r}: this scene has {known}")
        self.cameras = list(cameras)
        self.settings = settings
        offwidth, offheight = model.vis.global_.offwidth, model.vis.global_.offheight
        if settings.width > offwidth or settings.height > offheight:
            # The framebuffer is a model setting; grow it rather than refuse a size the user asked for.
            model.vis.global_.offwidth = max(offwidth, settings.width)
            model.vis.global_.offheight = max(offheight, settings.height)
        model.vis.quality.offsamples = settings.multisamples
        self._model = model
        self._renderer = mujoco.Renderer(model, height=settings.height, width=settings.width)
        self._option = mujoco.MjvOption()
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = settings.shadows
        self._hidden_option = mujoco.MjvOption()
        self._hidden_option.geomgroup[AGENT_GROUP] = 0
        # Segmentation gives geom ids; this table turns them into the agent mask in one lookup.
        self._is_agent_geom = np.zeros(model.ngeom + 1, dtype=bool)
        self._is_agent_geom[np.asarray(agent_geoms, dtype=int)] = True

    def _update(self, data: mujoco.MjData, camera: str, hide_agent: bool) -> None:
        option = self._hidden_option if hide_agent else self._option
        self._renderer.update_scene(data, camera=camera, scene_option=option)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows

    def rgb(self, data: mujoco.MjData, camera: str, hide_agent: bool = False) -> np.ndarray:
        """(H, W, 3) uint8."""
        self._update(data, camera, hide_agent)
        return self._renderer.render()

    def depth(self, data: mujoco.MjData, camera: str, hide_agent: bool = False) -> np.ndarray:
        """(H, W) float32 metres along the optical axis."""
        self._renderer.enable_depth_rendering()
        try:
            self._update(data, camera, hide_agent)
            return self._renderer.render().astype(np.float32)
        finally:
            self._renderer.disable_depth_rendering()

    def segmentation(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """(H, W) int32 geom id per pixel, -1 where no geom is seen."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._update(data, camera, hide_agent=False)
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        return geom_ids(seg)

    def agent_mask(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """(H, W) bool: True on every pixel of the agent."""
        return self._is_agent_geom[self.segmentation(data, camera)]  # id -1 indexes the False sentinel

    def close(self) -> None:
        self._renderer.close()


_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: numpy compares a pybind enum pixel by pixel in Python


def geom_ids(segmentation: np.ndarray) -> np.ndarray:
    """(H, W, 2) segmentation render (object id, object type) -> (H, W) int32 geom id, -1 where no geom."""
    ids = segmentation[..., 0].astype(np.int32)
    ids[segmentation[..., 1] != _GEOM] = -1
    return ids
