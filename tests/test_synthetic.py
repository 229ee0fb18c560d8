"""Synthetic demonstrations: the paper's shape, realistic geometry, reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.geometry import DressingFrame
from dresscapture.synthetic import (
    FOREARM_LENGTH,
    PAPER_ELBOW_ANGLES_DEG,
    RING_RADIUS,
    UPPER_ARM_LENGTH,
    seated_arm,
    synthetic_demonstrations,
)


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations(seed=0)


def test_postures_are_the_papers_with_realistic_arm_geometry(demos):
    assert len(demos) == 8
    np.testing.assert_allclose(
        [np.rad2deg(d.psi) for d in demos], PAPER_ELBOW_ANGLES_DEG, atol=1e-9
    )
    for d in demos:
        assert np.linalg.norm(d.wrist - d.elbow) == pytest.approx(FOREARM_LENGTH)
        assert np.linalg.norm(d.shoulder - d.elbow) == pytest.approx(UPPER_ARM_LENGTH)
        assert 0.7 < d.shoulder[2] < 1.2  # a seated person's shoulder height above the floor
        # Reaching forward towards the robots (-x): elbow before and below the shoulder,
        # hand before the elbow.
        assert d.wrist[0] < d.elbow[0] < d.shoulder[0] and d.elbow[2] < d.shoulder[2]
    assert len({d.name for d in demos}) == 8


def test_phi_sweeps_from_wrist_to_shoulder_monotonically():
    for d in synthetic_demonstrations(seed=1, noise=0.0):
        for arm in d.spherical():
            phi = arm[:, 2]
            assert abs(np.rad2deg(phi[0]) - 90.0) < 10.0
            assert abs(np.rad2deg(phi[-1]) + 90.0) < 10.0
            assert np.all(np.diff(phi) <= 1e-12)  # never moves back


def test_grippers_hold_opposite_points_of_the_armscye(demos):
    for d in demos:
        (_, theta1, phi1), (_, theta2, phi2) = (a.T for a in d.spherical())
        # One on each side of the arm plane (theta = pi/2 is the plane).
        assert np.all(theta1 < np.pi / 2) and np.all(theta2 > np.pi / 2)
        gap = np.linalg.norm(d.arm1 - d.arm2, axis=1)
        np.testing.assert_allclose(np.median(gap), 2 * RING_RADIUS, rtol=0.1)
        # phi2 follows phi1 closely, but not exactly: the ring is tilted.
        assert np.corrcoef(phi1, phi2)[0, 1] > 0.99
        assert np.rad2deg(np.abs(phi1 - phi2).max()) > 2.0


def test_recordings_are_dense_noisy_time_series(demos):
    for d in demos:
        assert d.times is not None and d.n_samples > 1000
        assert np.median(np.diff(d.times)) == pytest.approx(1 / 250.0)
    # Sensor noise: successive samples jitter, although the motion itself is smooth.
    jitter = np.diff(demos[0].arm1, n=2, axis=0)
    assert 1e-4 < np.std(jitter) < 2e-3


def test_same_seed_same_demonstrations_other_seed_others():
    a = synthetic_demonstrations([130.0, 140.0], seed=5)
    b = synthetic_demonstrations([130.0, 140.0], seed=5)
    c = synthetic_demonstrations([130.0, 140.0], seed=6)
    np.testing.assert_array_equal(a[1].arm2, b[1].arm2)
    assert not np.allclose(a[1].arm2[:100], c[1].arm2[:100])


def test_nominal_seated_arm_has_the_requested_elbow_angle():
    for psi_deg in (100.0, 135.0, 170.0):
        frame = DressingFrame.from_keypoints(*seated_arm(np.deg2rad(psi_deg)))
        assert np.rad2deg(frame.psi) == pytest.approx(psi_deg)
