"""Where the two arms stand in the shared world frame: the calibration file and how to make it.

Three-point calibration: both arms touch the same three marked points (on the table, a plate),
one after the other, with the tool tip. Each arm measures the points in its own base frame. The
world frame is defined by the points as arm 0 measured them — origin at point 1, x towards
point 2, z normal to the three points and pointing up (along arm 0's base z) — and each arm's
base pose ``T_world_base`` is the rigid transform (Kabsch, via SciPy) carrying its measured
points onto the world points. Both arms must agree on the distances between the points; the
file records how well they did. Touching the points with the arms is
:func:`dresscapture.capture.touch.capture_points`.

The file is JSON with a format version, written atomically::

    {"format": "dresscapture.calibration", "format_version": 1, "method": "three-point",
     "arms": [{"name": "left", "base_pose": [[...], ...]}, ...], "residual_m": 0.0008, ...}
"""

from __future__ import annotations

import datetime
import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import DresscaptureError

FloatArray = NDArray[np.float64]

FORMAT = "dresscapture.calibration"
FORMAT_VERSION = 1
#: Shortest accepted distance between two calibration points, m.
MIN_SPACING = 0.05
#: Smallest accepted height of the points' triangle (how far from collinear), m.
MIN_HEIGHT = 0.03
#: Largest accepted disagreement between the arms about the points, m.
MAX_RESIDUAL = 0.005


class CalibrationError(DresscaptureError, ValueError):
    """Calibration points or a calibration file that cannot be used."""


@dataclass(frozen=True)
class Calibration:
    """Base poses of the arms in the world frame.

    Attributes
    ----------
    names : tuple of str
        The arms' names, in arm order.
    base_poses : ndarray, shape (A, 4, 4)
        ``T_world_base`` of each arm.
    residual : float
        Largest distance between a point as an arm measured it (mapped to world) and the world
        point, m.
    world_points : ndarray, shape (3, 3)
        The calibration points in world, m.
    method : str
    created : str
        ISO 8601 time of the calibration.
    """

    names: tuple[str, ...]
    base_poses: FloatArray
    residual: float
    world_points: FloatArray
    method: str = "three-point"
    created: str = ""

    def __post_init__(self) -> None:
        poses = np.asarray(self.base_poses, dtype=np.float64)
        if poses.shape != (len(self.names), 4, 4) or not np.all(np.isfinite(poses)):
            raise CalibrationError(
                f"base_poses must be {len(self.names)} finite (4, 4) transforms, got {poses.shape}"
            )
        for name, pose in zip(self.names, poses, strict=True):
            rot = pose[:3, :3]
            if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
                raise CalibrationError(f"the base pose of arm {name!r} is not a rigid transform")
        object.__setattr__(self, "base_poses", poses)
        object.__setattr__(self, "world_points", np.asarray(self.world_points, dtype=np.float64))


