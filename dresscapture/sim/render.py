"""Offscreen rendering of the twin, with an orbit camera, off the physics thread.

MuJoCo renders through OpenGL; without a display set ``MUJOCO_GL=osmesa`` (software, no GPU
needed; the test command does) or ``MUJOCO_GL=egl``. Measured here (``benchmarks/bench_sim.py``,
2 cores): 7.8 frames/s at 640×480 for render alone under OSMesa, 7.1 for step + render — 0.2
while MuJoCo drew the garment's springs as coils — so render when a display needs a frame,
never every step.

The renderer owns its own ``MjData``: it draws a :class:`~dresscapture.sim.twin.TwinSnapshot`
(``SimBackend.snapshot()``), so it never touches the simulation's state. Close it explicitly
(or use it as a context manager) — the GL context is not freed by the garbage collector reliably.

Example::

    with Renderer(robot.scene.model, width=640, height=480) as renderer:
        renderer.camera = OrbitCamera(azimuth=200.0, elevation=-20.0, distance=1.6)
        image = renderer.render(robot.snapshot())      # (480, 640, 3) uint8
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import DresscaptureError
from dresscapture.sim.twin import TwinSnapshot


class RenderError(DresscaptureError):
    """Offscreen rendering is unavailable (no OpenGL backend) or was used after close()."""


@dataclass(frozen=True)
class OrbitCamera:
    """A camera orbiting a point: degrees for the angles (they are shown to people), metres.

    Attributes
    ----------
    azimuth, elevation : float
        Direction the camera looks from, degrees (elevation negative looks down).
    distance : float
        From the look-at point, m.
    lookat : tuple of float
        The orbited point, world, m.
    """

    azimuth: float = 215.0
    elevation: float = -22.0
    distance: float = 1.9
    lookat: tuple[float, float, float] = (0.2, 0.0, 1.0)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.distance) and self.distance > 0.05):
            raise RenderError("camera distance must be a finite number above 0.05 m")
        if not -90.0 <= self.elevation <= 90.0 or not np.isfinite(self.azimuth):
            raise RenderError("camera elevation must lie in -90..90 deg, azimuth finite")
        if len(self.lookat) != 3 or not np.all(np.isfinite(self.lookat)):
            raise RenderError("camera lookat must be 3 finite numbers")

    def orbit(
        self, d_azimuth: float = 0.0, d_elevation: float = 0.0, zoom: float = 1.0
    ) -> OrbitCamera:
        """This camera turned by the given degrees and zoomed by a factor (>1 moves closer)."""
        return OrbitCamera(
            azimuth=(self.azimuth + d_azimuth) % 360.0,
            elevation=float(np.clip(self.elevation + d_elevation, -89.0, 89.0)),
            distance=float(np.clip(self.distance / zoom, 0.2, 10.0)),
            lookat=self.lookat,
        )


@dataclass
class Renderer:
    """Renders snapshots of one scene's model offscreen into RGB arrays."""

    model: object
    width: int = 640
    height: int = 480
    camera: OrbitCamera = field(default_factory=OrbitCamera)

    def __post_init__(self) -> None:
        import mujoco

        if not (16 <= self.width <= 1280 and 16 <= self.height <= 960):
            raise RenderError("render size must be within 16×16 and 1280×960 pixels")
        self._mujoco = mujoco
        self._data = mujoco.MjData(self.model)
        try:
            self._renderer: object | None = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as error:  # the GL backend failed to initialise
            backend = os.environ.get("MUJOCO_GL", "(unset)")
            raise RenderError(
                f"offscreen rendering is unavailable (MUJOCO_GL={backend}): {error}; set "
                "MUJOCO_GL=osmesa (install libosmesa6) or MUJOCO_GL=egl"
            ) from error
        self._camera = mujoco.MjvCamera()
        # The garment's springs are tendons, and MuJoCo draws a tendon with a spring as a coil of
        # capsules: about 7,800 of them for the shirt's 360 springs, which took 1.2 s a frame at
        # 640x480 under OSMesa against 0.05 s without them. Each spring is drawn as one line
        # between its two cloth points instead (the rings are the flex's own edges).
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = False
        model = self.model
        ends = []
        for tendon in range(model.ntendon):  # type: ignore[attr-defined]
            first = model.tendon_adr[tendon]  # type: ignore[attr-defined]
            count = model.tendon_num[tendon]  # type: ignore[attr-defined]
            types = model.wrap_type[first : first + count]  # type: ignore[attr-defined]
            if count == 2 and np.all(types == mujoco.mjtWrap.mjWRAP_SITE):
                ends.append(model.wrap_objid[first : first + 2])  # type: ignore[attr-defined]
        self._spring_sites = np.array(ends, dtype=np.int64).reshape(-1, 2)
        self._spring_rgba = (
            np.asarray(model.tendon_rgba, dtype=np.float32)  # type: ignore[attr-defined]
            if model.ntendon  # type: ignore[attr-defined]
            else np.zeros((0, 4), np.float32)
        )

    def _add_springs(self) -> None:
        """One line per garment spring into the scene, after ``update_scene``."""
        mujoco = self._mujoco
        scene = self._renderer._scene  # type: ignore[union-attr]
        xpos = self._data.site_xpos
        rgba = self._spring_rgba[0] if len(self._spring_rgba) else np.ones(4, np.float32)
        for a, b in self._spring_sites:
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.zeros(9), rgba
            )
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 2.0, xpos[a], xpos[b])
            scene.ngeom += 1

    def render(self, snapshot: TwinSnapshot) -> NDArray[np.uint8]:
        """The scene at ``snapshot`` seen from :attr:`camera`, shape (height, width, 3)."""
        if self._renderer is None:
            raise RenderError("this renderer was closed; create a new one")
        mujoco = self._mujoco
        self._data.qpos[:] = snapshot.qpos
        self._data.time = snapshot.time
        mujoco.mj_fwdPosition(self.model, self._data)
        cam = self._camera
        cam.azimuth = self.camera.azimuth
        cam.elevation = self.camera.elevation
        cam.distance = self.camera.distance
        cam.lookat[:] = self.camera.lookat
        self._renderer.update_scene(  # type: ignore[attr-defined]
            self._data, camera=cam, scene_option=self._option
        )
        self._add_springs()
        return np.asarray(self._renderer.render())  # type: ignore[attr-defined]

    def close(self) -> None:
        """Free the GL context. Safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()  # type: ignore[attr-defined]
            self._renderer = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
