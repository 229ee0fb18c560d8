"""The robot file: which hosts the two arms answer on, and where their calibration is.

A small JSON file written by hand (``dresscapture robot init`` writes a template)::

    {
      "format": "dresscapture.robots", "format_version": 1,
      "arms": [
        {"name": "left", "host": "172.16.0.2", "guiding": "zero-torque", "gripper": true},
        {"name": "right", "host": "172.16.1.2", "guiding": "zero-torque", "gripper": true}
      ],
      "calibration": "calibration.json",
      "realtime": true,
      "tool_offset": [0.0, 0.0, 0.0]
    }

``calibration`` is relative to the robot file; ``tool_offset`` is the touching point of the tool
used for keypoints and calibration, in the end-effector frame, metres.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dresscapture.calibration import CalibrationError, load_calibration
from dresscapture.errors import BackendError
from dresscapture.robots.franka.config import FrankaArmConfig, FrankaConfig

FORMAT = "dresscapture.robots"
FORMAT_VERSION = 1

#: Settings of :class:`FrankaConfig` a robot file may set besides the arms.
_SHARED = {f.name for f in fields(FrankaConfig)} - {"arms"}


@dataclass(frozen=True)
class RobotFile:
    """A loaded robot file."""

    path: Path
    config: FrankaConfig
    calibration_path: Path
    calibrated: bool
    """False when the calibration file is missing (identity base poses were used)."""
    tool_offset: NDArray[np.float64]


def template(hosts: tuple[str, str] = ("172.16.0.2", "172.16.1.2")) -> dict[str, Any]:
    """A robot file to edit: two arms, zero-torque guiding, realtime kernel required."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "arms": [
            {"name": name, "host": host, "guiding": "zero-torque", "gripper": True}
            for name, host in zip(("left", "right"), hosts, strict=True)
        ],
        "calibration": "calibration.json",
        "realtime": True,
        "tool_offset": [0.0, 0.0, 0.0],
    }


def write_template(path: str | os.PathLike[str], hosts: tuple[str, str] | None = None) -> Path:
    """Write :func:`template` to ``path`` unless a file is already there."""
    target = Path(path)
    if target.exists():
        raise BackendError(f"{target} exists already; edit it, or choose another path")
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(template(hosts) if hosts else template(), indent=2) + "\n")
    return target


def load_robot_file(path: str | os.PathLike[str], *, require_calibration: bool = True) -> RobotFile:
    """Read a robot file and the calibration it names.

    With ``require_calibration=False`` a missing calibration file gives identity base poses
    (for ``robot check`` and ``robot calibrate`` themselves).
    """
    source = Path(path)
    try:
        document = json.loads(source.read_text())
    except FileNotFoundError as error:
        raise BackendError(
            f"no robot file at {source}; write one with `dresscapture robot init {source}`"
        ) from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BackendError(f"robot file {source} is unreadable: {error}") from error
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise BackendError(f"{source} is not a dresscapture robot file (see `robot init`)")
    if document.get("format_version") != FORMAT_VERSION:
        raise BackendError(
            f"{source} has format version {document.get('format_version')}, expected "
            f"{FORMAT_VERSION}"
        )
    calibration_path = source.parent / str(document.get("calibration", "calibration.json"))
    arms = document.get("arms")
    if not isinstance(arms, list):
        raise BackendError(f"{source}: 'arms' must be a list of two arms")
    poses: list[NDArray[np.float64]] = [np.eye(4) for _ in arms]
    calibrated = True
    try:
        calibration = load_calibration(calibration_path)
    except CalibrationError:
        if require_calibration:
            raise
        calibrated = False
    else:
        names = [str(a.get("name")) for a in arms]
        if list(calibration.names) != names:
            raise BackendError(
                f"{calibration_path} calibrates arms {list(calibration.names)}, but {source} "
                f"names {names}; calibrate again"
            )
        poses = list(calibration.base_poses)
    try:
        arm_configs = tuple(
            FrankaArmConfig(
                name=str(a["name"]),
                host=str(a["host"]),
                base_pose=pose,
                guiding=a.get("guiding", "zero-torque"),
                gripper=bool(a.get("gripper", True)),
            )
            for a, pose in zip(arms, poses, strict=True)
        )
        shared = {k: v for k, v in document.items() if k in _SHARED}
        config = FrankaConfig(arms=arm_configs, **shared)
        offset = np.asarray(document.get("tool_offset", [0.0, 0.0, 0.0]), dtype=np.float64)
    except (KeyError, TypeError, ValueError) as error:
        raise BackendError(f"robot file {source} is malformed: {error}") from error
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise BackendError(f"{source}: tool_offset must be three numbers in metres")
    return RobotFile(
        path=source,
        config=config,
        calibration_path=calibration_path,
        calibrated=calibrated,
        tool_offset=offset,
    )
