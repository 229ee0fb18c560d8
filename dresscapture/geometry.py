"""The spherical dressing frame around a person's arm.

From the wrist, elbow and shoulder keypoints (world frame W, metres) the paper builds a Cartesian
frame {O} and spherical coordinates on it:

* ``v_fore = P_wrist - P_elbow``, ``v_upper = P_shoulder - P_elbow``, ``v_arm = v_fore x v_upper``
* elbow angle ``psi = angle(v_fore, v_upper)`` (radians)
* origin ``O``: the foot of the perpendicular from ``P_elbow`` to the segment ``P_wrist P_shoulder``
* axes ``x = (P_elbow - O)/|.|``, ``z = v_arm/|v_arm|``, ``y = z x x``
* ``r = |p|``, ``theta = arccos(z/r)`` in ``[0, pi]``, ``phi = atan2(y, x)`` in ``[-pi, pi)``

Along a dressing path ``phi`` falls from about ``+pi/2`` at the wrist through 0 at the elbow to
about ``-pi/2`` at the shoulder.

Degenerate keypoints (NaN/inf, coincident points, a straight arm) raise :class:`GeometryError`
with a message an operator can act on; a frame is never built with NaNs in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import GeometryError

FloatArray = NDArray[np.float64]

#: The person's arm keypoints, in the order the functions here take them.
KEYPOINT_NAMES = ("wrist", "elbow", "shoulder")

#: Shortest accepted forearm or upper-arm length between keypoints, metres. Two keypoints closer
#: than this were almost certainly captured twice at the same place.
MIN_SEGMENT_LENGTH = 0.02

#: How close to straight (or fully folded) the elbow may be, radians. Within this margin of 0 or
#: pi the arm plane, and with it the frame, is not defined by the measurements.
MIN_BEND = np.deg2rad(1.0)


def _as_point(value: ArrayLike, name: str) -> FloatArray:
    point = np.asarray(value, dtype=np.float64)
    if point.shape != (3,):
        raise GeometryError(
            f"{name} must be a point of shape (3,), got an array of shape {point.shape}"
        )
    if not np.all(np.isfinite(point)):
        raise GeometryError(
            f"{name} keypoint {point.tolist()} is not finite (NaN or inf); capture it again"
        )
    return point


def _as_points(value: ArrayLike, name: str, width: int = 3) -> tuple[FloatArray, bool]:
    """Return ``value`` as an ``(N, width)`` array and whether the input was a single row."""
    points = np.asarray(value, dtype=np.float64)
    single = points.ndim == 1
    points = np.atleast_2d(points)
    if points.ndim != 2 or points.shape[1] != width:
        raise GeometryError(
            f"{name} must have shape (N, {width}) or ({width},), got {np.shape(value)}"
        )
    if not np.all(np.isfinite(points)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(points), axis=1))[0])
        raise GeometryError(f"{name} row {bad} is not finite: {points[bad].tolist()}")
    return points, single


def _arm_vectors(
    wrist: ArrayLike, elbow: ArrayLike, shoulder: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Validated keypoints and the two arm segments ``(w, e, s, v_fore, v_upper)``."""
    w = _as_point(wrist, "wrist")
    e = _as_point(elbow, "elbow")
    s = _as_point(shoulder, "shoulder")
    v_fore = w - e
    v_upper = s - e
    for name, vec in (("wrist and elbow", v_fore), ("shoulder and elbow", v_upper)):
        length = float(np.linalg.norm(vec))
        if length < MIN_SEGMENT_LENGTH:
            raise GeometryError(
                f"the {name} keypoints are {length * 1000:.1f} mm apart (at least "
                f"{MIN_SEGMENT_LENGTH * 1000:.0f} mm expected); they look like the same point "
                "captured twice — capture them again"
            )
    return w, e, s, v_fore, v_upper


def _angle(a: FloatArray, b: FloatArray) -> float:
    # atan2 of |a x b| and a.b is accurate at every angle, unlike arccos near 0 and pi.
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def elbow_angle(wrist: ArrayLike, elbow: ArrayLike, shoulder: ArrayLike) -> float:
    """Elbow angle ``psi`` between forearm and upper arm, radians in ``[0, pi]``.

    Parameters
    ----------
    wrist, elbow, shoulder : array-like, shape (3,)
        Keypoints in world coordinates, metres.

    Raises
    ------
    GeometryError
        If a keypoint is not finite or two keypoints coincide.
    """
    _, _, _, v_fore, v_upper = _arm_vectors(wrist, elbow, shoulder)
    return _angle(v_fore, v_upper)


