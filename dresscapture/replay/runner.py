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

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError, SafetyError
from dresscapture.replay.planning import ReplayPlan
from dresscapture.replay.watch import EndReason, Watch
from dresscapture.robots.base import Backend, RobotState, arm_label
from dresscapture.scheduling import raise_scheduling, restore_scheduling, scheduling

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)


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
        Wall time from the stop request until ``backend.stop()`` returned — on the real pair,
        until every arm's stop motion brought it to rest —, s.
    max_lag : ndarray, shape (A,)
        How far each arm's trajectory generator fell behind the schedule, s of plan time (zeros
        where the backend reports no commanded position: the twin keeps the schedule).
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
    max_lag: FloatArray | None = None

    @property
    def ok(self) -> bool:
        """True when the path ran to its end."""
        return self.reason is EndReason.COMPLETED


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
        The calling thread watches the motion: it runs at the backend's consumer priority
        meanwhile (:attr:`Backend.consumer_priority`), and the backend halts the arms should it
        stop draining their states (:meth:`Backend.watch_drains`).
        """
        saved = scheduling()
        raised = raise_scheduling(self.backend.consumer_priority)
        try:
            return self._run(timeout)
        finally:
            self.backend.watch_drains(False)
            if raised:
                restore_scheduling(saved)

    def _run(self, timeout: float | None) -> ReplayResult:
        plan, backend = self.plan, self.backend
        backend.require_connected()
        _require_rest(backend, plan.path.arms)
        current = backend.read_state()
        for row, arm in enumerate(plan.path.arms):
            off = float(np.linalg.norm(current.arms[arm].ee_position - plan.path.positions[row, 0]))
            if off > plan.limits.start_tolerance:
                raise SafetyError(
                    f"{arm_label(arm)} is {off * 100:.1f} cm from where this plan starts; it "
                    "moved since "
                    "planning — plan the replay again"
                )
        watch = Watch(plan)
        limit = timeout if timeout is not None else 2.0 * plan.path.duration + 5.0
        clock = _Clock(plan.path.duration, backend.info.control_rate_hz)
        reason, message = EndReason.COMPLETED, "the path ran to its end"
        backend.drain(timeout=0.0)  # discard what came before the start
        clock.begin(backend.read_state().time, time.monotonic())
        deadline = time.monotonic() + limit
        # Starting the motions and a stop exclude each other: a stop that came first means they
        # never start (the loop below then ends as stopped), one that comes while they start
        # halts them once they run. Else a stop between the plan's hand-over and this point
        # would halt arms at rest, and the path would then run unwatched.
        refused: BaseException | None = None
        with self._stop_lock:
            if not self._stop_requested.is_set():
                try:
                    backend.follow(plan.path)
                    backend.watch_drains(True)
                except BaseException as error:
                    refused = error
        if refused is not None:
            # One arm may have started before the other refused: halt whatever moves.
            self.stop()
            raise refused
        # The plan's clock starts when the motions did, not when follow() was called: on a
        # busy machine building and starting them takes a noticeable part of a second, and the
        # guard would read that delay as the arms trailing their path.
        watch.t0 = backend.read_state().time

        def judge(states: Sequence[RobotState]) -> tuple[EndReason, str] | None:
            """Hand ``states`` on, then the watch's verdict on them (None: carry on)."""
            if not states:
                return None
            clock.advance(states[-1].time)
            if self.on_states is not None:
                self.on_states(states)
            return watch.check_many(states)

        try:
            while True:
                if self._stop_requested.is_set():
                    reason, message = EndReason.STOPPED, "stopped by the operator"
                    break
                # drain() raises a robot error or a lost arm before its states are judged.
                verdict = judge(backend.drain(timeout=0.05))
                if verdict is not None:
                    reason, message = verdict
                    self.stop()
                    break
                if self._stop_requested.is_set():
                    reason, message = EndReason.STOPPED, "stopped by the operator"
                    break
                if backend.motion_finished():
                    if self._stop_requested.is_set():
                        # A stop ended the motion: stop() asks before it halts the arms.
                        reason, message = EndReason.STOPPED, "stopped by the operator"
                        break
                    verdict = judge(backend.drain(timeout=0.0))
                    if verdict is not None:
                        reason, message = verdict
                        self.stop()
                    break
                overdue = clock.overdue()
                if overdue is None and time.monotonic() > deadline:
                    overdue = clock.late(time.monotonic(), limit)
                if overdue is not None:
                    # A pending robot error is the truth, not the time: drain raises it first.
                    verdict = judge(backend.drain(timeout=0.0))
                    reason, message = verdict or (EndReason.TIMEOUT, overdue)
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
            max_lag=watch.max_lag,
        )


def robot_time_limit(duration: float) -> float:
    """Robot-clock time a replay of a ``duration`` s path may take before it ends as overdue,
    s: twice the path, and at least 5 s more (a generator that lost time runs late, see
    :class:`dresscapture.replay.watch.Watch`)."""
    return duration + max(5.0, duration)


#: Below this share of the expected control cycles the robot side counts as having fallen behind.
_BEHIND = 0.9


class _Clock:
    """The robot's clock during a replay against the wall clock: is the path overdue, and why.

    ``overdue`` judges the robot clock (the arms had the path's time and more and did not
    finish); ``late`` judges a wall-clock deadline and tells a robot side that delivered too
    few control cycles (a slow or stalling robot, simulation or network) from a path that did
    not finish although the cycles came.
    """

    def __init__(self, duration: float, rate_hz: float) -> None:
        self.duration = duration
        self.rate_hz = rate_hz
        self.robot_limit = robot_time_limit(duration)
        self.robot_start = 0.0
        self.wall_start = 0.0
        self.robot_now = 0.0

    def begin(self, robot_time: float, wall_time: float) -> None:
        self.robot_start = self.robot_now = robot_time
        self.wall_start = wall_time

    def advance(self, robot_time: float) -> None:
        self.robot_now = max(self.robot_now, robot_time)

    @property
    def robot_elapsed(self) -> float:
        return self.robot_now - self.robot_start

    def overdue(self) -> str | None:
        if self.robot_elapsed <= self.robot_limit:
            return None
        return (
            f"the {self.duration:.1f} s path did not finish within {self.robot_limit:.1f} s of "
            "the robot's clock; the arms were stopped — check the robot's state and recover "
            "before trying again"
        )

    def late(self, wall_time: float, limit: float) -> str:
        wall = wall_time - self.wall_start
        delivered = round(self.robot_elapsed * self.rate_hz)
        expected = round(wall * self.rate_hz)
        if delivered < _BEHIND * expected:
            return (
                f"replay fell behind: the robot delivered {delivered} of {expected} expected "
                f"control cycles in {wall:.1f} s (its clock ran at "
                f"{100 * delivered / max(expected, 1):.0f} % of real time), so the "
                f"{self.duration:.1f} s path did not finish within {limit:.1f} s; the arms were "
                "stopped — check the network to the robot and the load of this computer "
                "(`dresscapture robot check`), then replay again"
            )
        return (
            f"the path did not finish within {limit:.1f} s; the arms were stopped — check the "
            "robot's state and recover before trying again"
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
                f"{arm_label(arm)} is moving ({speed / dt:.3f} m/s); let it come to rest (hands "
                "off "
                "the arms) and start the replay again"
            )
