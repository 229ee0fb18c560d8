"""The garment of the twin: an armscye ring with a short sleeve, as one MuJoCo flex.

Construction (``flexcomp type="direct" dim="1"``): the armscye is a ring of ``ring_points``
points; ``sleeve_rings`` further rings follow it over ``sleeve_length`` towards the cuff,
tapering to ``sleeve_taper`` of the armscye's circumference, each point joined to its ring
neighbours and to the point below it. Every edge is a hard equality constraint (time constant
two steps, impedance 0.99–0.999), so the opening keeps its circumference under load; contacts with
the subject's arm are equally stiff, so a jammed ring is held by the arm instead of being pulled
through it. The cloth slides on the arm with Coulomb friction (the flex has contact priority, so
its friction is the fabric-on-skin coefficient).

Nothing here knows how an experiment is run: the garment is held at two opposite points of the
armscye — grasp point 0 on the side the arm-plane normal points to (arm 0's side), grasp point 1
opposite (arm 1's side) — by whichever gripper grasps them (:mod:`dresscapture.sim.twin`).

Fall-off is decided topologically: the garment is on the arm while the armscye ring links the
arm's centre line (:func:`encircles`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.sim.subject import SceneConfigError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class GarmentSpec:
    """Physical description of a garment.

    Attributes
    ----------
    name : str
        ``"tight"`` or ``"loose"`` for the paper's garments, free text otherwise.
    armscye_circumference : float
        Circumference of the opening, m (the paper: tight 0.45, loose 0.55).
    ring_points : int
        Points on the armscye ring (even: the grasp points are opposite each other).
    sleeve_rings, sleeve_length, sleeve_taper : int, float, float
        Rings of sleeve below the armscye, the length they span (m) and the circumference of
        the last one as a fraction of the armscye's.
    mass : float
        Mass of the modelled cloth (its weight), kg.
    inertia_scale : float
        The cloth points carry this multiple of ``mass`` as inertia, with gravity compensating
        the excess so the garment weighs ``mass``. Light points make MuJoCo's hard constraints
        compliant in force terms (a constraint's give under load scales with the inverse mass
        it acts on): at 0.1 kg the armscye stretched 20–40 % locally under a 20 N pull, at three
        times the inertia under 3 %.
    friction : float
        Coulomb friction coefficient of the fabric on skin (0.3–0.6 is typical of knitted
        fabric on dry skin). The twin's findings hold in a window around the default; see the
        README's sensitivity table.
    thickness : float
        Collision radius of the cloth's edges, m.
    """

    name: str
    armscye_circumference: float
    ring_points: int = 24
    sleeve_rings: int = 3
    sleeve_length: float = 0.20
    sleeve_taper: float = 0.85
    mass: float = 0.10
    inertia_scale: float = 3.0
    friction: float = 0.45
    thickness: float = 0.004

    def __post_init__(self) -> None:
        if not 0.20 <= self.armscye_circumference <= 1.0:
            raise SceneConfigError(
                f"armscye circumference {self.armscye_circumference} m is outside 0.20–1.0 m"
            )
        if self.ring_points < 8 or self.ring_points % 2:
            raise SceneConfigError("ring_points must be an even number of at least 8")
        if self.sleeve_rings < 0 or not 0.0 <= self.sleeve_length <= 0.6:
            raise SceneConfigError("sleeve_rings must be >= 0 and sleeve_length in 0–0.6 m")
        if not 0.3 <= self.sleeve_taper <= 1.5:
            raise SceneConfigError("sleeve_taper must lie in 0.3–1.5")
        if self.inertia_scale < 1.0:
            raise SceneConfigError("inertia_scale must be at least 1")
        for name in ("mass", "friction", "thickness"):
            if not getattr(self, name) > 0:
                raise SceneConfigError(f"{name} must be positive")

    @classmethod
    def tight(cls) -> GarmentSpec:
        """The paper's tight long-sleeve shirt: a 45 cm armscye."""
        return cls(name="tight", armscye_circumference=0.45)

    @classmethod
    def loose(cls) -> GarmentSpec:
        """The paper's loose garment: a 55 cm armscye."""
        return cls(name="loose", armscye_circumference=0.55)

    @classmethod
    def named(cls, name: str) -> GarmentSpec:
        """``"tight"`` or ``"loose"``."""
        if name == "tight":
            return cls.tight()
        if name == "loose":
            return cls.loose()
        raise SceneConfigError(f"unknown garment {name!r}; choose 'tight' or 'loose'")

    @property
    def n_points(self) -> int:
        """Total number of cloth points."""
        return self.ring_points * (1 + self.sleeve_rings)

    @property
    def grasp_points(self) -> tuple[int, int]:
        """Indices of the two grasp points on the armscye (arm 0's, arm 1's)."""
        return 0, self.ring_points // 2


