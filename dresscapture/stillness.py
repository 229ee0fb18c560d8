"""Is the touching point at rest? The test every keypoint and calibration touch passes first.

A point touched with an arm is taken only once that arm has held still: over the last
``hold`` seconds of the backend's own clock (the robot's clock on the real arms, simulated time
on the twin) the tool tip moved slower than ``speed`` everywhere, each speed taken over
``window`` seconds. The captured point is the mean over that still stretch. An arm that does not
settle within ``timeout`` seconds of its clock is refused with a message saying how fast it
still moved.

Judging on the backend's clock, not the wall clock, keeps the test the same on a loaded machine
or a slow simulation: 0.3 s of stillness means 300 control cycles at rest.

Example::

    tracker = StillnessTracker(Stillness())
    for state in states:
        tracker.add(state.time, tool_point(state.arms[0].ee_pose, offset))
    if tracker.settled():
        point = tracker.point()
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import GeometryError

FloatArray = NDArray[np.float64]


class NotSettledError(GeometryError):
    """The touching arm did not hold still long enough to take the point (a refused point,
    like a degenerate keypoint: the operator takes it again)."""


@dataclass(frozen=True)
class Stillness:
    """When a touched point counts as held still.

    The defaults accept a hand holding a tool tip on a body part (physiological tremor moves it
    well under a millimetre, about 1 mm/s) and reject an arm still coasting onto the point.
    """

    speed: float = 0.005
    """Fastest the tool tip may move while it counts as still, m/s."""
    hold: float = 0.3
    """How long it must stay that slow before the point is taken, s (backend clock)."""
    window: float = 0.02
    """Interval each speed is measured over, s (20 control cycles: one cycle's noise does not
    read as motion)."""
    timeout: float = 5.0
    """How long to wait for the arm to settle before refusing, s (backend clock)."""

    def __post_init__(self) -> None:
        for name in ("speed", "hold", "window", "timeout"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Stillness.{name} must be a positive number, got {value}")
        if self.window >= self.hold:
            raise ValueError(
                f"Stillness.window ({self.window} s) must be below hold ({self.hold} s)"
            )
        if self.timeout < self.hold:
            raise ValueError(
                f"Stillness.timeout ({self.timeout} s) must be at least hold ({self.hold} s)"
            )


class StillnessTracker:
    """Samples of one touching point on the backend's clock, and whether it has settled."""

    def __init__(self, stillness: Stillness, *, start: float | None = None) -> None:
        self.stillness = stillness
        self._times: collections.deque[float] = collections.deque()
        self._points: collections.deque[FloatArray] = collections.deque()
        self.first_time: float | None = start
        """Backend time the wait began, s (the first sample's unless given): ``timeout``
        counts from here, while samples from before it may still count towards ``hold``."""
        self.latest_speed = float("nan")

    def add(self, time: float, point: ArrayLike) -> None:
        """One sample: backend time (s) and the point (3,), m. Older samples than needed drop."""
        p = np.asarray(point, dtype=np.float64)
        if self._times and time <= self._times[-1]:
            return  # a repeated state (a gap the backend filled), not a new measurement
        if self.first_time is None:
            self.first_time = time
        self._times.append(time)
        self._points.append(p)
        keep = self.stillness.hold + self.stillness.window
        while len(self._times) > 2 and time - self._times[1] >= keep:
            self._times.popleft()
            self._points.popleft()

    @property
    def elapsed(self) -> float:
        """Backend time since the first sample, s."""
        if self.first_time is None:
            return 0.0
        return self._times[-1] - self.first_time

    def _speeds(self) -> FloatArray:
        """Speeds (m/s) over ``window`` within the last ``hold`` s; empty until that is covered."""
        times = np.asarray(self._times)
        if times.size < 2 or times[-1] - times[0] < self.stillness.hold:
            return np.zeros(0)
        points = np.asarray(self._points)
        start = times[-1] - self.stillness.hold
        first = int(np.searchsorted(times, start, side="left"))
        ends = np.searchsorted(times, times[first:] + self.stillness.window, side="left")
        valid = ends < times.size
        if not np.any(valid):
            return np.zeros(0)
        a = np.arange(first, times.size)[valid]
        b = ends[valid]
        return np.linalg.norm(points[b] - points[a], axis=-1) / (times[b] - times[a])

    def settled(self) -> bool:
        """True when the point moved slower than ``speed`` for the last ``hold`` s."""
        speeds = self._speeds()
        if speeds.size == 0:
            return False
        self.latest_speed = float(speeds.max())
        return self.latest_speed < self.stillness.speed

    @property
    def timed_out(self) -> bool:
        """True once ``timeout`` s of backend time passed without settling."""
        return self.elapsed >= self.stillness.timeout

    def point(self) -> FloatArray:
        """Mean of the points over the last ``hold`` s, (3,), m."""
        times = np.asarray(self._times)
        first = int(np.searchsorted(times, times[-1] - self.stillness.hold, side="left"))
        return np.asarray(self._points, dtype=np.float64)[first:].mean(axis=0)

    def refusal(self, who: str) -> NotSettledError:
        """The error for a point that never settled, naming ``who`` (e.g. ``"arm 1"``)."""
        speed = self.latest_speed
        moving = f" (still moving at {speed * 1000:.1f} mm/s)" if np.isfinite(speed) else ""
        return NotSettledError(
            f"{who} did not hold still for {self.stillness.hold:.1f} s within "
            f"{self.stillness.timeout:.0f} s{moving}; hold the tool tip still on the point "
            f"(slower than {self.stillness.speed * 1000:.0f} mm/s) and take it again"
        )
