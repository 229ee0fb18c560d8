"""Online re-planning: follow the policy's paths in the frame of an arm that moves.

The paper plans once, from the keypoints touched before the motion. When the person's arm
moves while being dressed, the dressing frame and the elbow angle ``psi`` move with it; a
re-planning follower re-estimates both from tracked keypoints and re-queries the GMRs
(:meth:`~dresscapture.policy.BimanualPolicy.query`) for the next targets:

* :class:`PoseSource` is where tracked keypoints come from: :class:`TruePoseSource` reads a
  simulated subject's true pose with a latency and Gaussian noise (seeded); a real tracker (a
  camera, motion capture) would implement the same one method.
* :class:`PlanFollower` is a driver (``step(state) -> targets``, as
  :func:`dresscapture.sim.expert.run_driver` runs it) that sweeps arm 1's azimuth ``phi1`` along
  a fixed time law and, at every step, sets both arms' targets from the policy's spherical
  prediction at that ``phi1`` in the current frame. ``update_period`` says how often the frame
  and ``psi`` are re-estimated: never (``None``: the static plan, the paper's), every control
  cycle (``0``), or e.g. every 0.1 s (10 Hz).

The time law is ``phi1(t) = start + (end - start) * s(t / T)`` with the smoothstep ``s``; ``T``
is set so that the longer of the two initial paths peaks at :data:`PEAK_SPEED_FRACTION` of the
replay speed cap.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from dresscapture.geometry import DressingFrame
from dresscapture.policy import BimanualPolicy
from dresscapture.robots.base import RobotState

FloatArray = NDArray[np.float64]
Keypoints3 = tuple[FloatArray, FloatArray, FloatArray]

#: Peak end-effector speed of the dressing sweep, as a fraction of the speed cap.
PEAK_SPEED_FRACTION = 0.9
#: Peak over mean speed of the smoothstep time law.
_SMOOTHSTEP_PEAK = 1.5


class PoseSource(Protocol):
    """Tracked arm keypoints: ``(wrist, elbow, shoulder)`` in world (m) as known at ``time``."""

    def keypoints(self, time: float) -> Keypoints3: ...


@dataclass
class TruePoseSource:
    """A simulated tracker: the true pose ``latency`` seconds ago plus isotropic Gaussian noise
    of ``noise`` metres per coordinate (seeded, so a trial is reproducible).

    ``true_pose(time)`` gives the subject's true keypoints at a (simulated) time.
    """

    true_pose: Callable[[float], Keypoints3]
    latency: float = 0.0
    noise: float = 0.0
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.latency < 0 or self.noise < 0:
            raise ValueError("latency and noise must not be negative")
        self._rng = np.random.default_rng(self.seed)

    def keypoints(self, time: float) -> Keypoints3:
        wrist, elbow, shoulder = self.true_pose(time - self.latency)
        if self.noise == 0:
            return wrist, elbow, shoulder
        jitter = self._rng.normal(0.0, self.noise, size=(3, 3))
        return wrist + jitter[0], elbow + jitter[1], shoulder + jitter[2]


def sweep_duration(paths: FloatArray, speed_cap: float) -> float:
    """Duration (s) of the sweep for paths (A, n, 3) under the time law of the module docstring."""
    length = float(np.max(np.sum(np.linalg.norm(np.diff(paths, axis=1), axis=2), axis=1)))
    return _SMOOTHSTEP_PEAK * length / (PEAK_SPEED_FRACTION * speed_cap)


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class PlanFollower:
    """A driver that dresses along the policy's paths in a frame it re-estimates (see the
    module docstring).

    Parameters
    ----------
    policy : BimanualPolicy
    source : PoseSource
    sweep : (float, float)
        ``phi1`` at the start and at the end, rad.
    duration : float
        ``T`` of the time law, s.
    update_period : float or None
        Re-estimate the frame every ``update_period`` s (0: every step); None never after the
        first.
    arms : tuple of int
        Which arms follow (arm 0 alone for the single-arm baseline).
    initial : keypoints, optional
        The frame to start from (the touched keypoints); default the source's first reading.
    truth : callable ``time -> keypoints``, optional
        The subject's true pose, to measure :attr:`max_tracking_error`.
    """

    def __init__(
        self,
        policy: BimanualPolicy,
        source: PoseSource,
        *,
        sweep: tuple[float, float],
        duration: float,
        update_period: float | None,
        arms: tuple[int, ...] = (0, 1),
        initial: Keypoints3 | None = None,
        truth: Callable[[float], Keypoints3] | None = None,
    ) -> None:
        if duration <= 0:
            raise ValueError("duration must be positive")
        self.policy, self.source, self.sweep = policy, source, sweep
        self.duration, self.update_period, self.arms = duration, update_period, arms
        self._initial = initial
        self._truth = truth
        self._start: float | None = None
        self._frame: DressingFrame | None = None
        self._updated = -np.inf
        self.max_tracking_error = 0.0
        """Largest distance (m) between an arm and where the policy would put it in the
        subject's true frame at that instant (needs ``truth``)."""
        self.frame_updates = 0

    def _targets(self, frame: DressingFrame, phi1: float) -> dict[int, FloatArray]:
        step = self.policy.query(frame.psi, phi1)
        points = {0: step.arm1, 1: step.arm2}
        out = {}
        for arm in self.arms:
            r, theta, phi = points[arm]
            out[arm] = frame.from_spherical(np.array([max(r, 0.0), np.clip(theta, 0, np.pi), phi]))
        return out

    def start_targets(self, keypoints: Keypoints3) -> dict[int, FloatArray]:
        """Where each arm starts, in the frame of ``keypoints``."""
        return self._targets(DressingFrame.from_keypoints(*keypoints), self.sweep[0])

    def planned_path(self, keypoints: Keypoints3, n: int = 200) -> tuple[FloatArray, FloatArray]:
        """The sweep as it runs in the frame of ``keypoints`` if nothing moves: ``n`` times
        (s from the sweep's start) and each following arm's targets at them, (A, n, 3) world."""
        if n < 2:
            raise ValueError("a planned path needs at least 2 samples")
        frame = DressingFrame.from_keypoints(*keypoints)
        times = np.linspace(0.0, self.duration, n)
        start, end = self.sweep
        points = [self._targets(frame, start + (end - start) * _smoothstep(t / self.duration))
                  for t in times]  # fmt: skip
        return times, np.array([[p[arm] for p in points] for arm in self.arms])

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        now = state.time
        if self._start is None:
            self._start = now
            self._frame = DressingFrame.from_keypoints(
                *(self._initial if self._initial is not None else self.source.keypoints(now))
            )
            self._updated = now
        elapsed = now - self._start
        if elapsed > self.duration:
            return None
        if self.update_period is not None and now - self._updated >= self.update_period:
            self._frame = DressingFrame.from_keypoints(*self.source.keypoints(now))
            self._updated = now
            self.frame_updates += 1
        assert self._frame is not None
        s = _smoothstep(elapsed / self.duration)
        phi1 = self.sweep[0] + (self.sweep[1] - self.sweep[0]) * s
        targets = self._targets(self._frame, phi1)
        if self._truth is not None:
            ideal = self._targets(DressingFrame.from_keypoints(*self._truth(now)), phi1)
            for arm in self.arms:
                error = float(np.linalg.norm(state.arms[arm].ee_position - ideal[arm]))
                self.max_tracking_error = max(self.max_tracking_error, error)
        return targets
