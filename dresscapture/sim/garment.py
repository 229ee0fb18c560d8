"""The twin's garments, cut from one knit fabric: a long-sleeve shirt and a sleeveless vest.

Both are a mesh of rings of ``ring_points`` points each. Ring 0 is the armscye; the others are
the rest of the garment around it:

* the tight **long-sleeve shirt** (armscye 45 cm): ``sleeve_rings`` rings of sleeve behind the
  armscye over ``sleeve_length`` — the upper arm and the forearm of the paper's subject, so the
  cuff reaches the wrist when the armscye reaches the shoulder — tapering to the cuff's
  ``cuff_circumference``;
* the loose **sleeveless vest** (armscye 55 cm): no sleeve; ``body_rings`` rings of the vest's
  body around the armhole, out to ``body_width`` from it.

The fabric (:class:`Fabric`, constants and sources in :mod:`dresscapture.sim.physical`) is the
same for both; the garments differ only in cut. It is modelled as 1-D springs of finite stiffness
(a knit stretches by tens of percent under dressing loads): every edge stands for the strip of
fabric it spans, with the spring stiffness ``E t * width / length`` of that strip — a hoop edge
a strip one ring spacing wide (the rings at the garment's edges, armscye seam, cuff and hem,
are folded double over half a spacing), a link between rings one hoop edge wide. The points and
hoop edges are one MuJoCo flex (``flexcomp type="direct" dim="1"``), which carries the contacts
with the arm (friction the fabric's on skin; the flex has contact priority); every spring is a
spatial tendon between two points with its own stiffness (a flex has one edge stiffness only).

Springs are integrated explicitly at the twin's 2 ms step: a point of mass ``m`` with springs of
total stiffness ``k`` is stable while ``sqrt(2 k / m) dt < 2``. The cloth points therefore carry
the inertia :func:`stable_point_inertia` gives (a margin of 2 on that bound) and gravity
compensation removes the excess weight, so the garment weighs what its fabric weighs. The
dressing pull is quasi-static (the fabric's slowest spring mode, tens of ms, against a pull of
seconds), so the extra inertia does not enter the result; ``tests/test_sim_garment.py`` checks
the mesh stays bounded and the strain follows the springs.

Nothing here knows how an experiment is run: the garment is held at two opposite points of the
armscye — grasp point 0 on the side the arm-plane normal points to (arm 0's side), grasp point 1
opposite (arm 1's side) — by whichever gripper grasps them (:mod:`dresscapture.sim.twin`).

Fall-off is decided topologically: the garment is on the arm while the armscye ring links the
arm's centre line (:func:`encircles`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.sim import physical
from dresscapture.sim.subject import SceneConfigError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The physics step the garment must be stable at, s (the twin's; see scene.TIMESTEP).
STEP = 0.002
#: Margin on the explicit-spring stability bound (see the module docstring).
STABILITY_MARGIN = 2.0
#: Damping ratio of each spring on its own point mass (numerical calm, not a fabric property).
SPRING_DAMPING_RATIO = 0.3


@dataclass(frozen=True)
class Fabric:
    """The knit both garments are cut from.

    Attributes
    ----------
    friction : float
        Coulomb friction on skin.
    tensile_stiffness : float
        Membrane stiffness ``E t``, N/m (force per unit width per unit strain).
    areal_density : float
        Mass per area, kg/m².
    thickness : float
        Collision radius of the cloth's edges, m.
    """

    friction: float = physical.FABRIC_SKIN_FRICTION
    tensile_stiffness: float = physical.KNIT_TENSILE_STIFFNESS
    areal_density: float = physical.KNIT_AREAL_DENSITY
    thickness: float = 0.004

    def __post_init__(self) -> None:
        for name in ("friction", "tensile_stiffness", "areal_density", "thickness"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise SceneConfigError(f"fabric {name} must be positive, got {value}")


@dataclass(frozen=True)
class GarmentSpec:
    """The cut of a garment and its fabric.

    Attributes
    ----------
    name : str
        ``"tight"`` or ``"loose"`` for the paper's garments, free text otherwise.
    armscye_circumference : float
        Circumference of the opening, m (the paper: tight 0.45, loose 0.55).
    ring_points : int
        Points per ring (even: the grasp points are opposite each other).
    sleeve_rings, sleeve_length : int, float
        Rings of sleeve behind the armscye and the length they span, m.
    cuff_circumference : float or None
        Circumference of the last sleeve ring, m (None: as the armscye).
    body_rings, body_width : int, float
        Rings of the garment's body around the armscye, in its plane, and how far out they
        reach, m (the vest).
    fabric : Fabric
    """

    name: str
    armscye_circumference: float
    ring_points: int = 24
    sleeve_rings: int = 0
    sleeve_length: float = 0.0
    cuff_circumference: float | None = None
    body_rings: int = 0
    body_width: float = 0.0
    fabric: Fabric = field(default_factory=Fabric)

    def __post_init__(self) -> None:
        if not 0.20 <= self.armscye_circumference <= 1.0:
            raise SceneConfigError(
                f"armscye circumference {self.armscye_circumference} m is outside 0.20–1.0 m"
            )
        if self.ring_points < 8 or self.ring_points % 2:
            raise SceneConfigError("ring_points must be an even number of at least 8")
        if self.sleeve_rings < 0 or not 0.0 <= self.sleeve_length <= 0.8:
            raise SceneConfigError("sleeve_rings must be >= 0 and sleeve_length in 0–0.8 m")
        if (self.sleeve_rings > 0) != (self.sleeve_length > 0):
            raise SceneConfigError("a sleeve needs both sleeve_rings and sleeve_length")
        if self.body_rings < 0 or not 0.0 <= self.body_width <= 0.4:
            raise SceneConfigError("body_rings must be >= 0 and body_width in 0–0.4 m")
        if (self.body_rings > 0) != (self.body_width > 0):
            raise SceneConfigError("a garment body needs both body_rings and body_width")
        if self.sleeve_rings and self.body_rings:
            raise SceneConfigError("a garment has a sleeve or a body around the armscye, not both")
        if self.sleeve_rings + self.body_rings == 0:
            raise SceneConfigError("a garment needs a sleeve or a body around its armscye")
        cuff = self.cuff
        if not 0.3 * self.armscye_circumference <= cuff <= 1.5 * self.armscye_circumference:
            raise SceneConfigError("cuff_circumference must lie within 0.3–1.5 of the armscye's")
        if not isinstance(self.fabric, Fabric):
            raise SceneConfigError("fabric must be a Fabric")

    @classmethod
    def tight(cls) -> GarmentSpec:
        """The paper's tight long-sleeve shirt: a 45 cm armscye, a sleeve of the subject's arm
        length (0.30 m upper arm + 0.26 m forearm) tapering to a 27 cm cuff, 8 cm per ring."""
        return cls(
            name="tight",
            armscye_circumference=0.45,
            sleeve_rings=7,
            sleeve_length=0.56,
            cuff_circumference=0.27,
        )

    @classmethod
    def loose(cls) -> GarmentSpec:
        """The paper's loose sleeveless vest: a 55 cm armscye with 10 cm of the vest's body
        around it, no sleeve."""
        return cls(name="loose", armscye_circumference=0.55, body_rings=2, body_width=0.10)

    @classmethod
    def named(cls, name: str) -> GarmentSpec:
        """``"tight"`` or ``"loose"``."""
        if name == "tight":
            return cls.tight()
        if name == "loose":
            return cls.loose()
        raise SceneConfigError(f"unknown garment {name!r}; choose 'tight' or 'loose'")

    @property
    def cuff(self) -> float:
        """Circumference of the last sleeve ring, m."""
        if self.cuff_circumference is None:
            return self.armscye_circumference
        return self.cuff_circumference

    @property
    def rings(self) -> int:
        """Number of rings, the armscye included."""
        return 1 + self.sleeve_rings + self.body_rings

    @property
    def n_points(self) -> int:
        """Total number of cloth points."""
        return self.ring_points * self.rings

    @property
    def grasp_points(self) -> tuple[int, int]:
        """Indices of the two grasp points on the armscye (arm 0's, arm 1's)."""
        return 0, self.ring_points // 2

    @property
    def ring_spacing(self) -> float:
        """Distance between neighbouring rings, m."""
        if self.sleeve_rings:
            return self.sleeve_length / self.sleeve_rings
        return self.body_width / self.body_rings

    def side(self, grasp: int) -> IntArray:
        """Armscye points on the side of grasp point ``grasp`` (0 or 1): the quarter of the ring
        centred on it, the points a gripper's pull reaches first."""
        n = self.ring_points
        centre = self.grasp_points[grasp]
        half = n // 8
        return np.array([(centre + i) % n for i in range(-half, half + 1)], dtype=np.int64)


