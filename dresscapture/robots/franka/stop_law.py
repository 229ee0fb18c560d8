"""How far franky's Cartesian stop motion runs on, from the limits the backend sets.

franky's stop motions brake under the robot's limits with Ruckig's time-optimal jerk-limited
profile. dresscapture sets the Cartesian limits per axis (the robot file's ``max_acceleration``
and ``max_jerk`` divided by sqrt(3), :func:`~dresscapture.robots.franka.motions.per_axis`), so
the stop distance follows from the speed, its direction and those two numbers
(docs/real-arms.md, "Every stop ramps down with franky's stop motions").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.robots.franka.motions import per_axis


def stop_law(speed: float, acceleration: float, jerk: float) -> tuple[float, float]:
    """Duration (s) and distance (m) of the time-optimal jerk-limited stop along one axis
    from ``speed`` (m/s) at zero acceleration, under ``acceleration`` (m/s^2) and ``jerk``
    (m/s^3): the profile Ruckig plans for franky's stop motions.

    The braking ramps up at ``jerk``, holds ``acceleration`` where the speed allows it to be
    reached, and ramps down as the speed reaches zero: ``speed / acceleration + acceleration /
    jerk`` seconds (``2 sqrt(speed / jerk)`` when the speed is below ``acceleration**2 /
    jerk``). The speed falls point-symmetrically about the middle, so the distance is half the
    speed times the duration.
    """
    if not (speed >= 0 and acceleration > 0 and jerk > 0):
        raise ValueError(
            f"speed >= 0, acceleration > 0 and jerk > 0 expected, got {speed}, {acceleration}, "
            f"{jerk}"
        )
    if speed >= acceleration**2 / jerk:
        duration = speed / acceleration + acceleration / jerk
    else:
        duration = 2.0 * math.sqrt(speed / jerk)
    return duration, 0.5 * speed * duration


def cartesian_stop(
    velocity: ArrayLike, *, max_acceleration: float, max_jerk: float
) -> tuple[float, float]:
    """Duration (s) and distance (m) of franky's ``CartesianStopMotion`` from ``velocity``
    (3,), m/s, in the robot's base frame, under the robot file's ``max_acceleration`` (m/s^2)
    and ``max_jerk`` (m/s^3).

    franky's Cartesian generator limits x, y and z each on its own, and dresscapture gives each
    axis ``max_acceleration / sqrt(3)`` and ``max_jerk / sqrt(3)``. The axis with the longest
    :func:`stop_law` sets the stop's duration; with the other axes braking by the same profile
    shape, scaled, the end effector brakes along its line of motion and travels ``|velocity|``
    times half that duration. Along the diagonal this is docs/real-arms.md's 18.1 mm from the
    0.25 m/s cap (measured on the simulated pair: 16.8 mm); along one axis the whole speed
    brakes under one axis' limits, which takes longer (0.1 m/s: 3.5 mm diagonal, 5.3 mm along
    an axis).
    """
    v = np.abs(np.asarray(velocity, dtype=np.float64))
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"velocity must be 3 finite numbers, got {np.shape(velocity)}")
    a, j = per_axis(max_acceleration), per_axis(max_jerk)
    duration = max(stop_law(float(c), a, j)[0] for c in v)
    return duration, 0.5 * float(np.linalg.norm(v)) * duration
