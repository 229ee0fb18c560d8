"""Time-parametrise a multi-arm Cartesian path on one shared time base.

All arms follow their own geometric path sample by sample, so sample ``k`` of every arm is
reached at the same instant ``t_k`` (the arms stay coordinated, as the garment needs). The time
law runs on a shared progress variable ``sigma``: per segment it advances by the *longest* step
any arm takes, so ``d sigma / dt`` bounds every arm's speed. ``sigma(t)`` is a jerk-limited,
time-optimal profile from rest to rest computed by Ruckig (the same trajectory generator franky
runs on the robot), which keeps velocity and acceleration continuous.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import SafetyError

FloatArray = NDArray[np.float64]

#: Resolution at which the profile is sampled before inverting it, seconds (one FR3 cycle).
_PROFILE_STEP = 0.001


def progress(positions: ArrayLike) -> FloatArray:
    """Shared progress ``sigma`` along a multi-arm path, metres, shape (M,).

    Parameters
    ----------
    positions : array-like, shape (A, M, 3)
        Every arm's samples, metres.

    Returns
    -------
    ndarray, shape (M,)
        ``sigma[0] = 0``; ``sigma[k+1] - sigma[k]`` is the longest step any arm takes between
        samples ``k`` and ``k+1``.
    """
    pts = np.asarray(positions, dtype=np.float64)
    steps = np.linalg.norm(np.diff(pts, axis=1), axis=-1).max(axis=0)
    return np.concatenate([[0.0], np.cumsum(steps)])


def parametrise(
    sigma: ArrayLike, *, velocity: float, acceleration: float, jerk: float
) -> FloatArray:
    """Times at which a rest-to-rest, jerk-limited profile passes each progress value.

    Parameters
    ----------
    sigma : array-like, shape (M,)
        Strictly increasing progress values, metres, starting at 0.
    velocity, acceleration, jerk : float
        Limits of ``d sigma/dt`` (m/s), its derivative (m/s^2) and second derivative (m/s^3).

    Returns
    -------
    ndarray, shape (M,)
        Strictly increasing times, seconds, ``times[0] == 0``.
    """
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    s = np.asarray(sigma, dtype=np.float64)
    if s.ndim != 1 or s.size < 2 or s[0] != 0.0 or np.any(np.diff(s) <= 0):
        raise SafetyError("the path's progress must start at 0 and increase strictly")
    for name, value in (("velocity", velocity), ("acceleration", acceleration), ("jerk", jerk)):
        if not (np.isfinite(value) and value > 0):
            raise SafetyError(f"time parametrisation needs a positive {name}, got {value}")
    inp = InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [float(s[-1])]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [float(velocity)]
    inp.max_acceleration = [float(acceleration)]
    inp.max_jerk = [float(jerk)]
    trajectory = Trajectory(1)
    result = Ruckig(1).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise SafetyError(f"Ruckig could not time the path ({result}); check the limits")
    duration = float(trajectory.duration)
    grid = np.linspace(0.0, duration, max(int(np.ceil(duration / _PROFILE_STEP)), 1) + 1)
    profile = np.array([trajectory.at_time(float(t))[0][0] for t in grid])
    profile = np.maximum.accumulate(profile)  # guard against round-off dips
    # Invert sigma(t) on its strictly increasing part; both ends are pinned exactly.
    keep = np.concatenate([[True], np.diff(profile) > 0])
    times = np.interp(s, profile[keep], grid[keep])
    times[0], times[-1] = 0.0, duration
    if np.any(np.diff(times) <= 0):
        # Two samples closer than the profile resolution: spread them by a microsecond each.
        times = np.maximum.accumulate(times + np.arange(times.size) * 1e-6)
        times -= times[0]
    return times


def speeds(times: ArrayLike, positions: ArrayLike) -> FloatArray:
    """Mean speed of each arm over each segment, m/s, shape (A, M-1)."""
    t = np.asarray(times, dtype=np.float64)
    pts = np.asarray(positions, dtype=np.float64)
    return np.linalg.norm(np.diff(pts, axis=1), axis=-1) / np.diff(t)
