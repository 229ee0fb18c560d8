"""The robot file: which hosts the two arms answer on, and where their calibration is.

A small JSON file written by hand (``dresscapture robot init`` writes a template)::

    {
      "format": "dresscapture.robots", "format_version": 3,
      "arms": [
        {"name": "left", "host": "172.16.0.2", "guiding": "zero-torque", "gripper": true},
        {"name": "right", "host": "172.16.1.2", "guiding": "zero-torque", "gripper": true}
      ],
      "calibration": "calibration.json",
      "realtime": true,
      "tool_offset": [0.0, 0.0, 0.0],
      "guiding_damping": [5.0, 5.0, 5.0, 5.0, 3.0, 2.5, 1.5],
      "collision": {
        "hold": {"torque_lower": [20, 20, 18, 18, 16, 14, 12], "torque_upper": [...],
                 "force_lower": [20, 20, 20, 25, 25, 25], "force_upper": [...]},
        "replay": {...}, "guiding": {...}
      },
      "end_effector": {
        "mass": 0.73, "center_of_mass": [-0.01, 0.0, 0.03], "inertia": [[0.001, 0, 0], ...],
        "F_T_EE": [[0.7071, 0.7071, 0, 0], [-0.7071, 0.7071, 0, 0], [0, 0, 1, 0.1034],
                   [0, 0, 0, 1]],
        "max_width": 0.08,
        "tolerance": {"mass": 0.05, "center_of_mass": 0.01, "inertia": 0.0005, "position": 0.001,
                      "rotation_deg": 1.0, "max_width": 0.005}
      }
    }

``calibration`` is relative to the robot file; ``tool_offset`` is the touching point of the tool
used for keypoints and calibration, in the end-effector frame, metres; ``guiding_damping`` the
joint damping of zero-torque guiding, N m s/rad per joint (a file without it guides with the
default, :data:`~dresscapture.robots.franka.config.GUIDING_DAMPING`, and a note); ``collision``
holds the reflexes' thresholds per mode, written out in full by ``robot init``
(:mod:`~dresscapture.robots.franka.collision`); ``end_effector`` is what each arm must report as
mounted at connect, with tolerances (:mod:`~dresscapture.robots.franka.end_effector`). Format
version 1 had no ``collision`` section, versions 1 and 2 no ``end_effector``: such a file loads
with the defaults (the Franka Hand) and a note saying so.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from dresscapture.calibration import CalibrationError, load_calibration
from dresscapture.errors import BackendError
from dresscapture.robots.franka.collision import CollisionThresholds
from dresscapture.robots.franka.config import GUIDING_DAMPING, FrankaArmConfig, FrankaConfig
from dresscapture.robots.franka.end_effector import EndEffector

FORMAT = "dresscapture.robots"
FORMAT_VERSION = 3
#: Version 1 files (no ``collision`` section) still load, with the default thresholds; version
#: 1 and 2 files (no ``end_effector`` section) with the Franka Hand expected.
_READABLE = (1, 2, FORMAT_VERSION)

#: Settings of :class:`FrankaConfig` a robot file may set besides the arms and thresholds.
_SHARED = {f.name for f in fields(FrankaConfig)} - {
    "arms",
    "collision",
    "end_effector",
}
_Section = TypeVar("_Section")
_NUMBER_LIST = re.compile(r"\[\s*([-0-9.,\s]+?)\s*\]")
#: Settings of earlier versions that no longer exist, and what replaced them.
_RETIRED = {
    "torque_threshold": '"collision" (per joint and per mode)',
    "force_threshold": '"collision" (per Cartesian axis and per mode)',
}


@dataclass(frozen=True)
class RobotFile:
    """A loaded robot file."""

    path: Path
    config: FrankaConfig
    calibration_path: Path
    calibrated: bool
    """False when the calibration file is missing (identity base poses were used)."""
    notes: tuple[str, ...] = ()
    """What the operator should know about the file as loaded (e.g. defaults filled in)."""

    @property
    def tool_offset(self) -> NDArray[np.float64]:
        """The touching point of the tool in the flange frame, m (the config's, validated
        there)."""
        return np.array(self.config.tool_offset)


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
        "garment_load": 0.0,
        "guiding_damping": list(GUIDING_DAMPING),
        "collision": CollisionThresholds().as_dict(),
        "end_effector": EndEffector().as_dict(),
    }


def write_template(path: str | os.PathLike[str], hosts: tuple[str, str] | None = None) -> Path:
    """Write :func:`template` to ``path`` unless a file is already there."""
    target = Path(path)
    if target.exists():
        raise BackendError(f"{target} exists already; edit it, or choose another path")
    target.parent.mkdir(parents=True, exist_ok=True)
    document = template(hosts) if hosts else template()
    # Lists of numbers on one line each: the thresholds stay short enough to read and edit.
    text = _NUMBER_LIST.sub(
        lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]",
        json.dumps(document, indent=2),
    )
    target.write_text(text + "\n")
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
    version = document.get("format_version")
    if version not in _READABLE:
        raise BackendError(
            f"{source} has format version {version}; this dresscapture reads versions "
            f"{', '.join(map(str, _READABLE))}"
        )
    retired = [key for key in _RETIRED if key in document]
    if retired:
        raise BackendError(
            f"{source}: {', '.join(retired)} no longer exist; replace them by "
            f"{_RETIRED[retired[0]]}: copy the section from a file `dresscapture robot init` "
            "writes and set your values there"
        )
    notes: list[str] = []
    collision = _section(
        document, source, notes, "collision", since=2, parse=CollisionThresholds.from_dict,
        default=CollisionThresholds(),
        missing="without collision thresholds: using the defaults (hold and replay 20, 20, 18, "
        "18, 16, 14, 12 N m per joint and 20, 20, 20 N / 25, 25, 25 N m; guiding 100). To set them",
    )  # fmt: skip
    end_effector = _section(
        document, source, notes, "end_effector", since=3, parse=EndEffector.from_dict,
        default=EndEffector(),
        missing="without an end_effector section: each arm must report the Franka Hand at "
        "connect (0.73 kg, centre of mass (-0.01, 0, 0.03) m, TCP 0.1034 m from the flange "
        "turned -45°, stroke 80 mm). To expect another tool",
    )  # fmt: skip
    if "guiding_damping" not in document:
        notes.append(
            f"{source} sets no guiding_damping: zero-torque guiding damps each joint with the "
            f"default {list(GUIDING_DAMPING)} N m s/rad (a tenth of libfranka's joint impedance "
            'example); set "guiding_damping" to choose (all zeros: none)'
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
    except (KeyError, TypeError, ValueError) as error:
        raise BackendError(f"robot file {source} is malformed: {error}") from error
    try:
        shared = {k: v for k, v in document.items() if k in _SHARED}
        config = FrankaConfig(
            arms=arm_configs, collision=collision, end_effector=end_effector, **shared
        )
    except (TypeError, ValueError) as error:
        raise BackendError(f"robot file {source} is malformed: {error}") from error
    except BackendError as error:  # a value out of range (FrankaConfig's checks)
        raise BackendError(f"robot file {source}: {error}") from error
    return RobotFile(
        path=source,
        config=config,
        calibration_path=calibration_path,
        calibrated=calibrated,
        notes=tuple(notes),
    )


def _section(
    document: dict[str, Any],
    source: Path,
    notes: list[str],
    name: str,
    *,
    since: int,
    parse: Callable[[Any, str], _Section],
    default: _Section,
    missing: str,
) -> _Section:
    """The robot file's section ``name``, which format version ``since`` introduced.

    A file of an earlier version must not have it and gets ``default``, with a note: ``missing``
    says what the default means, up to the purpose of adding the section (the note goes on
    with how); a file of that version or later must have it.
    """
    version = document["format_version"]
    if version < since:
        if name in document:
            raise BackendError(
                f'{source}: a "{name}" section needs "format_version" {since} or later'
            )
        notes.append(
            f"{source} is a version {version} robot file {missing}, add the "
            f'"{name}" section of a file `dresscapture robot init` writes and set '
            f'"format_version": {FORMAT_VERSION}'
        )
        return default
    if name not in document:
        raise BackendError(
            f'{source}: the "{name}" section is missing; copy it from a file '
            "`dresscapture robot init` writes"
        )
    return parse(document[name], str(source))
