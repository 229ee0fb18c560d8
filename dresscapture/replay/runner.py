"""Execute a :class:`ReplayPlan` on a backend and watch it until it ends.

The backend runs the motion (on the real arms franky's C++ loop, on the twin the simulation); this
loop only *watches* the states it drains: the measured end effectors against the GMR band, the
workspace box and the speed cap. Any violation, a robot error, a timeout or :meth:`Replay.stop`
halts both arms through ``backend.stop()``.

Example::

    plan = plan_replay(path.positions, robot.read_state(), robot.info.arms, limits,
                       covariances=path.covariances)
    print("\\n".join(plan.preview.lines()))
    result = Replay(robot, plan).run()
    print(result.reason, result.peak_speed)
"""

from __future__ import annotations

import collections
import enum
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError, SafetyError
from dresscapture.replay.planning import ReplayPlan
from dresscapture.robots.base import Backend, RobotState

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)

#: How far behind (s) and ahead of its schedule the guard looks for the closest planned point.
LAG_WINDOW = 0.5
LEAD_WINDOW = 0.1
#: Window over which the measured end-effector speed is taken, seconds (robot clock): 50
#: control cycles (a 20 Hz speed), so that one sample paired a cycle early or late between two
#: arms' clocks does not read as a speed spike.
SPEED_WINDOW = 0.05


class EndReason(enum.Enum):
    """Why a replay ended."""

    COMPLETED = "completed"
    STOPPED = "stopped"
    """:meth:`Replay.stop` (the stop button)."""
    GUARD = "guard"
    """The measured end effector left the GMR uncertainty band by more than the margin."""
    WORKSPACE = "workspace"
    SPEED = "speed"
    """The measured end-effector speed exceeded the cap."""
    ERROR = "error"
    """The robot reported an error or the connection was lost."""
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class ReplayResult:
    """What a replay actually did.

    Attributes
    ----------
    reason : EndReason
    message : str
        Why it ended, in words an operator can act on.
    times : ndarray, shape (K,)
        Robot time of each executed state since the motion started, s.
    seq : ndarray, shape (K,)
        The states' control-cycle counters.
    positions : ndarray, shape (A, K, 3)
        Measured end-effector positions of the moving arms, world frame, m.
    arms : tuple of int
    peak_speed : ndarray, shape (A,)
        Highest measured end-effector speed of each moving arm (over a 50 ms window), m/s.
    max_deviation : ndarray, shape (A,)
        Largest distance from the planned path (its part scheduled around that time), m.
    stop_latency : float or None
        Wall time from the stop request until ``backend.stop()`` returned, s.
    """

    reason: EndReason
    message: str
    times: FloatArray
    seq: NDArray[np.int64]
    positions: FloatArray
    arms: tuple[int, ...]
    peak_speed: FloatArray
    max_deviation: FloatArray
    stop_latency: float | None

    @property
    def ok(self) -> bool:
        """True when the path ran to its end."""
        return self.reason is EndReason.COMPLETED


