"""The paper's dressing-effectiveness indicator.

``e = ((P_armscye - P_elbow) . v_upper) / |v_upper|^2`` with ``P_armscye`` the mean of the
garment's armscye points and ``v_upper = P_shoulder - P_elbow``: 0 with the armscye at the elbow,
1 with it at the shoulder. The value is not clipped — a garment pulled past the shoulder scores
above 1, one that never reached the elbow below 0. A garment that fell off scores 0 by definition;
deciding that it fell off is the caller's job (the twin detects it from the garment state).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.errors import GeometryError
from dresscapture.geometry import MIN_SEGMENT_LENGTH


def dressing_effectiveness(
    armscye_points: ArrayLike, elbow: ArrayLike, shoulder: ArrayLike
) -> float:
    """Dressing effectiveness as a fraction (1.0 = armscye at the shoulder), unclipped.

    Parameters
    ----------
    armscye_points : array-like, shape (M, 3) or (3,)
        Points on the garment's armscye in world coordinates (metres); their mean is used.
    elbow, shoulder : array-like, shape (3,)
        Keypoints in world coordinates, metres.

    Raises
    ------
    GeometryError
        On empty or non-finite input, or coincident elbow and shoulder.
    """
    points = np.atleast_2d(np.asarray(armscye_points, dtype=np.float64))
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise GeometryError(
            f"armscye_points must have shape (M, 3) with M >= 1, got {np.shape(armscye_points)}"
        )
    e = np.asarray(elbow, dtype=np.float64)
    s = np.asarray(shoulder, dtype=np.float64)
    if e.shape != (3,) or s.shape != (3,):
        raise GeometryError(f"elbow and shoulder must have shape (3,), got {e.shape} and {s.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(e)) and np.all(np.isfinite(s))):
        raise GeometryError("armscye points, elbow and shoulder must be finite (no NaN or inf)")
    v_upper = s - e
    length_sq = float(np.dot(v_upper, v_upper))
    if length_sq < MIN_SEGMENT_LENGTH**2:
        raise GeometryError(
            f"elbow and shoulder are {np.sqrt(length_sq) * 1000:.1f} mm apart; capture them again"
        )
    armscye = points.mean(axis=0)
    return float(np.dot(armscye - e, v_upper) / length_sq)


def as_percent(effectiveness: float) -> str:
    """Format an effectiveness fraction the way reports show it, e.g. ``'93.4 %'``."""
    return f"{100.0 * effectiveness:.1f} %"
