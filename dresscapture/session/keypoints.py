"""The arm's keypoints as a session stores them, and the dressing frame they define.

A :class:`KeypointSet` can only exist for keypoints that define a frame: building one computes
the frame and ψ (:class:`~dresscapture.geometry.DressingFrame`), so degenerate keypoints (NaN,
coincident, a straight arm) raise :class:`~dresscapture.errors.GeometryError` at once and are
never stored. Positions in world metres, angles in radians, times in backend seconds.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import SessionError
from dresscapture.geometry import KEYPOINT_NAMES, DressingFrame

FloatArray = NDArray[np.float64]

KeypointMethod = Literal["end_effector", "scripted", "typed"]


def _point(value: ArrayLike, name: str) -> FloatArray:
    point = np.asarray(value, dtype=np.float64)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"{name} must be a finite point of shape (3,), got {np.shape(value)}")
    point.setflags(write=False)
    return point


@dataclass(frozen=True, eq=False)
class Keypoint:
    """One arm keypoint and how it was captured."""

    name: str
    """``"wrist"``, ``"elbow"`` or ``"shoulder"``."""
    position: FloatArray
    """World position, m, shape (3,)."""
    method: KeypointMethod
    """``end_effector`` (touched by an arm), ``scripted`` (the twin knows it) or ``typed``."""
    arm: int | None = None
    """The arm whose end effector touched it."""
    tool_offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    """Offset of the touching point in the end-effector frame, m, shape (3,)."""
    time: float = 0.0
    """Backend clock when it was confirmed, s."""

    def __post_init__(self) -> None:
        if self.name not in KEYPOINT_NAMES:
            raise ValueError(f"keypoint name must be one of {KEYPOINT_NAMES}, got {self.name!r}")
        if self.method not in ("end_effector", "scripted", "typed"):
            raise ValueError(f"unknown keypoint capture method {self.method!r}")
        object.__setattr__(self, "position", _point(self.position, f"{self.name} position"))
        object.__setattr__(self, "tool_offset", _point(self.tool_offset, "tool offset"))


@dataclass(frozen=True, eq=False)
class KeypointSet:
    """Wrist, elbow and shoulder of one arm posture, with its dressing frame.

    Construction builds the frame, so a degenerate set (NaN, coincident, straight arm) raises
    :class:`~dresscapture.errors.GeometryError` and is never stored.
    """

    wrist: Keypoint
    elbow: Keypoint
    shoulder: Keypoint
    frame: DressingFrame = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in KEYPOINT_NAMES:
            if getattr(self, name).name != name:
                raise ValueError(f"the {name} slot holds the {getattr(self, name).name} keypoint")
        frame = DressingFrame.from_keypoints(
            self.wrist.position, self.elbow.position, self.shoulder.position
        )
        object.__setattr__(self, "frame", frame)

    @property
    def psi(self) -> float:
        """Elbow angle, radians."""
        return self.frame.psi

    @classmethod
    def from_points(
        cls, wrist: ArrayLike, elbow: ArrayLike, shoulder: ArrayLike, method: KeypointMethod
    ) -> KeypointSet:
        """A set from three world points captured the same way (``scripted`` or ``typed``)."""
        points = dict(zip(KEYPOINT_NAMES, (wrist, elbow, shoulder), strict=True))
        kps = {
            n: Keypoint(name=n, position=np.asarray(p, dtype=np.float64), method=method)
            for n, p in points.items()
        }
        return cls(**kps)

    def to_metadata(self) -> dict[str, str]:
        data = {"psi_rad": repr(self.psi), "psi_deg": f"{np.rad2deg(self.psi):.3f}"}
        for name in KEYPOINT_NAMES:
            kp: Keypoint = getattr(self, name)
            data[f"{name}_m"] = json.dumps(kp.position.tolist())
            data[f"{name}_method"] = kp.method
            data[f"{name}_arm"] = "" if kp.arm is None else str(kp.arm)
            data[f"{name}_tool_offset_m"] = json.dumps(kp.tool_offset.tolist())
            data[f"{name}_time_s"] = repr(kp.time)
        return data

    @classmethod
    def from_metadata(cls, data: Mapping[str, str]) -> KeypointSet:
        try:
            kps = {}
            for name in KEYPOINT_NAMES:
                arm = data.get(f"{name}_arm", "")
                kps[name] = Keypoint(
                    name=name,
                    position=json.loads(data[f"{name}_m"]),
                    method=data[f"{name}_method"],  # type: ignore[arg-type]
                    arm=int(arm) if arm else None,
                    tool_offset=json.loads(data.get(f"{name}_tool_offset_m", "[0, 0, 0]")),
                    time=float(data.get(f"{name}_time_s", "0")),
                )
            return cls(**kps)
        except (KeyError, ValueError, TypeError) as error:
            raise SessionError(f"the keypoints metadata record is invalid ({error})") from error