@dataclass(frozen=True)
class GarmentLayout:
    """Where the cloth points start, how they are joined, and what each piece of fabric weighs.

    Attributes
    ----------
    points : ndarray, shape (N, 3)
        Initial positions in world, m; the first ``ring_points`` are the armscye.
    hoops : ndarray, shape (H, 2)
        Point pairs of the rings' edges (the flex), ring by ring, armscye first.
    links : ndarray, shape (L, 2)
        Point pairs joining neighbouring rings (tendons).
    rest_lengths, link_lengths : ndarray, shape (H,) and (L,)
        Unstretched length of each hoop edge and each link as cut, m (a gathered sleeve's
        points lie closer than its links' rest lengths).
    hoop_stiffness : ndarray, shape (H,)
        Spring stiffness of each hoop edge, N/m.
    link_stiffness : ndarray, shape (L,)
        Spring stiffness of each link, N/m.
    point_mass : ndarray, shape (N,)
        Mass of the fabric each point stands for, kg.
    """

    points: FloatArray
    hoops: IntArray
    links: IntArray
    rest_lengths: FloatArray
    link_lengths: FloatArray
    hoop_stiffness: FloatArray
    link_stiffness: FloatArray
    point_mass: FloatArray


def layout(
    spec: GarmentSpec,
    centre: ArrayLike,
    axis: ArrayLike,
    side: ArrayLike,
    *,
    gather: float | None = None,
) -> GarmentLayout:
    """Lay the garment out around an arm.

    Parameters
    ----------
    centre : array-like, shape (3,)
        Centre of the armscye ring, m.
    axis : array-like, shape (3,)
        Direction from the armscye towards the cuff (the sleeve extends along it).
    side : array-like, shape (3,)
        Direction from the centre to grasp point 0; made perpendicular to ``axis``.
    gather : float, optional
        Gather the sleeve into this length behind the armscye, m, as a person gathers a sleeve
        on the hand before the arm goes through it (the paper's starting point: the arm through
        the cuff). The springs keep the cut's rest lengths; the knit does not push back when
        gathered (tension only, see :func:`dresscapture.sim.scene.build_scene`). None: laid
        out at its full length.
    """
    c = np.asarray(centre, dtype=np.float64)
    ax = np.asarray(axis, dtype=np.float64)
    ax = ax / np.linalg.norm(ax)
    e1 = np.asarray(side, dtype=np.float64)
    e1 = e1 - np.dot(e1, ax) * ax
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ax, e1)
    n = spec.ring_points
    radius = spec.armscye_circumference / (2 * np.pi)
    angles = 2 * np.pi * np.arange(n) / n
    around = np.outer(np.cos(angles), e1) + np.outer(np.sin(angles), e2)
    spacing = spec.ring_spacing
    if gather is not None and not gather > 0.0:
        raise SceneConfigError("gather must be a positive length, m")
    placed = spec.sleeve_length if gather is None else min(gather, spec.sleeve_length)
    rings, cut = [], []
    for j in range(spec.rings):
        if spec.sleeve_rings:
            frac = j / spec.sleeve_rings
            r = radius + (spec.cuff / (2 * np.pi) - radius) * frac
            rings.append(c + ax * placed * frac + r * around)
            cut.append(c + ax * spec.sleeve_length * frac + r * around)
        else:
            rings.append(c + (radius + j * spacing) * around)
            cut.append(rings[-1])
    points = np.concatenate(rings)
    cut_points = np.concatenate(cut)
    hoops = np.array(
        [(j * n + i, j * n + (i + 1) % n) for j in range(spec.rings) for i in range(n)],
        dtype=np.int64,
    )
    links = np.array(
        [(j * n + i, (j + 1) * n + i) for j in range(spec.rings - 1) for i in range(n)],
        dtype=np.int64,
    ).reshape(-1, 2)
    et = spec.fabric.tensile_stiffness
    ring_edge = np.linalg.norm(
        cut_points - np.roll(cut_points.reshape(spec.rings, n, 3), -1, axis=1).reshape(-1, 3),
        axis=1,
    )  # hoop edge from each point to the next on its ring, in ``hoops`` order
    hoop_stiffness = et * spacing / ring_edge
    # A link spans one ring spacing and stands for a strip as wide as the hoop edges at its ends.
    link_width = 0.5 * (ring_edge[links[:, 0]] + ring_edge[links[:, 1]])
    link_length = np.linalg.norm(cut_points[links[:, 1]] - cut_points[links[:, 0]], axis=1)
    link_stiffness = et * link_width / link_length
    # Each point stands for its hoop edge's length times half the spacing on either side.
    band = np.full(spec.rings, spacing)
    band[0] = band[-1] = 0.5 * spacing
    point_mass = spec.fabric.areal_density * ring_edge * np.repeat(band, n)
    return GarmentLayout(
        points=points,
        hoops=hoops,
        links=links,
        rest_lengths=np.asarray(ring_edge),
        link_lengths=np.asarray(link_length),
        hoop_stiffness=np.asarray(hoop_stiffness),
        link_stiffness=np.asarray(link_stiffness),
        point_mass=np.asarray(point_mass),
    )


