"""Touching a point with an arm's tool tip: the calibration's marks and the person's keypoints.

A touch is taken once the arm holds still (:mod:`dresscapture.stillness`, on the backend's
clock) and is the tool tip's mean over that still stretch; a robot that stops sending states is
an error that names the arm. :func:`capture_points` touches the calibration's marks with every
arm in turn (:func:`dresscapture.calibration.three_point_calibration` turns them into base poses).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.calibration import tool_point
from dresscapture.errors import BackendError
from dresscapture.robots.base import Backend, FloatArray, arm_label
from dresscapture.stillness import Stillness, StillnessTracker

#: A touch, and a keypoint capture (:meth:`dresscapture.capture.Recorder.capture_keypoint`),
#: gives up when no state arrived for this long (wall clock), s: the robot is gone.
NO_STATE_TIMEOUT = 2.0


def touch(
    backend: Backend,
    arm: int,
    tool_offset: ArrayLike = (0.0, 0.0, 0.0),
    stillness: Stillness | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The tool tip of ``arm`` once it holds still, averaged over the still stretch.

    Waits until the tool tip moved slower than ``stillness.speed`` for ``stillness.hold``
    seconds of the backend's clock (:mod:`dresscapture.stillness`) and raises
    :class:`~dresscapture.stillness.NotSettledError` if it does not within
    ``stillness.timeout`` seconds of that clock.

    Returns ``(world, base)`` positions (3,), m: in the world frame and in the arm's base frame.
    """
    tracker = StillnessTracker(stillness or Stillness())
    backend.drain(timeout=0.0)
    last_new = time.monotonic()
    while True:
        states = backend.drain(timeout=0.05)
        now = time.monotonic()
        if states:
            last_new = now
        elif now - last_new > NO_STATE_TIMEOUT:
            raise BackendError(
                f"no state from the robot for {NO_STATE_TIMEOUT:.0f} s while touching with "
                f"{arm_label(arm)}; check the connection (`dresscapture robot check`)"
            )
        for state in states:
            tracker.add(state.time, tool_point(state.arms[arm].ee_pose, tool_offset))
        if tracker.settled():
            break
        if tracker.timed_out:
            raise tracker.refusal(arm_label(arm))
    world = tracker.point()
    base_inv = np.linalg.inv(backend.info.arms[arm].base_pose)
    return world, base_inv[:3, :3] @ world + base_inv[:3, 3]


def capture_points(
    backend: Backend,
    tool_offset: ArrayLike,
    wait: Callable[[int, int], None],
    n_points: int = 3,
) -> list[FloatArray]:
    """Touch ``n_points`` points with every arm; per arm the points (n, 3) in its base frame.

    ``wait(point, arm)`` returns once the operator holds arm ``arm``'s tool tip on point
    ``point`` (the CLI asks for Enter; the app for a click).
    """
    n_arms = len(backend.info.arms)
    touched: list[list[FloatArray]] = [[] for _ in range(n_arms)]
    for point in range(n_points):
        for arm in range(n_arms):
            wait(point, arm)
            touched[arm].append(touch(backend, arm, tool_offset)[1])
    return [np.stack(points) for points in touched]
