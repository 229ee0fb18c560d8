"""Shared helpers of the app's tests (pytest-qt under ``QT_QPA_PLATFORM=offscreen``)."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from dresscapture.sim.render import OrbitCamera

#: A small scene of our own for the 3-D view's tests: a floor, a box and a capsule "arm".
SMALL_SCENE = """
<mujoco>
  <visual><global offwidth="1280" offheight="960"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom type="box" pos="0 0 0.3" size="0.2 0.2 0.3" rgba="0.2 0.4 0.8 1"/>
    <geom type="capsule" fromto="0.3 0 0.6 0.6 0.2 0.7" size="0.04" rgba="0.9 0.6 0.4 1"/>
  </worldbody>
</mujoco>
"""


class SmallSceneRenderer:
    """Renders :data:`SMALL_SCENE` with MuJoCo's own offscreen renderer (made in the worker)."""

    def __init__(self, width: int = 320, height: int = 240) -> None:
        self.model = mujoco.MjModel.from_xml_string(SMALL_SCENE)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.cameras: list[OrbitCamera] = []

    def render(self, camera: OrbitCamera) -> NDArray[np.uint8]:
        self.cameras.append(camera)
        cam = mujoco.MjvCamera()
        cam.azimuth = camera.azimuth
        cam.elevation = camera.elevation
        cam.distance = camera.distance
        cam.lookat[:] = camera.lookat
        self.renderer.update_scene(self.data, camera=cam)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()