class _Watch:
    """Per-state checks: band, workspace, speed. Accumulates what was executed."""

    def __init__(self, plan: ReplayPlan) -> None:
        self.plan = plan
        self.arms = plan.path.arms
        self.t0: float | None = None
        self.times: list[float] = []
        self.seq: list[int] = []
        self.positions: list[FloatArray] = []
        n = len(self.arms)
        self.peak_speed = np.zeros(n)
        self.max_deviation = np.zeros(n)
        # Per arm, the samples that carry a new measurement: (time, position) pairs.
        self._tracks: list[collections.deque[tuple[float, FloatArray]]] = [
            collections.deque() for _ in range(n)
        ]

    def _speed(self, row: int, t: float, position: FloatArray) -> float | None:
        """Speed of one arm over :data:`SPEED_WINDOW`, or ``None`` until a window has passed.

        A sample whose position repeats the previous one exactly is a state the backend paired
        again while that arm's next one was missing (a gap), not a measurement: it is skipped,
        so the speed is taken between the arm's real samples at their own times.
        """
        track = self._tracks[row]
        if track and np.array_equal(track[-1][1], position):
            return None
        track.append((t, position))
        while len(track) > 2 and t - track[1][0] >= SPEED_WINDOW:
            track.popleft()
        start_t, start_p = track[0]
        if t - start_t < SPEED_WINDOW:
            return None
        return float(np.linalg.norm(position - start_p) / (t - start_t))

    def nominal(self, t: float, measured: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Closest planned positions (A, 3) and their band covariances (A, 3, 3).

        The closest point of each arm's planned path among the samples planned for
        ``[t - LAG_WINDOW, t + LEAD_WINDOW]``: the guard asks whether the arm left the band
        around the path, not how far it trails the schedule (a slow controller lags without
        leaving the path; the timeout catches an arm that does not get there at all).
        """
        path = self.plan.path
        times = path.times
        lo = int(np.clip(np.searchsorted(times, t - LAG_WINDOW) - 1, 0, times.size - 2))
        hi = int(np.clip(np.searchsorted(times, t + LEAD_WINDOW, side="right") + 1, lo + 2, None))
        hi = min(hi, times.size)
        start = path.positions[:, lo : hi - 1]  # (A, S, 3) segment starts
        step = path.positions[:, lo + 1 : hi] - start
        length2 = np.maximum(np.einsum("asi,asi->as", step, step), 1e-18)
        u = np.clip(np.einsum("asi,asi->as", measured[:, None] - start, step) / length2, 0, 1)
        closest = start + u[..., None] * step
        best = np.argmin(np.linalg.norm(measured[:, None] - closest, axis=-1), axis=1)  # (A,)
        rows = np.arange(len(self.arms))
        pos = closest[rows, best]
        cov = self.plan.band[rows, lo + best + (u[rows, best] >= 0.5)]
        return pos, cov

    def check(self, state: RobotState) -> tuple[EndReason, str] | None:
        if self.t0 is None:
            self.t0 = state.time
        t = state.time - self.t0
        measured = np.stack([state.arms[a].ee_position for a in self.arms])
        self.times.append(t)
        self.seq.append(state.seq)
        self.positions.append(measured)
        limits = self.plan.limits
        # Speed over a window of the robot clock, from each arm's own measurements.
        for row, arm in enumerate(self.arms):
            speed = self._speed(row, t, measured[row])
            if speed is None:
                continue
            self.peak_speed[row] = max(self.peak_speed[row], speed)
            if speed > limits.speed_cap:
                return EndReason.SPEED, (
                    f"arm {arm} moved at {speed:.3f} m/s, above the {limits.speed_cap:.3f} m/s "
                    "cap; check the arm is free to move and that no one pushed it, then replay "
                    "at a lower speed"
                )
        nominal, cov = self.nominal(t, measured)
        deviation = measured - nominal
        distance = np.linalg.norm(deviation, axis=-1)
        self.max_deviation = np.maximum(self.max_deviation, distance)
        direction = deviation / np.maximum(distance, 1e-12)[:, None]
        spread = np.sqrt(np.maximum(np.einsum("ai,aij,aj->a", direction, cov, direction), 0.0))
        excess = distance - limits.guard_sigmas * spread
        worst = int(np.argmax(excess))
        if excess[worst] > limits.guard_margin:
            return EndReason.GUARD, (
                f"arm {self.arms[worst]} is {distance[worst] * 100:.1f} cm from its planned "
                f"path, {excess[worst] * 100:.1f} cm outside the model's uncertainty band "
                f"(margin {limits.guard_margin * 100:.1f} cm); something blocks the arm or the "
                "person moved — check the scene, measure the keypoints again and re-plan"
            )
        if limits.workspace is not None:
            clear = limits.workspace.clearance(measured)
            out = int(np.argmin(clear))
            if clear[out] < 0:
                return EndReason.WORKSPACE, (
                    f"arm {self.arms[out]} left the workspace box at "
                    f"{measured[out].round(3).tolist()}; check the scene and the calibration"
                )
        return None


class Replay:
    """One execution of a plan; :meth:`stop` may be called from any thread."""

    def __init__(
        self,
        backend: Backend,
        plan: ReplayPlan,
        *,
        on_states: Callable[[Sequence[RobotState]], None] | None = None,
    ) -> None:
        self.backend = backend
        self.plan = plan
        self.on_states = on_states
        self._stop_requested = threading.Event()
        self._stop_latency: float | None = None
        self._stop_lock = threading.Lock()

    def stop(self) -> None:
        """Halt both arms now (the stop button); the running :meth:`run` then returns."""
        with self._stop_lock:
            if self._stop_requested.is_set():
                return
            self._stop_requested.set()
            started = time.perf_counter()
            self.backend.stop()
            self._stop_latency = time.perf_counter() - started
            _log.info("replay stopped; backend.stop() took %.3f ms", self._stop_latency * 1e3)

    def run(self, timeout: float | None = None) -> ReplayResult:
        """Execute the plan and block until it ends; see :class:`ReplayResult`.

        Raises :class:`SafetyError` (nothing moved) if the arms are no longer at the plan's start.
        """
        plan, backend = self.plan, self.backend
        backend.require_connected()
        _require_rest(backend, plan.path.arms)
        current = backend.read_state()
        for row, arm in enumerate(plan.path.arms):
            off = float(np.linalg.norm(current.arms[arm].ee_position - plan.path.positions[row, 0]))
            if off > plan.limits.start_tolerance:
                raise SafetyError(
                    f"arm {arm} is {off * 100:.1f} cm from where this plan starts; it moved since "
                    "planning — plan the replay again"
                )
        watch = _Watch(plan)
        limit = timeout if timeout is not None else 2.0 * plan.path.duration + 5.0
        reason, message = EndReason.COMPLETED, "the path ran to its end"
        backend.drain(timeout=0.0)  # discard what came before the start
        deadline = time.monotonic() + limit
        backend.follow(plan.path)
        try:
            while True:
                if self._stop_requested.is_set():
                    reason, message = EndReason.STOPPED, "stopped by the operator"
                    break
                states = backend.drain(timeout=0.05)
                if self.on_states is not None and states:
                    self.on_states(states)
                verdict = None
                for state in states:
                    verdict = watch.check(state)
                    if verdict is not None:
                        break
                if verdict is not None:
                    reason, message = verdict
                    self.stop()
                    break
                if self._stop_requested.is_set():
                    reason, message = EndReason.STOPPED, "stopped by the operator"
                    break
                if backend.motion_finished():
                    for state in backend.drain(timeout=0.0):
                        verdict = watch.check(state)
                        if verdict is not None:
                            reason, message = verdict
                            self.stop()
                            break
                    break
                if time.monotonic() > deadline:
                    reason = EndReason.TIMEOUT
                    message = (
                        f"the path did not finish within {limit:.1f} s; the arms were stopped — "
                        "check the robot's state and recover before trying again"
                    )
                    self.stop()
                    break
        except BackendError as error:
            reason, message = EndReason.ERROR, str(error)
            try:
                self.stop()
            except BackendError:
                _log.exception("stop after a robot error failed too")
        except BaseException:
            # Anything else (the session sink failed, Ctrl+C): halt the arms, keep the error.
            try:
                self.stop()
            except Exception:
                _log.exception("stop while leaving the replay after an error failed")
            raise
        with self._stop_lock:  # a stop from another thread may still be halting the arms
            stop_latency = self._stop_latency
        n = len(plan.path.arms)
        positions = np.stack(watch.positions, axis=1) if watch.positions else np.zeros((n, 0, 3))
        return ReplayResult(
            reason=reason,
            message=message,
            times=np.asarray(watch.times, dtype=np.float64),
            seq=np.asarray(watch.seq, dtype=np.int64),
            positions=positions,
            arms=plan.path.arms,
            peak_speed=watch.peak_speed,
            max_deviation=watch.max_deviation,
            stop_latency=stop_latency,
        )


#: Fastest an arm may move when a replay starts, m/s, and over how long that is measured, s.
REST_SPEED = 0.01
REST_WINDOW = 0.05


def _require_rest(backend: Backend, arms: Sequence[int]) -> None:
    """Raise :class:`SafetyError` unless the arms are at rest (nobody moves them, no motion)."""
    backend.drain(timeout=0.0)
    states: list[RobotState] = []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        states += backend.drain(timeout=REST_WINDOW)
        if len(states) >= 2 and states[-1].time - states[0].time >= REST_WINDOW:
            break
    if len(states) < 2 or states[-1].time <= states[0].time:
        return  # too few states to tell; the start-position check still applies
    dt = states[-1].time - states[0].time
    for arm in arms:
        speed = np.linalg.norm(states[-1].arms[arm].ee_position - states[0].arms[arm].ee_position)
        if speed / dt > REST_SPEED:
            raise SafetyError(
                f"arm {arm} is moving ({speed / dt:.3f} m/s); let it come to rest (hands off "
                "the arms) and start the replay again"
            )