def stable_point_inertia(garment_layout: GarmentLayout, step: float = STEP) -> float:
    """Inertia each cloth point needs for its springs to be stable at ``step``, kg.

    A point with springs of total stiffness ``k`` (two hoop edges, its links) and mass ``m``
    is stable under explicit integration while ``sqrt(2 k / m) step < 2``; with the margin
    :data:`STABILITY_MARGIN` this gives ``m >= 2 k step**2 * margin**2 / 4``. Never less than
    the heaviest point's own fabric mass.
    """
    lay = garment_layout
    k = np.zeros(len(lay.points))
    for edges, stiffness in ((lay.hoops, lay.hoop_stiffness), (lay.links, lay.link_stiffness)):
        np.add.at(k, edges[:, 0], stiffness)
        np.add.at(k, edges[:, 1], stiffness)
    need = 2.0 * float(k.max()) * step**2 * STABILITY_MARGIN**2 / 4.0
    return max(need, float(lay.point_mass.max()))


def spring_damping(stiffness: ArrayLike, inertia: float) -> FloatArray:
    """Damping of springs of ``stiffness`` (N/m) on points of ``inertia`` (kg), N s/m."""
    return np.asarray(2.0 * SPRING_DAMPING_RATIO * np.sqrt(np.asarray(stiffness) * inertia))


