"""Dressing effectiveness: the paper's projection ratio."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.errors import GeometryError
from dresscapture.metrics import as_percent, dressing_effectiveness

ELBOW = np.array([0.1, -0.2, 0.8])
SHOULDER = np.array([0.1, 0.1, 1.0])


def ring(center, radius=0.07, n=24):
    """A ring of points around the upper arm's axis, centred at ``center``."""
    axis = (SHOULDER - ELBOW) / np.linalg.norm(SHOULDER - ELBOW)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return center + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


@pytest.mark.parametrize("fraction", [-0.2, 0.0, 0.37, 0.93, 1.0, 1.15])
def test_ring_centred_along_the_upper_arm_scores_its_fraction(fraction):
    center = ELBOW + fraction * (SHOULDER - ELBOW)
    assert dressing_effectiveness(ring(center), ELBOW, SHOULDER) == pytest.approx(fraction)


def test_offsets_across_the_arm_do_not_count():
    across = np.cross(SHOULDER - ELBOW, [0.0, 0.0, 1.0])
    center = ELBOW + 0.5 * (SHOULDER - ELBOW) + 0.3 * across
    assert dressing_effectiveness(ring(center), ELBOW, SHOULDER) == pytest.approx(0.5)


def test_single_point_and_percent_format():
    assert dressing_effectiveness(SHOULDER, ELBOW, SHOULDER) == pytest.approx(1.0)
    assert as_percent(0.934) == "93.4 %"


@pytest.mark.parametrize(
    "points",
    [np.empty((0, 3)), np.array([[np.nan, 0, 0]]), np.zeros((3, 2))],
)
def test_bad_input_is_refused(points):
    with pytest.raises(GeometryError):
        dressing_effectiveness(points, ELBOW, SHOULDER)


def test_coincident_elbow_and_shoulder_is_refused():
    with pytest.raises(GeometryError, match="apart"):
        dressing_effectiveness(ELBOW, ELBOW, ELBOW + 1e-4)
