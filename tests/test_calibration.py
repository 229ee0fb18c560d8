"""Three-point calibration of the arms' base poses, and the calibration file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dresscapture.calibration import (
    CalibrationError,
    load_calibration,
    save_calibration,
    three_point_calibration,
    tool_point,
)


def rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pose = np.eye(4)
    # Bases stand upright: a turn about z, a small tilt, and an offset.
    pose[:3, :3] = Rotation.from_euler("zyx", [rng.uniform(-np.pi, np.pi), 0.02, -0.01]).as_matrix()
    pose[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return pose


def in_base(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(pose)
    return points @ inv[:3, :3].T + inv[:3, 3]


TABLE = np.array([[0.3, -0.2, 0.0], [0.7, -0.15, 0.01], [0.5, 0.25, 0.0]])


def test_both_arms_map_each_point_to_the_same_world_point():
    poses = [rigid(1), rigid(2)]
    touched = [in_base(p, TABLE) for p in poses]
    cal = three_point_calibration(touched, ["left", "right"])
    assert cal.residual < 1e-9
    mapped = [pts @ T[:3, :3].T + T[:3, 3] for pts, T in zip(touched, cal.base_poses, strict=True)]
    np.testing.assert_allclose(mapped[0], mapped[1], atol=1e-9)
    np.testing.assert_allclose(mapped[0], cal.world_points, atol=1e-9)
    # The world frame: origin at point 1, point 2 on +x, point 3 in the x-y plane, z up.
    w = cal.world_points
    np.testing.assert_allclose(w[0], 0.0, atol=1e-12)
    assert w[1, 0] > 0 and abs(w[1, 1]) < 1e-12 and abs(w[1, 2]) < 1e-12
    assert abs(w[2, 2]) < 1e-12
    up_in_base0 = np.linalg.inv(cal.base_poses[0])[:3, :3] @ np.array([0.0, 0.0, 1.0])
    assert up_in_base0[2] > 0.9
    # The relative placement of the two bases is the true one, whatever the world frame.
    true_rel = np.linalg.inv(poses[0]) @ poses[1]
    est_rel = np.linalg.inv(cal.base_poses[0]) @ cal.base_poses[1]
    np.testing.assert_allclose(est_rel, true_rel, atol=1e-9)


def test_touching_noise_shows_in_the_residual_and_large_errors_are_refused():
    rng = np.random.default_rng(5)
    poses = [rigid(3), rigid(4)]
    touched = [in_base(p, TABLE) + rng.normal(scale=0.0005, size=(3, 3)) for p in poses]
    cal = three_point_calibration(touched, ["left", "right"])
    assert 1e-5 < cal.residual < 0.003
    wrong = [in_base(poses[0], TABLE), in_base(poses[1], TABLE[[0, 2, 1]])]  # order swapped
    with pytest.raises(CalibrationError, match="disagree"):
        three_point_calibration(wrong, ["left", "right"])


def test_degenerate_points_are_refused_with_advice():
    pose = rigid(6)
    line = np.array([[0.3, 0.0, 0.0], [0.5, 0.0, 0.0], [0.7, 0.005, 0.0]])
    with pytest.raises(CalibrationError, match="one line"):
        three_point_calibration([in_base(pose, line)] * 2, ["a", "b"])
    close = TABLE.copy()
    close[1] = close[0] + 0.01
    with pytest.raises(CalibrationError, match="apart"):
        three_point_calibration([in_base(pose, close)] * 2, ["a", "b"])
    nan = TABLE.copy()
    nan[2, 1] = np.nan
    with pytest.raises(CalibrationError, match="finite"):
        three_point_calibration([nan, TABLE], ["a", "b"])


def test_tool_offset_moves_the_touching_point_with_the_hand():
    pose = rigid(7)
    np.testing.assert_allclose(tool_point(pose), pose[:3, 3])
    np.testing.assert_allclose(tool_point(pose, [0, 0, 0.05]), pose[:3, 3] + 0.05 * pose[:3, 2])


def test_calibration_file_round_trip_and_bad_files(tmp_path):
    poses = [rigid(8), rigid(9)]
    cal = three_point_calibration([in_base(p, TABLE) for p in poses], ["left", "right"])
    path = tmp_path / "sub" / "calibration.json"
    save_calibration(path, cal)
    back = load_calibration(path)
    assert back.names == ("left", "right")
    np.testing.assert_allclose(back.base_poses, cal.base_poses)
    assert back.residual == cal.residual and back.created == cal.created
    assert [p.name for p in path.parent.iterdir()] == ["calibration.json"]  # no temp files left

    with pytest.raises(CalibrationError, match="robot calibrate"):
        load_calibration(tmp_path / "missing.json")
    truncated = tmp_path / "truncated.json"
    truncated.write_text(path.read_text()[:60])
    with pytest.raises(CalibrationError, match="unreadable"):
        load_calibration(truncated)
    doc = json.loads(path.read_text())
    doc["format_version"] = 99
    future = tmp_path / "future.json"
    future.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match="format version 99"):
        load_calibration(future)
    doc["format_version"] = 1
    doc["arms"][1]["base_pose"][0][0] = 2.0  # not a rotation any more
    bent = tmp_path / "bent.json"
    bent.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match="rigid"):
        load_calibration(bent)