def flexcomp_xml(spec: GarmentSpec, garment_layout: GarmentLayout, name: str = "cloth") -> str:
    """An MJCF document holding the garment's points and hoop edges as one flexcomp (attach it
    into a scene; :func:`dresscapture.sim.scene.build_scene` adds the springs as tendons)."""
    lay = garment_layout
    point = " ".join(f"{v:.6f}" for v in lay.points.ravel())
    element = " ".join(f"{a} {b}" for a, b in lay.hoops)
    inertia = stable_point_inertia(lay)
    contact = 'solref="0.004 1" solimp="0.99 0.999 0.001"'
    mu = spec.fabric.friction
    return f"""<mujoco>
  <worldbody>
    <flexcomp name="{name}" type="direct" dim="1" radius="{spec.fabric.thickness}"
              mass="{inertia * len(lay.points)}" point="{point}" element="{element}"
              rgba="0.16 0.36 0.78 1">
      <edge stiffness="0" damping="0"/>
      <contact condim="3" priority="1" friction="{mu} 0.005 0.0001" {contact}
               selfcollide="none" contype="2" conaffinity="1"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


def strain(points: ArrayLike, edges: ArrayLike, rest: ArrayLike) -> FloatArray:
    """Engineering strain ``length / rest - 1`` of each edge, shape (E,).

    ``points`` (N, 3) m, ``edges`` (E, 2) point indices, ``rest`` (E,) m.
    """
    p = np.asarray(points, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64)
    length = np.linalg.norm(p[e[:, 1]] - p[e[:, 0]], axis=1)
    return np.asarray(length / np.asarray(rest, dtype=np.float64) - 1.0)


def circumference(ring: ArrayLike) -> float:
    """Length of the closed polygon through ``ring`` (M, 3), m."""
    pts = np.asarray(ring, dtype=np.float64)
    return float(np.sum(np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.cross`` over the last axis (of length 3), broadcast, without its axis handling (a
    tenth of its cost on small arrays; the same products, the same result)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def linking_number(ring: ArrayLike, line: ArrayLike) -> int:
    """Signed number of times the polyline ``line`` (K, 3) passes through the closed ``ring``.

    The ring (M, 3) is spanned by the fan of triangles from its centroid; each segment of the
    polyline crossing a triangle counts ±1 by direction. With both ends of the line outside the
    ring's convex hull this is the linking number of the ring with the line closed far away.
    The twin counts it every few control cycles (the fall-off check): every segment against
    every triangle at once.
    """
    pts = np.asarray(ring, dtype=np.float64)
    path = np.asarray(line, dtype=np.float64)
    centroid = pts.mean(axis=0)
    e1 = pts - centroid  # (M, 3): triangle i is (centroid, pts[i], pts[i + 1])
    e2 = np.roll(pts, -1, axis=0) - centroid
    normals = _cross(e1, e2)
    # Segment p -> p + d against triangle (centroid, e1, e2), (S, M) at once: solve
    # p + t d = centroid + u e1 + v e2 by Cramer's rule.
    d = np.diff(path, axis=0)  # (S, 3)
    s = path[:-1] - centroid
    along = d @ normals.T
    ok = np.abs(along) > 1e-15
    det = np.where(ok, -along, 1.0)
    t = (s @ normals.T) / det
    u = -np.einsum("smk,sk->sm", _cross(s[:, None, :], e2[None, :, :]), d) / det
    v = -np.einsum("smk,sk->sm", _cross(e1[None, :, :], s[:, None, :]), d) / det
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t < 1)
    return int(np.sum(np.sign(along[hit])))


def encircles(ring: ArrayLike, line: ArrayLike) -> bool:
    """True when the ring (M, 3) goes around the polyline (K, 3) exactly once."""
    return abs(linking_number(ring, line)) == 1
