"""The project's FR3 model: MJCF vs Pinocchio vs Franka's DH table, Jacobian, IK."""

from __future__ import annotations

import importlib.util
from unittest import mock

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dresscapture.errors import DresscaptureError
from dresscapture.kinematics import ArmKinematics, KinematicsError
from dresscapture.resources import resource_path

# Franka's published FR3 modified-DH table, written out independently of the generator.
DH = [  # a, d, alpha
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]


def _dh_tcp(q: np.ndarray) -> np.ndarray:
    """Craig's modified DH: RotX(alpha) TransX(a) RotZ(q) TransZ(d); flange, hand, TCP."""

    def rot_x(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rot_z(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def trans(x, y, z):
        t = np.eye(4)
        t[:3, 3] = (x, y, z)
        return t

    pose = np.eye(4)
    for (a, d, alpha), qi in zip(DH, q, strict=True):
        pose = pose @ rot_x(alpha) @ trans(a, 0, 0) @ rot_z(qi) @ trans(0, 0, d)
    return pose @ trans(0, 0, 0.107) @ rot_z(-np.pi / 4) @ trans(0, 0, 0.1034)


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics.fr3()


def _random_postures(kin: ArmKinematics, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.lower, kin.upper, size=(n, 7))


def test_home_tcp_is_the_known_point(kin):
    pose = kin.fk(kin.HOME)
    np.testing.assert_allclose(pose[:3, 3], [0.307, 0.0, 0.487], atol=5e-4)
    # Hand pointing down, fingers' axis along world y: libfranka's O_T_EE at home.
    np.testing.assert_allclose(pose[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_mujoco_pinocchio_and_dh_table_agree(kin):
    model = mujoco.MjModel.from_xml_path(str(resource_path("fr3.xml")))
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")
    for q in [kin.HOME, *_random_postures(kin, 50, seed=3)]:
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        pose = kin.fk(q)
        np.testing.assert_allclose(pose[:3, 3], data.site_xpos[site], atol=1e-12, rtol=0)
        np.testing.assert_allclose(pose[:3, :3], data.site_xmat[site].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(pose, _dh_tcp(q), atol=1e-12, rtol=0)


def test_committed_mjcf_is_the_generators_output():
    path = resource_path("make_fr3.py")
    spec = importlib.util.spec_from_file_location("make_fr3", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert resource_path("fr3.xml").read_text() == module.build()


def test_limits_are_the_fr3_datasheet(kin):
    np.testing.assert_allclose(
        kin.upper, [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159], atol=0
    )
    np.testing.assert_allclose(
        kin.lower, [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159], atol=0
    )
    np.testing.assert_allclose(kin.velocity_limits, [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
    assert kin.within_limits(kin.HOME)
    assert not kin.within_limits(kin.upper + 0.01)


def test_jacobian_matches_finite_differences(kin):
    eps = 1e-6
    for q in _random_postures(kin, 10, seed=5):
        jac = kin.jacobian(q)
        pose = kin.fk(q)
        numeric = np.zeros((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = eps
            plus, minus = kin.fk(q + dq), kin.fk(q - dq)
            numeric[:3, j] = (plus[:3, 3] - minus[:3, 3]) / (2 * eps)
            # Angular velocity in the base frame: log of R(q+) R(q-)^T over 2 eps.
            numeric[3:, j] = pin.log3(plus[:3, :3] @ minus[:3, :3].T) / (2 * eps)
        np.testing.assert_allclose(jac, numeric, atol=1e-7)
        assert np.allclose(pose, kin.fk(q))  # jacobian() left no state behind


def test_ik_round_trips_poses_and_positions_within_limits(kin):
    rng = np.random.default_rng(11)
    for q_true in _random_postures(kin, 30, seed=7):
        target = kin.fk(q_true)
        start = np.clip(q_true + rng.normal(scale=0.3, size=7), kin.lower, kin.upper)
        q = kin.ik(target, start)
        assert np.all(q >= kin.lower) and np.all(q <= kin.upper)
        reached = kin.fk(q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= 1e-6
        assert np.linalg.norm(pin.log3(reached[:3, :3].T @ target[:3, :3])) <= 1e-5
        q_pos = kin.ik(target[:3, 3], kin.HOME, position_only=True)
        assert np.linalg.norm(kin.fk(q_pos)[:3, 3] - target[:3, 3]) <= 1e-6
        assert np.all(q_pos >= kin.lower) and np.all(q_pos <= kin.upper)


def test_ik_refuses_unreachable_targets_clearly(kin):
    with pytest.raises(KinematicsError, match="out of reach") as info:
        kin.ik(np.array([1.5, 0.0, 0.4]), kin.HOME, position_only=True)
    assert isinstance(info.value, DresscaptureError)
    with pytest.raises(KinematicsError, match="shape"):
        kin.ik(np.zeros(4), kin.HOME)
    with pytest.raises(KinematicsError, match="finite"):
        kin.fk([0, 0, np.nan, -1, 0, 1, 0])
    # Giving up is bounded: every start runs a bounded number of short steps (counted as the
    # forward kinematics it evaluates, not timed: a busy machine is slow, not unbounded).
    far = kin.fk(kin.HOME) + _offset(1.2)
    with (
        mock.patch.object(kin, "_pose", wraps=kin._pose) as pose,
        pytest.raises(KinematicsError, match="mm"),
    ):
        kin.ik(far, kin.HOME, max_iterations=300, attempts=10)
    # Each start's iterations plus its error check, one more start for the position-first
    # solve, and the final error report.
    print(f"an unreachable target: gave up after {pose.call_count} forward kinematics")
    assert 0 < pose.call_count <= 10 * (300 + 1) + 300 + 1


def _offset(dx: float) -> np.ndarray:
    t = np.zeros((4, 4))
    t[0, 3] = dx
    return t
