"""Offscreen rendering of the twin, with an orbit camera, off the physics thread.

MuJoCo renders through OpenGL; without a display set ``MUJOCO_GL=osmesa`` (software, no GPU
needed; the test command does) or ``MUJOCO_GL=egl``. Measured here (``benchmarks/bench_sim.py``,
2 cores): 19.9 frames/s at 640×480 for render alone under OSMesa, 15.6 for step + render — 10.0
and 9.0 with 4× multisampling and one ``mjv_connector`` call per garment spring, 0.2 while MuJoCo
drew the springs as coils — so render when a display needs a frame, never every step.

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

#: Width of a garment spring's line, as ``mjv_connector``'s width (pixels).
SPRING_LINE_WIDTH = 2.0


def line_poses(start: NDArray[np.float64], end: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Pose of MuJoCo line geoms from ``start`` (N, 3) to ``end`` (N, 3), world, m: the rotation
    matrices (N, 3, 3) whose z axis points along each line, as ``mjv_connector`` sets
    them (``mju_quatZ2Vec``: the shortest rotation taking z onto the line), and the lengths (N,).
    """
    vec = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    length = np.linalg.norm(vec, axis=1)
    safe = np.where(length > 1e-15, length, 1.0)
    d = vec / safe[:, None]
    # Rodrigues about axis = z x d (unit), angle between z and d: cos = d_z, sin = |z x d|.
    axis = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d))])
    sin = np.linalg.norm(axis, axis=1)
    cos = d[:, 2]
    turns = (sin > 1e-15) & (length > 1e-15)
    axis[turns] /= sin[turns, None]
    outer = axis[:, :, None] * axis[:, None, :]
    skew = np.zeros((len(d), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = axis[:, 2], -axis[:, 1], axis[:, 0]
    rot = (
        cos[:, None, None] * np.eye(3)
        + (1.0 - cos)[:, None, None] * outer
        + sin[:, None, None] * skew
    )
    rot[~turns] = np.eye(3)  # along +z (or no length): no rotation
    rot[~turns & (cos < 0)] = np.diag([1.0, -1.0, -1.0])  # along -z: half a turn about x
    return rot, length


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
    multisamples: int = 0
    """Samples per pixel of the offscreen buffer's anti-aliasing (the model's
    ``vis.quality.offsamples`` for this renderer only). Off (0) by default: under OSMesa, 4 samples
    halve the frame rate for edges that look alike at this size (``benchmarks/bench_sim.py``)."""

    def __post_init__(self) -> None:
        import mujoco

        if not (16 <= self.width <= 1280 and 16 <= self.height <= 960):
            raise RenderError("render size must be within 16×16 and 1280×960 pixels")
        if self.multisamples not in (0, 2, 4, 8):
            raise RenderError(f"multisamples must be 0, 2, 4 or 8, got {self.multisamples}")
        self._mujoco = mujoco
        self._data = mujoco.MjData(self.model)
        quality = self.model.vis.quality  # type: ignore[attr-defined]
        model_samples = quality.offsamples
        quality.offsamples = self.multisamples  # read once, when the GL context is made
        try:
            self._renderer: object | None = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as error:  # the GL backend failed to initialise
            backend = os.environ.get("MUJOCO_GL", "(unset)")
            raise RenderError(
                f"offscreen rendering is unavailable (MUJOCO_GL={backend}): {error}; set "
                "MUJOCO_GL=osmesa (install libosmesa6) or MUJOCO_GL=egl"
            ) from error
        finally:
            quality.offsamples = model_samples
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
        self._slots: tuple[int, int] | None = None  # (first scene slot, count) set up
        self._slot_views: list[tuple[NDArray[np.float32], ...]] = []
        self._spring_rgba = (
            np.asarray(model.tendon_rgba, dtype=np.float32)  # type: ignore[attr-defined]
            if model.ntendon  # type: ignore[attr-defined]
            else np.zeros((0, 4), np.float32)
        )

    def _add_springs(self) -> None:
        """One line per garment spring into the scene, after ``update_scene``.

        The lines' poses are computed for every spring at once (:func:`line_poses`) and written
        into scene slots set up once, not made with ``mjv_connector`` per spring: each MuJoCo
        call lets go of the interpreter lock, and the 720 calls a frame took 4.7 ms alone but
        36 ms beside one busy Python thread (the app's 1 ms switch interval; 135 ms at
        Python's default 5 ms), each of them handing the lock to the physics or GUI thread and
        taking it back.
        """
        scene = self._renderer._scene  # type: ignore[union-attr]
        base = scene.ngeom
        count = min(len(self._spring_sites), scene.maxgeom - base)
        if count <= 0:
            return
        xpos = self._data.site_xpos
        start = xpos[self._spring_sites[:count, 0]]
        mats, lengths = line_poses(start, xpos[self._spring_sites[:count, 1]])
        if self._slots != (base, count):  # the scene's own geoms changed: set the slots again
            self._set_up_slots(scene, base, count)
        for (pos, mat, size), p, m, length in zip(
            self._slot_views, start, mats, lengths, strict=True
        ):
            pos[:] = p
            mat[:] = m
            size[2] = length
        scene.ngeom = base + count

    def _set_up_slots(self, scene: object, base: int, count: int) -> None:
        mujoco = self._mujoco
        rgba = self._spring_rgba[0] if len(self._spring_rgba) else np.ones(4, np.float32)
        size = np.array([SPRING_LINE_WIDTH, SPRING_LINE_WIDTH, 0.0])
        views: list[tuple[NDArray[np.float32], ...]] = []
        for k in range(base, base + count):
            geom = scene.geoms[k]  # type: ignore[attr-defined]
            mujoco.mjv_initGeom(
                geom, mujoco.mjtGeom.mjGEOM_LINE, size, np.zeros(3), np.eye(3).ravel(), rgba
            )
            views.append((geom.pos, geom.mat, geom.size))
        self._slot_views = views
        self._slots = (base, count)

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
