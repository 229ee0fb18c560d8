"""The spherical dressing frame: the paper's definitions, invariants, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dresscapture.errors import DresscaptureError, GeometryError
from dresscapture.geometry import DressingFrame, elbow_angle


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def arm(psi_deg: float, fore: float = 0.26, upper: float = 0.30, rng=None):
    """Keypoints of an arm with the given elbow angle, optionally in a random world pose."""
    psi = np.deg2rad(psi_deg)
    elbow = np.zeros(3)
    shoulder = np.array([upper, 0.0, 0.0])
    wrist = fore * np.array([np.cos(psi), np.sin(psi), 0.0])
    if rng is None:
        return wrist, elbow, shoulder
    rot = _random_rotation(rng)
    offset = rng.uniform(-1.0, 1.0, size=3)
    return tuple(rot @ p + offset for p in (wrist, elbow, shoulder))


def test_frame_follows_the_paper_definitions():
    wrist, elbow, shoulder = arm(130.0, rng=np.random.default_rng(1))
    frame = DressingFrame.from_keypoints(wrist, elbow, shoulder)
    v_fore, v_upper = wrist - elbow, shoulder - elbow
    cos_psi = v_fore @ v_upper / np.linalg.norm(v_fore) / np.linalg.norm(v_upper)
    assert frame.psi == pytest.approx(np.arccos(cos_psi), abs=1e-12)
    # O lies on the wrist-shoulder segment and E - O is perpendicular to it.
    seg = shoulder - wrist
    assert np.linalg.norm(np.cross(frame.origin - wrist, seg)) == pytest.approx(0.0, abs=1e-12)
    assert (elbow - frame.origin) @ seg == pytest.approx(0.0, abs=1e-12)
    x, y, z = frame.rotation.T
    np.testing.assert_allclose(x, (elbow - frame.origin) / np.linalg.norm(elbow - frame.origin))
    v_arm = np.cross(v_fore, v_upper)
    np.testing.assert_allclose(z, v_arm / np.linalg.norm(v_arm))
    np.testing.assert_allclose(y, np.cross(z, x))
    np.testing.assert_allclose(frame.rotation.T @ frame.rotation, np.eye(3), atol=1e-14)
    assert np.linalg.det(frame.rotation) == pytest.approx(1.0)


def test_phi_sweeps_from_wrist_through_elbow_to_shoulder():
    wrist, elbow, shoulder = arm(135.0, rng=np.random.default_rng(2))
    frame = DressingFrame.from_keypoints(wrist, elbow, shoulder)
    _r_w, th_w, phi_w = frame.to_spherical(wrist)
    _r_e, th_e, phi_e = frame.to_spherical(elbow)
    _r_s, th_s, phi_s = frame.to_spherical(shoulder)
    # Exactly ±pi/2 at the keypoints themselves (they lie on the y axis of {O}), 0 at the elbow.
    assert phi_w == pytest.approx(np.pi / 2, abs=1e-12)
    assert phi_e == pytest.approx(0.0, abs=1e-12)
    assert phi_s == pytest.approx(-np.pi / 2, abs=1e-12)
    # All three lie in the arm plane: theta = pi/2.
    np.testing.assert_allclose([th_w, th_e, th_s], np.pi / 2, atol=1e-12)
    # A path along forearm then upper arm has monotonically falling phi.
    along = np.concatenate(
        [np.linspace(wrist, elbow, 50, endpoint=False), np.linspace(elbow, shoulder, 50)]
    )
    offset = 0.05 * frame.rotation[:, 0]  # 5 cm outside the elbow, like a gripper
    phi = frame.to_spherical(along + offset)[:, 2]
    assert np.all(np.diff(phi) < 0)
    assert phi[0] > 1.2 and phi[-1] < -1.2


@settings(max_examples=300, deadline=None)
@given(
    psi_deg=st.floats(5.0, 175.0),
    fore=st.floats(0.05, 0.5),
    upper=st.floats(0.05, 0.5),
    seed=st.integers(0, 2**32 - 1),
)
def test_round_trip_is_exact_for_any_arm_in_any_pose(psi_deg, fore, upper, seed):
    rng = np.random.default_rng(seed)
    frame = DressingFrame.from_keypoints(*arm(psi_deg, fore, upper, rng=rng))
    points = rng.uniform(-1.5, 1.5, size=(64, 3))
    # Include points on the frame's poles and axes, where arccos/atan2 are hardest.
    specials = frame.transform_frame_to_world(
        np.array([[0, 0, 0.3], [0, 0, -0.3], [0.2, 0, 0], [-0.2, 0, 0], [0, -0.1, 0], [0, 0, 1e-9]])
    )
    points = np.vstack([points, specials, frame.origin])
    rtp = frame.to_spherical(points)
    assert np.all(rtp[:, 0] >= 0)
    assert np.all((rtp[:, 1] >= 0) & (rtp[:, 1] <= np.pi))
    assert np.all((rtp[:, 2] >= -np.pi) & (rtp[:, 2] < np.pi))
    np.testing.assert_allclose(frame.from_spherical(rtp), points, rtol=0, atol=1e-9)


def test_theta_is_the_angle_to_the_arm_normal():
    frame = DressingFrame.from_keypoints(*arm(140.0, rng=np.random.default_rng(3)))
    rng = np.random.default_rng(4)
    points = rng.normal(size=(200, 3))
    rtp = frame.to_spherical(points)
    local = (points - frame.origin) @ frame.rotation
    np.testing.assert_allclose(rtp[:, 0], np.linalg.norm(local, axis=1), atol=1e-12)
    np.testing.assert_allclose(rtp[:, 1], np.arccos(local[:, 2] / rtp[:, 0]), atol=1e-7)
    np.testing.assert_allclose(
        np.cos(rtp[:, 2]) * np.sin(rtp[:, 1]) * rtp[:, 0], local[:, 0], atol=1e-12
    )


def test_phi_is_half_open_at_minus_pi():
    frame = DressingFrame.from_keypoints(*arm(120.0))
    behind = frame.transform_frame_to_world(np.array([[-0.2, 0.0, 0.0], [-0.2, -0.0, 0.1]]))
    phi = frame.to_spherical(behind)[:, 2]
    np.testing.assert_allclose(phi, -np.pi)


def test_single_point_keeps_its_shape():
    frame = DressingFrame.from_keypoints(*arm(120.0))
    rtp = frame.to_spherical([0.1, 0.2, 0.3])
    assert rtp.shape == (3,)
    assert frame.from_spherical(rtp).shape == (3,)


def test_elbow_angle_matches_the_construction():
    for psi in (10.0, 90.0, 120.94, 147.8, 179.5):
        assert np.rad2deg(elbow_angle(*arm(psi))) == pytest.approx(psi, abs=1e-9)


def test_frame_is_immutable():
    frame = DressingFrame.from_keypoints(*arm(130.0))
    with pytest.raises(ValueError):
        frame.origin[0] = 1.0
    with pytest.raises(AttributeError):
        frame.psi = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("keypoints", "message"),
    [
        ((np.array([np.nan, 0, 0]), np.zeros(3), np.array([0.3, 0, 0])), "not finite"),
        ((np.array([0.2, 0.1, 0]), np.zeros(3), np.array([np.inf, 0, 0])), "not finite"),
        ((np.zeros(3), np.zeros(3), np.array([0.3, 0, 0])), "same point"),
        ((np.array([0.2, 0.1, 0]), np.zeros(3), np.array([0.001, 0, 0])), "same point"),
        ((np.array([-0.25, 0, 0]), np.zeros(3), np.array([0.3, 0, 0])), "collinear"),
        ((np.array([-0.25, 0.001, 0]), np.zeros(3), np.array([0.3, 0, 0])), "collinear"),
        ((np.array([0.25, 0.0, 0]), np.zeros(3), np.array([0.3, 0, 0])), "collinear"),
        ((np.zeros(2), np.zeros(3), np.array([0.3, 0, 0])), "shape"),
    ],
)
def test_degenerate_keypoints_are_refused_with_a_reason(keypoints, message):
    with pytest.raises(GeometryError, match=message) as info:
        DressingFrame.from_keypoints(*keypoints)
    assert isinstance(info.value, ValueError) and isinstance(info.value, DresscaptureError)


def test_nan_points_are_refused_not_propagated():
    frame = DressingFrame.from_keypoints(*arm(130.0))
    with pytest.raises(GeometryError, match="row 1"):
        frame.to_spherical([[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(GeometryError, match="negative radius"):
        frame.from_spherical([[-0.1, 0.0, 0.0]])