@dataclass(frozen=True)
class GarmentLayout:
    """Where the cloth points start and how they are joined.

    Attributes
    ----------
    points : ndarray, shape (N, 3)
        Initial positions in world, m; the first ``ring_points`` are the armscye.
    edges : ndarray, shape (E, 2)
        Point index pairs.
    """

    points: FloatArray
    edges: IntArray


def layout(spec: GarmentSpec, centre: ArrayLike, axis: ArrayLike, side: ArrayLike) -> GarmentLayout:
    """Lay the garment out around an arm.

    Parameters
    ----------
    centre : array-like, shape (3,)
        Centre of the armscye ring, m.
    axis : array-like, shape (3,)
        Direction from the armscye towards the cuff (the sleeve extends along it).
    side : array-like, shape (3,)
        Direction from the centre to grasp point 0; made perpendicular to ``axis``.
    """
    c = np.asarray(centre, dtype=np.float64)
    ax = np.asarray(axis, dtype=np.float64)
    ax = ax / np.linalg.norm(ax)
    e1 = np.asarray(side, dtype=np.float64)
    e1 = e1 - np.dot(e1, ax) * ax
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ax, e1)
    n, rings = spec.ring_points, spec.sleeve_rings + 1
    radius = spec.armscye_circumference / (2 * np.pi)
    angles = 2 * np.pi * np.arange(n) / n
    points = []
    for j in range(rings):
        frac = j / max(rings - 1, 1)
        scale = 1.0 + (spec.sleeve_taper - 1.0) * frac
        ring_centre = c + ax * spec.sleeve_length * frac
        points.append(
            ring_centre
            + radius * scale * (np.outer(np.cos(angles), e1) + np.outer(np.sin(angles), e2))
        )
    edges = []
    for j in range(rings):
        for i in range(n):
            edges.append((j * n + i, j * n + (i + 1) % n))
            if j + 1 < rings:
                edges.append((j * n + i, (j + 1) * n + i))
    return GarmentLayout(points=np.concatenate(points), edges=np.array(edges, dtype=np.int64))


def flexcomp_xml(spec: GarmentSpec, garment_layout: GarmentLayout, name: str = "cloth") -> str:
    """An MJCF document holding the garment as one flexcomp (attach it into a scene)."""
    point = " ".join(f"{v:.6f}" for v in garment_layout.points.ravel())
    element = " ".join(f"{a} {b}" for a, b in garment_layout.edges)
    stiff = 'solref="0.004 1" solimp="0.99 0.999 0.001"'
    mu = spec.friction
    inertia = spec.mass * spec.inertia_scale
    return f"""<mujoco>
  <worldbody>
    <flexcomp name="{name}" type="direct" dim="1" radius="{spec.thickness}" mass="{inertia}"
              point="{point}" element="{element}" rgba="0.16 0.36 0.78 1">
      <edge equality="true" {stiff} damping="0.01"/>
      <contact condim="3" priority="1" friction="{mu} 0.005 0.0001" {stiff}
               selfcollide="none" contype="2" conaffinity="1"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


def circumference(ring: ArrayLike) -> float:
    """Length of the closed polygon through ``ring`` (M, 3), m."""
    pts = np.asarray(ring, dtype=np.float64)
    return float(np.sum(np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)))


def linking_number(ring: ArrayLike, line: ArrayLike) -> int:
    """Signed number of times the polyline ``line`` (K, 3) passes through the closed ``ring``.

    The ring (M, 3) is spanned by the fan of triangles from its centroid; each segment of the
    polyline crossing a triangle counts ±1 by direction. With both ends of the line outside the
    ring's convex hull this is the linking number of the ring with the line closed far away.
    """
    pts = np.asarray(ring, dtype=np.float64)
    path = np.asarray(line, dtype=np.float64)
    centroid = pts.mean(axis=0)
    e1 = pts - centroid
    e2 = np.roll(pts, -1, axis=0) - centroid
    normals = np.cross(e1, e2)
    total = 0
    for p, q in itertools.pairwise(path):
        # Segment p -> q against every fan triangle (centroid, b_i, b_i+1) at once:
        # solve p + t (q - p) = centroid + u e1 + v e2 by Cramer's rule.
        d = q - p
        det = -(normals @ d)
        ok = np.abs(det) > 1e-15
        det = np.where(ok, det, 1.0)
        s = p - centroid
        t = (normals @ s) / det
        u = -(np.cross(s, e2) @ d) / det
        v = -(np.cross(e1, s) @ d) / det
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t < 1)
        total += int(np.sum(np.sign(normals[hit] @ d)))
    return total


def encircles(ring: ArrayLike, line: ArrayLike) -> bool:
    """True when the ring (M, 3) goes around the polyline (K, 3) exactly once."""
    return abs(linking_number(ring, line)) == 1
