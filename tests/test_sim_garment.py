"""Garment layout, MJCF and the fall-off test (linking of the armscye with the arm)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dresscapture.sim.garment import (
    GarmentSpec,
    circumference,
    encircles,
    flexcomp_xml,
    layout,
    linking_number,
)
from dresscapture.sim.subject import SceneConfigError


def _ring(n: int = 24, radius: float = 0.07, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    angles = 2 * np.pi * np.arange(n) / n
    return np.column_stack([np.zeros(n), radius * np.cos(angles), radius * np.sin(angles)]) + centre


LINE = np.array([[-0.5, 0.0, 0.0], [0.1, 0.01, -0.02], [0.6, 0.0, 0.0]])


def test_presets_are_the_papers_garments():
    assert GarmentSpec.tight().armscye_circumference == pytest.approx(0.45)
    assert GarmentSpec.loose().armscye_circumference == pytest.approx(0.55)
    assert GarmentSpec.named("loose") == GarmentSpec.loose()
    with pytest.raises(SceneConfigError, match="tight"):
        GarmentSpec.named("baggy")
    with pytest.raises(SceneConfigError, match="even"):
        GarmentSpec(name="x", armscye_circumference=0.45, ring_points=23)
    with pytest.raises(SceneConfigError, match="circumference"):
        GarmentSpec(name="x", armscye_circumference=0.05)


@pytest.mark.parametrize("spec", [GarmentSpec.tight(), GarmentSpec.loose()])
def test_layout_keeps_the_armscye_round_and_the_grasp_points_opposite(spec):
    axis = np.array([1.0, 0.2, 0.1])
    side = np.array([0.0, 1.0, 0.0])
    lay = layout(spec, centre=[0.3, 0.0, 1.0], axis=axis, side=side)
    ring = lay.points[: spec.ring_points]
    assert len(lay.points) == spec.n_points
    # A regular polygon inscribed in the circle: its perimeter is just below the circumference.
    n = spec.ring_points
    expected = spec.armscye_circumference * np.sin(np.pi / n) / (np.pi / n)
    assert circumference(ring) == pytest.approx(expected, rel=1e-9)
    a, b = (ring[i] for i in spec.grasp_points)
    np.testing.assert_allclose((a + b) / 2, [0.3, 0.0, 1.0], atol=1e-12)
    assert np.dot(a - b, axis) == pytest.approx(0.0, abs=1e-12)  # across the arm, not along it
    assert np.dot(a - b, side) > 0  # grasp point 0 lies on the side given
    # Every point is joined: ring edges plus one lengthwise edge per sleeve point.
    assert len(lay.edges) == n * (1 + spec.sleeve_rings) + n * spec.sleeve_rings
    last = lay.points[-n:]
    assert circumference(last) == pytest.approx(expected * spec.sleeve_taper, rel=1e-9)


def test_flexcomp_compiles_with_hard_edges():
    spec = GarmentSpec.tight()
    lay = layout(spec, centre=[0, 0, 1], axis=[1, 0, 0], side=[0, 1, 0])
    model = mujoco.MjModel.from_xml_string(flexcomp_xml(spec, lay))
    assert model.nflex == 1
    assert model.flex_vertnum[0] == spec.n_points
    assert model.flex_edgeequality[0] == 1
    assert model.flex_friction[0, 0] == pytest.approx(spec.friction)
    assert model.body_mass.sum() == pytest.approx(spec.mass * spec.inertia_scale)


def test_linking_number_counts_passes_through_the_ring():
    ring = _ring()
    assert linking_number(ring, LINE) == 1
    assert linking_number(ring, LINE[::-1]) == -1
    assert linking_number(ring[::-1], LINE) == -1
    assert linking_number(ring + np.array([0.0, 0.3, 0.0]), LINE) == 0  # beside the line
    assert linking_number(ring, LINE[:2] * [[1, 1, 1], [-0.1, 1, 1]]) == 0  # line ends before it
    # A crumpled, non-planar ring around the line still links it once.
    rng = np.random.default_rng(4)
    wobbly = (
        ring
        + rng.normal(scale=0.01, size=ring.shape)
        + np.outer(np.sin(np.arange(24)), [0.05, 0, 0])
    )
    assert encircles(wobbly, LINE)
    # The line going out and back through the ring passes twice in opposite directions.
    hairpin = np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.05], [-0.5, 0.0, 0.05]])
    assert linking_number(_ring(radius=0.1), hairpin) == 0
    assert not encircles(_ring(radius=0.1), hairpin)