def tool_point(ee_pose: ArrayLike, tool_offset: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """The touching point (3,) of a tool at ``tool_offset`` (end-effector frame, m)."""
    pose = np.asarray(ee_pose, dtype=np.float64)
    return pose[:3, :3] @ np.asarray(tool_offset, dtype=np.float64) + pose[:3, 3]


def _check_points(points: FloatArray, who: str) -> None:
    if points.shape != (3, 3) or not np.all(np.isfinite(points)):
        raise CalibrationError(
            f"{who}: need three finite points of shape (3, 3), got {points.shape}"
        )
    sides = [np.linalg.norm(points[i] - points[j]) for i, j in ((0, 1), (1, 2), (2, 0))]
    if min(sides) < MIN_SPACING:
        raise CalibrationError(
            f"{who}: two calibration points are only {min(sides) * 100:.1f} cm apart; mark "
            f"points at least {MIN_SPACING * 100:.0f} cm from each other and touch them again"
        )
    area = 0.5 * np.linalg.norm(np.cross(points[1] - points[0], points[2] - points[0]))
    height = 2 * area / max(sides)
    if height < MIN_HEIGHT:
        raise CalibrationError(
            f"{who}: the three points lie almost on one line ({height * 100:.1f} cm off it); "
            "choose points that form a wide triangle and touch them again"
        )


def three_point_calibration(
    touched: Sequence[ArrayLike], names: Sequence[str], *, max_residual: float = MAX_RESIDUAL
) -> Calibration:
    """Base poses from the same three points touched by every arm.

    Parameters
    ----------
    touched : sequence of array-like, shape (3, 3) each
        Per arm, the three points in that arm's base frame, m, in the same order for all arms.
    names : sequence of str
        The arms' names.
    max_residual : float
        Largest accepted disagreement, m.
    """
    from scipy.spatial.transform import Rotation

    measured = [np.asarray(p, dtype=np.float64) for p in touched]
    if len(measured) != len(names) or not measured:
        raise CalibrationError(f"got points for {len(measured)} arms but {len(names)} names")
    for name, points in zip(names, measured, strict=True):
        _check_points(points, f"arm {name!r}")
    ref = measured[0]
    x = (ref[1] - ref[0]) / np.linalg.norm(ref[1] - ref[0])
    z = np.cross(ref[1] - ref[0], ref[2] - ref[0])
    z /= np.linalg.norm(z)
    if z[2] < 0:  # "up" is along arm 0's base z
        z = -z
    y = np.cross(z, x)
    frame = np.stack([x, y, z], axis=1)  # columns: world axes in arm 0's base frame
    world = (ref - ref[0]) @ frame
    poses, residuals = [], []
    for points in measured:
        rotation, _ = Rotation.align_vectors(world - world.mean(0), points - points.mean(0))
        rot = rotation.as_matrix()
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = world.mean(0) - rot @ points.mean(0)
        mapped = points @ rot.T + pose[:3, 3]
        residuals.append(float(np.linalg.norm(mapped - world, axis=1).max()))
        poses.append(pose)
    residual = max(residuals)
    if residual > max_residual:
        worst = names[int(np.argmax(residuals))]
        raise CalibrationError(
            f"the arms disagree about the calibration points by up to {residual * 1000:.1f} mm "
            f"(arm {worst!r}; at most {max_residual * 1000:.1f} mm accepted); touch the same "
            "three points again, in the same order, precisely with the tool tip"
        )
    return Calibration(
        names=tuple(names),
        base_poses=np.stack(poses),
        residual=residual,
        world_points=world,
        created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )


def save_calibration(path: str | os.PathLike[str], calibration: Calibration) -> None:
    """Write the calibration file atomically (a crash never leaves half a file)."""
    target = Path(path)
    document = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "method": calibration.method,
        "created": calibration.created,
        "residual_m": calibration.residual,
        "world_points": calibration.world_points.tolist(),
        "arms": [
            {"name": name, "base_pose": pose.tolist()}
            for name, pose in zip(calibration.names, calibration.base_poses, strict=True)
        ],
    }
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as out:
            json.dump(document, out, indent=2)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_calibration(path: str | os.PathLike[str]) -> Calibration:
    """Read and validate a calibration file."""
    source = Path(path)
    try:
        document = json.loads(source.read_text())
    except FileNotFoundError as error:
        raise CalibrationError(
            f"no calibration file at {source}; run `dresscapture robot calibrate`"
        ) from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CalibrationError(
            f"calibration file {source} is unreadable ({error}); run `dresscapture robot "
            "calibrate` again"
        ) from error
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise CalibrationError(f"{source} is not a dresscapture calibration file")
    if document.get("format_version") != FORMAT_VERSION:
        raise CalibrationError(
            f"{source} has format version {document.get('format_version')}; this dresscapture "
            f"reads version {FORMAT_VERSION} — calibrate again"
        )
    try:
        arms = document["arms"]
        return Calibration(
            names=tuple(str(a["name"]) for a in arms),
            base_poses=np.array([a["base_pose"] for a in arms], dtype=np.float64),
            residual=float(document["residual_m"]),
            world_points=np.array(document["world_points"], dtype=np.float64),
            method=str(document.get("method", "three-point")),
            created=str(document.get("created", "")),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise CalibrationError(
            f"calibration file {source} is incomplete or malformed ({error}); calibrate again"
        ) from error