@dataclass(frozen=True)
class DressingFrame:
    """The paper's spherical dressing frame {O} for one static arm posture.

    Build it with :meth:`from_keypoints`; the constructor only stores already-validated values.

    Attributes
    ----------
    wrist, elbow, shoulder : ndarray, shape (3,)
        The keypoints it was built from, world frame, metres.
    psi : float
        Elbow angle, radians.
    origin : ndarray, shape (3,)
        ``O`` in world coordinates.
    rotation : ndarray, shape (3, 3)
        Columns are the frame's x, y, z axes expressed in world, so
        ``p_world = origin + rotation @ p_frame``.
    """

    wrist: FloatArray
    elbow: FloatArray
    shoulder: FloatArray
    psi: float
    origin: FloatArray
    rotation: FloatArray

    @classmethod
    def from_keypoints(
        cls, wrist: ArrayLike, elbow: ArrayLike, shoulder: ArrayLike
    ) -> DressingFrame:
        """Build the frame from the three arm keypoints.

        Parameters
        ----------
        wrist, elbow, shoulder : array-like, shape (3,)
            World coordinates, metres.

        Raises
        ------
        GeometryError
            On NaN/inf, coincident keypoints, or an elbow within 1 degree of straight (or of
            fully folded), where the arm plane is not defined.
        """
        w, e, s, v_fore, v_upper = _arm_vectors(wrist, elbow, shoulder)
        psi = _angle(v_fore, v_upper)
        if psi > np.pi - MIN_BEND or psi < MIN_BEND:
            raise GeometryError(
                f"the keypoints are (nearly) collinear: elbow angle {np.rad2deg(psi):.2f} deg; "
                f"the dressing frame needs the elbow bent by at least {np.rad2deg(MIN_BEND):.0f} "
                "deg — check that wrist, elbow and shoulder were captured at the right places"
            )
        v_arm = np.cross(v_fore, v_upper)
        segment = s - w
        # Closest point to the elbow on the segment wrist -> shoulder. For the obtuse elbow angles
        # of a dressing posture this is the foot of the perpendicular; clamping only matters for a
        # sharply bent arm whose foot would fall outside the segment.
        t = float(np.clip(np.dot(e - w, segment) / np.dot(segment, segment), 0.0, 1.0))
        origin = w + t * segment
        x_axis = e - origin
        x_axis /= np.linalg.norm(x_axis)
        z_axis = v_arm / np.linalg.norm(v_arm)
        y_axis = np.cross(z_axis, x_axis)
        rotation = np.column_stack([x_axis, y_axis, z_axis])
        for array in (w, e, s, origin, rotation):
            array.setflags(write=False)
        return cls(wrist=w, elbow=e, shoulder=s, psi=psi, origin=origin, rotation=rotation)

    @property
    def v_upper(self) -> FloatArray:
        """Upper-arm vector ``P_shoulder - P_elbow``, shape (3,)."""
        return self.shoulder - self.elbow

    @property
    def v_fore(self) -> FloatArray:
        """Forearm vector ``P_wrist - P_elbow``, shape (3,)."""
        return self.wrist - self.elbow

    def transform_world_to_frame(self, points: ArrayLike) -> FloatArray:
        """World points → Cartesian coordinates in {O}; shape (N, 3) or (3,) as given."""
        p, single = _as_points(points, "points")
        local = (p - self.origin) @ self.rotation
        return local[0] if single else local

    def transform_frame_to_world(self, points: ArrayLike) -> FloatArray:
        """Cartesian coordinates in {O} → world points; shape (N, 3) or (3,) as given."""
        p, single = _as_points(points, "points")
        world = p @ self.rotation.T + self.origin
        return world[0] if single else world

    def to_spherical(self, points: ArrayLike) -> FloatArray:
        """World points → spherical coordinates.

        Parameters
        ----------
        points : array-like, shape (N, 3) or (3,)
            World coordinates, metres.

        Returns
        -------
        ndarray, shape (N, 3) or (3,)
            Columns ``r`` (m), ``theta`` in ``[0, pi]``, ``phi`` in ``[-pi, pi)`` (radians).
            At the origin itself ``theta = phi = 0``.
        """
        p, single = _as_points(points, "points")
        local = (p - self.origin) @ self.rotation
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        rho = np.hypot(x, y)
        r = np.hypot(rho, z)
        theta = np.arctan2(rho, z)  # equals arccos(z / r), accurate near the poles
        phi = np.arctan2(y, x)
        phi[phi >= np.pi] -= 2.0 * np.pi  # atan2 returns (-pi, pi]; the paper uses [-pi, pi)
        rtp = np.column_stack([r, theta, phi])
        return rtp[0] if single else rtp

    def from_spherical(self, rtp: ArrayLike) -> FloatArray:
        """Spherical coordinates (columns ``r, theta, phi``) → world points.

        Parameters
        ----------
        rtp : array-like, shape (N, 3) or (3,)
            ``r`` in metres (non-negative), angles in radians.

        Returns
        -------
        ndarray, shape (N, 3) or (3,)
            World coordinates, metres.
        """
        values, single = _as_points(rtp, "spherical coordinates")
        r, theta, phi = values[:, 0], values[:, 1], values[:, 2]
        if np.any(r < 0):
            bad = int(np.flatnonzero(r < 0)[0])
            raise GeometryError(f"spherical coordinates row {bad} has a negative radius {r[bad]}")
        sin_theta = np.sin(theta)
        local = np.column_stack(
            [r * sin_theta * np.cos(phi), r * sin_theta * np.sin(phi), r * np.cos(theta)]
        )
        world = local @ self.rotation.T + self.origin
        return world[0] if single else world


def closest_on_segments(
    points: FloatArray, start: FloatArray, step: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each point's closest point on each segment ``start`` to ``start + step``.

    ``points`` is (..., K, D), ``start`` and ``step`` (..., S, D) with the same leading axes
    (D = 3 for positions, 7 for joint positions).
    Returns the position along each segment (..., K, S) in [0, 1], the closest points
    (..., K, S, D) and their distances (..., K, S).
    """
    length2 = np.maximum(np.einsum("...si,...si->...s", step, step), 1e-18)  # (..., S)
    rel = points[..., :, None, :] - start[..., None, :, :]  # (..., K, S, D)
    u = np.clip(np.einsum("...ksi,...si->...ks", rel, step) / length2[..., None, :], 0.0, 1.0)
    closest = start[..., None, :, :] + u[..., None] * step[..., None, :, :]
    return u, closest, np.linalg.norm(points[..., :, None, :] - closest, axis=-1)
