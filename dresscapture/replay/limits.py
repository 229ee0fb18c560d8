"""The safety limits a replay runs under, and the workspace box around the person.

Every number is SI (metres, seconds, radians). The Cartesian speed cap defaults to 0.1 m/s and can
be raised to at most :data:`HARD_MAX_SPEED` (0.25 m/s); nothing in the project accepts more.

Example::

    box = Workspace.around([wrist, elbow, shoulder], padding=0.35)
    limits = SafetyLimits(speed_cap=0.08, workspace=box)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import SafetyError
from dresscapture.robots.base import HARD_MAX_SPEED

FloatArray = NDArray[np.float64]

#: The default Cartesian end-effector speed cap, m/s.
DEFAULT_SPEED_CAP = 0.1


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box in the world frame the end effectors must stay inside.

    Attributes
    ----------
    lower, upper : ndarray, shape (3,)
        Opposite corners, world frame, metres; ``lower < upper`` on every axis.
    """

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=np.float64)
        upper = np.asarray(self.upper, dtype=np.float64)
        if lower.shape != (3,) or upper.shape != (3,):
            raise SafetyError(
                f"workspace corners must have shape (3,), got {lower.shape} and {upper.shape}"
            )
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise SafetyError("workspace corners must be finite; check the configuration")
        if np.any(upper <= lower):
            raise SafetyError(
                f"workspace lower corner {lower.tolist()} must be below the upper corner "
                f"{upper.tolist()} on every axis"
            )
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def around(cls, points: ArrayLike, padding: float = 0.35) -> Workspace:
        """The bounding box of ``points`` (N, 3) grown by ``padding`` metres on every side.

        With the person's wrist, elbow and shoulder as points this is the box the dressing motion
        happens in: the grippers work on the arm's surface, a few centimetres to a few decimetres
        away from the keypoints.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
            raise SafetyError(f"workspace points must have shape (N, 3), got {np.shape(points)}")
        if not np.all(np.isfinite(pts)):
            raise SafetyError("workspace points must be finite; capture the keypoints again")
        if not padding > 0:
            raise SafetyError(f"workspace padding must be positive, got {padding}")
        return cls(lower=pts.min(axis=0) - padding, upper=pts.max(axis=0) + padding)

    def clearance(self, points: ArrayLike) -> FloatArray:
        """Distance of each point (…, 3) to the nearest face, metres; negative outside the box."""
        pts = np.asarray(points, dtype=np.float64)
        return np.minimum(pts - self.lower, self.upper - pts).min(axis=-1)


@dataclass(frozen=True)
class SafetyLimits:
    """What a replay may do, checked before any motion and watched during it."""

    speed_cap: float = DEFAULT_SPEED_CAP
    """Cartesian speed cap of every end effector, m/s; at most :data:`HARD_MAX_SPEED`."""
    planning_fraction: float = 0.7
    """The plan's peak speed as a fraction of the cap; the rest is headroom for tracking error,
    so that the *measured* speed stays below the cap."""
    acceleration: float = 0.25
    """Peak acceleration along the path, m/s^2."""
    jerk: float = 1.0
    """Peak jerk along the path, m/s^3 (keeps the acceleration smooth)."""
    joint_velocity_fraction: float = 0.5
    """Joint speeds stay below this fraction of the FR3's joint velocity limits."""
    joint_margin: float = 0.05
    """Closest the plan may come to any joint limit, rad."""
    workspace: Workspace | None = None
    """Box the end effectors must stay in (planned and measured); ``None`` disables the check."""
    guard_sigmas: float = 2.0
    """Half-width of the GMR uncertainty band in standard deviations."""
    guard_margin: float = 0.03
    """How far beyond the band the measured end effector may stray before the replay stops, m."""
    start_tolerance: float = 0.005
    """How far the arms may be from the planned start when execution begins, m."""

    def __post_init__(self) -> None:
        positive = {
            "speed_cap": self.speed_cap,
            "acceleration": self.acceleration,
            "jerk": self.jerk,
            "guard_margin": self.guard_margin,
            "start_tolerance": self.start_tolerance,
        }
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise SafetyError(f"{name} must be a positive number, got {value}")
        if self.speed_cap > HARD_MAX_SPEED:
            raise SafetyError(
                f"speed cap {self.speed_cap} m/s exceeds the hard maximum of {HARD_MAX_SPEED} m/s; "
                "choose a lower --speed"
            )
        for name, value in (
            ("planning_fraction", self.planning_fraction),
            ("joint_velocity_fraction", self.joint_velocity_fraction),
        ):
            if not (0 < value <= 1):
                raise SafetyError(f"{name} must be in (0, 1], got {value}")
        if not (np.isfinite(self.joint_margin) and self.joint_margin >= 0):
            raise SafetyError(f"joint_margin must be >= 0 rad, got {self.joint_margin}")
        if not (np.isfinite(self.guard_sigmas) and self.guard_sigmas >= 0):
            raise SafetyError(f"guard_sigmas must be >= 0, got {self.guard_sigmas}")

    @property
    def planning_speed(self) -> float:
        """The peak speed the plan is built for, m/s."""
        return self.speed_cap * self.planning_fraction
