"""One FR3 arm and its hand through franky: connection, state reader, motions, gripper.

The 1 kHz control loop is franky's C++ thread; no Python runs inside it (no per-cycle Python
callbacks). A reader thread copies franky's newest state out of its buffer as fast as the robot
clock advances and hands it to the backend, tagged with the robot's own millisecond clock, so a
state the reader missed shows as a gap and never delays the robot.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError
from dresscapture.geometry import closest_on_segments
from dresscapture.robots.base import ArmState
from dresscapture.robots.franka import messages, motions
from dresscapture.robots.franka.collision import CollisionBehavior
from dresscapture.robots.franka.config import FrankaArmConfig, FrankaConfig
from dresscapture.robots.franka.end_effector import ReportedLoad, check_load, check_stroke
from dresscapture.robots.franka.hostlock import HostLock
from dresscapture.robots.franka.scheduling import (
    CONTROL_PRIORITY,
    raise_scheduling,
    restore_scheduling,
    scheduling,
)

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)

#: How often the reader asks franky whether a running motion failed, s.
_POLL_MOTION_PERIOD = 0.005
#: Pause between two state reads, s: short while waiting for the next cycle, longer right after
#: a fresh state (the robot clock advances every 1 ms).
_READ_PAUSE = 0.0002
_FRESH_PAUSE = 0.0006

#: How long a stop (a stop motion or ``robot.stop()``) may take to end the running motion, s
#: (franky's TorqueStopMotion ends after at most 2 s of robot time; a slow simulated robot runs
#: slower than the wall clock, and a busy computer delays the control thread's last cycles).
STOP_TIMEOUT = 5.0

#: How many times in a row a hold is started again after franky's trajectory planner failed on
#: it. A planner failure ends the motion as ``robot.stop()`` does — libfranka's control loop
#: catches it and sends StopMove (``ControlLoop::operator()``, ``Robot::Impl::cancelMotion``),
#: so the robot stands and holds where it is, with no reflex and nothing to recover. franky
#: plans each Cartesian motion from the commanded state of its first cycle and extrapolates
#: cycles its control thread missed; on a busy computer that state can be one Ruckig cannot
#: synchronise ("Motion planner failed with error code -111"). A hold is the pose the arm
#: stands at, so it starts again from there; a planner that keeps failing is a fault.
HOLD_RESTARTS = 3
#: How often in a row a replay's joint motion is started again after franky's planner failed
#: inside it. franky extrapolates the cycles its control thread missed from the robot's desired
#: joint state (``PositionWaypointMotion::extrapolateMotion``); on a busy computer a joint motion
#: then fails now and then (on the simulated pair beside one busy process 2-3 of 20 short
#: moves, a Cartesian one 0 of 20). The robot stopped where it was; the rest of the same checked
#: joint path starts from the waypoint the arm was heading for, under the same limits, watched
#: by the same guard. A planner that keeps failing is the replay's error.
REPLAY_RESTARTS = 3

#: After a grasp, how long the fingers may take to come to rest, s, and the finger speed under
#: which they count as at rest, m/s (2 % of the default finger speed, ``gripper_speed``).
_GRASP_SETTLE = 1.0
_FINGERS_AT_REST = 0.001

#: How long the connection to a robot or a hand may take, s. libfranka's connect is one request
#: and its answer, which it awaits without end (``Network::tcpBlockingReceiveResponse``): a
#: robot that accepts the connection and never answers (franky-sim while another client holds
#: it; a control box busy with another client or still booting) would otherwise stop the
#: program for good. The answer takes milliseconds.
CONNECT_TIMEOUT = 20.0

#: ``on_state(arm index, robot clock ms, state, wall time it was read in s)``.
StateSink = Callable[[int, int, ArmState, float], None]


class FaultSink(Protocol):
    """``on_fault(arm index, error, robot_alive=...)``: ``robot_alive`` when the robot still
    runs its motion (this program, not the robot, failed)."""

    def __call__(self, index: int, error: BackendError, *, robot_alive: bool = False) -> None: ...


def import_franky() -> Any:
    """The franky module, or a :class:`BackendError` saying how to install it."""
    try:
        import franky
    except ImportError as error:
        raise BackendError(
            "the real-arm backend needs franky (the franky-control package); run scripts/setup, "
            f"or `pip install franky-control` ({error})"
        ) from error
    return franky


class ConnectTimeout(TimeoutError):
    """A robot or hand accepted the connection but did not answer libfranka's connect."""


def open_within(open_: Callable[[], Any], what: str, host: str) -> Any:
    """``open_()`` (a franky ``Robot`` or ``Gripper``) on a thread of its own, or
    :class:`ConnectTimeout` after :data:`CONNECT_TIMEOUT` s. A connection that is made after
    that is let go at once: a robot serving one client at a time would be held by it."""
    result: dict[str, Any] = {}
    lock = threading.Lock()
    done = threading.Event()

    def run() -> None:
        try:
            value = open_()
        except BaseException as error:  # handed to the caller
            value, result["error"] = None, error
        with lock:
            if not result.get("abandoned"):
                result["value"] = value
            value = None  # an abandoned connection closes here
            done.set()

    threading.Thread(target=run, name=f"franka-connect-{what}-{host}", daemon=True).start()
    if not done.wait(CONNECT_TIMEOUT):
        with lock:
            if not done.is_set():
                result["abandoned"] = True
                raise ConnectTimeout(
                    f"the {what} accepted the connection but did not answer libfranka's "
                    f"connect within {CONNECT_TIMEOUT:g} s"
                )
    if "error" in result:
        raise result["error"]
    return result["value"]


class FrankaArm:
    """One connected arm. Created by :class:`~dresscapture.robots.franka.FrankaBackend`."""

    def __init__(
        self,
        index: int,
        config: FrankaArmConfig,
        shared: FrankaConfig,
        on_state: StateSink,
        on_fault: FaultSink,
    ) -> None:
        self.index = index
        self.config = config
        self.shared = shared
        self._on_state = on_state
        self._on_fault = on_fault
        self._franky: Any = None
        self.robot: Any = None
        self.hand: Any = None
        self.width = 0.0
        self.max_width = 0.08
        self.t0_ms = 0
        self.last_ms = 0
        self.last_state_wall = 0.0
        self.reading_since = 0.0
        """When the reader entered franky's state call (monotonic s), 0 while outside it: a
        reader inside it for long waits on the robot, not on this process."""
        self.latest: ArmState | None = None
        self.host_lock = HostLock(config.host)
        self.reader_realtime: bool | None = None
        """Whether the state reader got realtime priority (None before it started): without
        it a busy computer makes it miss control cycles (see the real-time set-up)."""
        self.torque_motion = False
        """Whether the motion started last is a torque motion (its stop motion is one too)."""
        self.joint_motion = False
        """Whether the motion started last commands joint positions (a replay's; its stop
        motion is ``JointStopMotion``)."""
        self.holding = False
        """Whether the motion started last is a hold (:meth:`start_hold`)."""
        self.hold_restarts = 0
        """How often the running hold was started again after a planner failure."""
        self.replay_waypoints: tuple[NDArray[np.int64], FloatArray, FloatArray] | None = None
        """The running replay's joint waypoints (times ms, joints, velocities) with its start
        posture first, while its path runs (:meth:`start_replay`)."""
        self.replay_restarts = 0
        """How often the running replay was started again after a planner failure."""
        # Held while a motion or a stop motion is started, and while the reader decides what a
        # failed motion means: a hold started again never replaces a stop motion.
        self._motion_lock = threading.RLock()
        self.last_stop_motion = ""
        """The franky stop motion that ended the last motion on a mode change ("" if none)."""
        self.collision: CollisionBehavior | None = None
        """The collision thresholds last set on the robot (None: not set since connect)."""
        self.load = 0.0
        """The payload mass last set on the robot (the held garment's share), kg."""
        self.wanted_load = 0.0
        """The payload the hand's last command calls for: ``garment_load`` after a grasp, 0
        after it opened; set on the robot while the arm is idle (:meth:`apply_load`)."""
        self.in_motion = threading.Event()
        self.stop_requested = threading.Event()
        self._running = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def host(self) -> str:
        return self.config.host

    # -- connection ---------------------------------------------------------------------------

    def connect(self) -> None:
        """Connect robot and hand, configure limits, start the reader threads."""
        franky = self._franky = import_franky()
        shared = self.shared
        # Another dresscapture program holding the arm is named at once, not after a timeout.
        self.host_lock.acquire(f"arm {self.index + 1} ({self.name!r} at {self.host})")
        realtime = (
            franky.RealtimeConfig.Enforce if shared.realtime else franky.RealtimeConfig.Ignore
        )
        try:
            # libfranka raises the thread that connects to realtime priority where it may: a
            # thread of its own here, never the caller (the CLI or the app).
            robot = open_within(
                lambda: franky.Robot(self.host, realtime_config=realtime), "robot", self.host
            )
        except Exception as error:
            self.host_lock.release()
            raise messages.explain_connect(error, self.name, self.host) from error
        self.robot = robot
        self.collision = None
        try:
            self.apply_collision(shared.collision.hold)  # the idle robot holds its pose
            # Limits per axis, so that the true speed (acceleration, jerk) stays under each cap.
            robot.translation_velocity_limit.set(motions.axis_speed(shared.max_speed))
            robot.translation_acceleration_limit.set(motions.per_axis(shared.max_acceleration))
            robot.translation_jerk_limit.set(motions.per_axis(shared.max_jerk))
            if self.config.guiding == "robot":
                robot.set_guiding_mode([True] * 6, True)
            homed = True
            if self.config.gripper:
                self.hand = open_within(lambda: franky.Gripper(self.host), "hand", self.host)
                homed = not shared.home_hands or bool(self.hand.homing())
                self.width = float(self.hand.width)
                self.max_width = float(self.hand.max_width)
            first = robot.state
        except Exception as error:
            robot = None  # the error's traceback keeps this frame: let the connection go
            self.close()
            raise messages.explain_connect(error, self.name, self.host) from error
        # What Desk says is mounted, and the hand's stroke, before anything moves.
        label = f"arm {self.index + 1} ({self.name!r} at {self.host})"
        try:
            check_load(label, ReportedLoad.from_state(first), shared.end_effector)
            if self.hand is not None:
                if not homed:
                    raise BackendError(
                        f"the hand of {label} did not finish homing: clear the fingers and "
                        "check them, then home again with `dresscapture robot check --home`"
                    )
                check_stroke(label, self.max_width, shared.end_effector)
        except BackendError:
            # The robot accepts one client at a time; the error's traceback keeps this frame,
            # so the connection must not stay referenced from it (a retry would wait forever).
            robot = None
            self.close()
            raise
        if robot.has_errors:
            _log.warning(
                "arm %r reports errors at connect: %s; run `dresscapture robot recover`",
                self.name,
                first.current_errors,
            )
        self.t0_ms = self.last_ms = int(first.time.to_msec())
        self.latest = self._convert(first)
        self.last_state_wall = time.monotonic()
        self._running.set()
        self._threads = [
            threading.Thread(
                target=self._read_states, name=f"franka-{self.name}-state", daemon=True
            )
        ]
        if self.hand is not None:
            self._threads.append(
                threading.Thread(
                    target=self._read_hand, name=f"franka-{self.name}-hand", daemon=True
                )
            )
        for thread in self._threads:
            thread.start()

    def close(self) -> None:
        """Stop the readers and release robot and hand. Safe to call twice."""
        self._running.clear()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        self._threads = []
        # franky's destructors stop a running motion and join its control thread.
        self.robot = None
        self.hand = None
        self.host_lock.release()

    # -- state --------------------------------------------------------------------------------

    def _convert(self, state: Any) -> ArmState:
        base = self.config.base_pose
        return ArmState(
            q=np.array(state.q, dtype=np.float64),
            dq=np.array(state.dq, dtype=np.float64),
            tau=np.array(state.tau_J, dtype=np.float64),
            ee_pose=base @ state.O_T_EE.matrix,
            gripper_width=self.width,
            clock=int(state.time.to_msec()) / 1000.0,
            commanded=base[:3, :3] @ np.asarray(state.O_T_EE_c.translation).reshape(3)
            + base[:3, 3],
            commanded_q=np.array(state.q_d, dtype=np.float64),
            command_success_rate=float(state.control_command_success_rate),
            external_wrench=np.array(state.O_F_ext_hat_K, dtype=np.float64).reshape(6),
        )

    def _read_states(self) -> None:
        self.reader_realtime = raise_scheduling(self.shared.reader_priority)
        next_poll = 0.0
        stall = self.shared.stall_timeout
        while self._running.is_set():
            self.reading_since = time.monotonic()
            try:
                state = self.robot.state
            except Exception as error:
                self.reading_since = 0.0
                if self._running.is_set():
                    self._on_fault(
                        self.index, messages.explain_lost(self.name, self.host, str(error))
                    )
                return
            self.reading_since = 0.0
            ms = int(state.time.to_msec())
            fresh = ms != self.last_ms
            if fresh:
                try:
                    self._hand_on(ms, state)
                except Exception as error:  # a bug here must not leave the arm unwatched
                    _log.exception("the state reader of arm %r failed", self.name)
                    cause = f"its state reader failed: {type(error).__name__}: {error}"
                    stalled = messages.explain_stalled(self.name, self.host, cause)
                    self._on_fault(self.index, stalled, robot_alive=True)
                    return
            now = time.monotonic()
            if not fresh and now - self.last_state_wall > stall:
                # The reader kept asking but the robot clock stood still: the robot is gone.
                silent = f"no new state for {(now - self.last_state_wall) * 1000:.0f} ms"
                self._on_fault(self.index, messages.explain_lost(self.name, self.host, silent))
                return
            if self.in_motion.is_set() and now >= next_poll:
                next_poll = now + _POLL_MOTION_PERIOD
                self._poll_motion()
            # The next state is due a control cycle after a fresh one.
            time.sleep(_FRESH_PAUSE if fresh else _READ_PAUSE)

    def _hand_on(self, ms: int, state: Any) -> None:
        """Convert a fresh state and hand it to the backend."""
        self.last_ms = ms
        self.last_state_wall = time.monotonic()
        self.latest = self._convert(state)
        self._on_state(self.index, ms, self.latest, self.last_state_wall)

    def waiting_on_robot(self, now: float) -> float:
        """How long the reader has been inside franky's state call, s (0 when outside it)."""
        since = self.reading_since
        return now - since if since else 0.0

    def _poll_motion(self) -> None:
        try:
            # True once the motion ended; raises what ended it (a reflex, a lost connection).
            if self.robot.join_motion(timeout=0.0):
                self.in_motion.clear()
        except Exception as error:
            with self._motion_lock:
                if self.stop_requested.is_set() and messages.ended_by_stop(error):
                    if not messages.is_preemption(error):
                        _log.warning("arm %r stopped without its stop motion: %s", self.name, error)
                    self.in_motion.clear()
                    return
                if self._restart_hold(error) or self._restart_replay(error):
                    return
            # The fault is recorded before the motion counts as ended: a replay that sees the
            # motion finished must also see why (else a lost arm would read as a completed path).
            self._on_fault(self.index, messages.explain_motion(error, self.name, self.host))
            self.in_motion.clear()

    def _read_hand(self) -> None:
        # At the state readers' priority: a thread holding the interpreter lock at normal
        # priority, preempted by another process, would hold up the state readers.
        raise_scheduling(self.shared.reader_priority)
        while self._running.is_set():
            try:
                self.width = float(self.hand.width)
            except Exception as error:  # the robot reader reports a lost connection
                _log.debug("hand of %r: %s", self.name, error)
                return
            time.sleep(0.02)

    # -- motions ------------------------------------------------------------------------------

    def start(self, motion: Any, *, hold: bool = False, replay: bool = False) -> None:
        """Start ``motion`` asynchronously in franky's C++ control thread (``hold``: it is
        :meth:`hold_motion`'s).

        franky creates that thread from the calling one, so the caller is raised to the highest
        realtime priority around the call where the system permits it (libfranka puts its
        control loop there too) — the control thread inherits it — and lowered again at once.
        """
        with self._motion_lock:
            self.stop_requested.clear()
            saved = scheduling()
            raise_scheduling(CONTROL_PRIORITY)
            try:
                self.robot.move(motion, asynchronous=True)
            except Exception as error:
                raise messages.explain_motion(error, self.name, self.host) from error
            finally:
                restore_scheduling(saved)
            self.torque_motion = isinstance(motion, self._franky.BaseTorqueMotion)
            if not replay:
                self.replay_waypoints = None
            self.joint_motion = isinstance(motion, self._franky.BaseJointPositionMotion)
            self.holding = hold
            self.in_motion.set()

    def start_replay(
        self, start: FloatArray, times_ms: NDArray[np.int64], joints: FloatArray,
        velocities: FloatArray,
    ) -> None:  # fmt: skip
        """Start a replay's joint waypoints (:meth:`joint_waypoint_motion`) from posture
        ``start``; see :data:`REPLAY_RESTARTS`."""
        with self._motion_lock:
            self.start(self.joint_waypoint_motion(times_ms, joints, velocities), replay=True)
            self.replay_waypoints = (
                np.concatenate([[0], times_ms]),
                np.concatenate([np.asarray(start)[None], joints]),
                np.concatenate([np.zeros((1, 7)), velocities]),
            )
            self.replay_restarts = 0

    def _restart_replay(self, error: BaseException) -> bool:
        """Start the rest of the replay's path again after franky's planner failed inside it
        (:data:`REPLAY_RESTARTS`); False where that does not apply. Called with the motion lock
        held."""
        if self.replay_waypoints is None or self.holding or self.stop_requested.is_set():
            return False
        if not messages.planner_failed(error) or self.replay_restarts >= REPLAY_RESTARTS:
            return False
        ms, joints, velocities = self.replay_waypoints
        here = self.latest.q if self.latest is not None else joints[0]
        _, _, distance = closest_on_segments(here[None], joints[:-1], np.diff(joints, axis=0))
        segment = int(np.argmin(distance[0]))  # the arm is on its way to waypoint segment + 1
        rest = slice(segment + 1, None)
        self.replay_restarts += 1
        _log.warning(
            "arm %r: franky's planner failed inside the replay (%s); the robot stopped where "
            "it was, going on along the same path from waypoint %d of %d (%d of %d)",
            self.name, error, segment + 1, ms.size - 1, self.replay_restarts, REPLAY_RESTARTS,
        )  # fmt: skip
        restarts = self.replay_restarts
        try:
            self.start(
                self.joint_waypoint_motion(ms[rest] - ms[segment], joints[rest], velocities[rest]),
                replay=True,
            )
        except BackendError as again:
            _log.warning("arm %r: the replay did not start again: %s", self.name, again)
            return False
        self.replay_restarts = restarts
        return True

    def start_hold(self) -> None:
        """Hold the pose the arm stands at (:meth:`hold_motion`); see :data:`HOLD_RESTARTS`."""
        with self._motion_lock:
            self.hold_restarts = 0
            self.start(self.hold_motion(), hold=True)

    def mark_holding(self) -> None:
        """The running motion only holds its last target now (a replay's path has ended): a
        planner failure on it starts a hold again where the arm stands, as on any hold."""
        with self._motion_lock:
            self.holding = True
            self.hold_restarts = 0
            self.replay_waypoints = None

    def _restart_hold(self, error: BaseException) -> bool:
        """Start the hold again after franky's planner failed on it (:data:`HOLD_RESTARTS`);
        False where that does not apply: another motion, another error, a stop asked for, or
        the restarts used up. Called with the motion lock held."""
        if not (self.holding and messages.planner_failed(error)) or self.stop_requested.is_set():
            return False
        if self.hold_restarts >= HOLD_RESTARTS:
            return False
        self.hold_restarts += 1
        _log.warning(
            "arm %r: franky's planner failed on the hold (%s); the robot stopped in place, "
            "holding again from there (%d of %d)",
            self.name, error, self.hold_restarts, HOLD_RESTARTS,
        )  # fmt: skip
        try:
            self.start(self.hold_motion(), hold=True)
        except BackendError as again:
            _log.warning("arm %r: the hold did not start again: %s", self.name, again)
            return False
        return True

    @property
    def commanded(self) -> bool:
        """A motion runs on this arm: one started here, or the robot says it is in control."""
        return self.in_motion.is_set() or (self.robot is not None and self.robot.is_in_control)

    def begin_stop_motion(self) -> bool:
        """Start franky's stop motion of the running motion's control type, asynchronously:
        ``TorqueStopMotion`` after a torque motion (guiding) — it blends the torque into joint
        damping and ends once the arm is at rest (at most 2 s) —, ``JointStopMotion`` after a
        joint one (a replay) and ``CartesianStopMotion`` after a Cartesian one (hold) — each
        ramps the motion down to rest under the robot's limits. ``robot.stop()``
        instead preempts the control loop without ramping down (franky
        ``doc/guide/impedance-control.md``, "Ending a torque motion"). False when none started
        (no motion, or franky refused it); :meth:`finish_stop_motion` waits for it."""
        if self.robot is None or not self.commanded:
            return False
        franky = self._franky
        if self.torque_motion:
            motion = franky.TorqueStopMotion()
        elif self.joint_motion:
            motion = franky.JointStopMotion()
        else:
            motion = franky.CartesianStopMotion()
        with self._motion_lock:
            self.stop_requested.set()
            try:
                self.robot.move(motion, asynchronous=True)
            except Exception as error:
                _log.warning("arm %r: the stop motion did not start (%s)", self.name, error)
                return False
        self.last_stop_motion = type(motion).__name__
        return True

    def finish_stop_motion(self) -> bool:
        """Wait for the stop motion :meth:`begin_stop_motion` started; True once it ended the
        motion, False when it did not within :data:`STOP_TIMEOUT` (the caller then
        halts the arm with :meth:`stop`)."""
        try:
            done = bool(self.robot.join_motion(timeout=STOP_TIMEOUT))
        except Exception as error:
            if not messages.ended_by_stop(error):
                raise messages.explain_motion(error, self.name, self.host) from error
            if not messages.is_preemption(error):
                _log.warning("arm %r stopped without its stop motion: %s", self.name, error)
            done = True
        if done:
            self.in_motion.clear()
        return done

    def apply_collision(self, behavior: CollisionBehavior) -> None:
        """Set the reflexes' thresholds to ``behavior`` unless they are set already.

        The robot accepts this only while no motion runs (libfranka ``Robot::setCollisionBehavior``
        is a command, never sent from inside a control loop): call it with the arm idle.
        """
        if behavior == self.collision:
            return
        try:
            self.robot.set_collision_behavior(
                list(behavior.torque_lower),
                list(behavior.torque_upper),
                list(behavior.force_lower),
                list(behavior.force_upper),
            )
        except Exception as error:
            raise BackendError(
                f"arm {self.name!r} at {self.host} refused the collision thresholds: {error}. "
                'Check the "collision" section of the robot file; if the arm was moving, '
                "stop it and retry"
            ) from error
        self.collision = behavior

    def apply_load(self) -> None:
        """Tell the robot the payload the hand carries (:attr:`wanted_load`, at the fingertips:
        the end-effector frame's origin) unless it knows it already.

        A command like the collision thresholds (libfranka ``Robot::setLoad``), sent only with
        the arm idle: after the grasp or the opening where no motion runs, else before the next
        mode's motion starts.
        """
        mass = self.wanted_load
        if mass == self.load:
            return
        frame = np.asarray(self.shared.end_effector.F_T_EE, dtype=np.float64)
        center = frame[:3, 3].tolist() if mass > 0 else [0.0, 0.0, 0.0]
        try:
            self.robot.set_load(mass, center, [0.0] * 9)  # a point mass
        except Exception as error:
            raise BackendError(
                f"arm {self.name!r} at {self.host} refused the garment's load of {mass:.3f} kg: "
                f"{error}. Check garment_load in the robot file; if the arm was moving, stop it "
                "and retry"
            ) from error
        self.load = mass

    def _load_after_grip(self, holds: bool) -> None:
        """The payload after the hand grasped (``holds``) or opened: set now where no motion
        runs, else before the next mode (:meth:`apply_load`)."""
        self.wanted_load = self.shared.garment_load if holds else 0.0
        if self.commanded:
            return
        try:
            self.apply_load()
        except BackendError as error:
            _log.warning("%s; it is set again before the next motion", error)

    def hold_motion(self) -> Any:
        """Hold the current end-effector pose under the robot's Cartesian impedance."""
        if self.latest is None:
            raise BackendError(f"arm {self.name!r} has delivered no state yet")
        return motions.hold(
            self._franky, np.linalg.inv(self.config.base_pose) @ self.latest.ee_pose
        )

    def guiding_motion(self, damping: FloatArray, lower: FloatArray, upper: FloatArray) -> Any:
        """Damped zero torque with soft joint-limit repulsion (see :func:`motions.guiding`)."""
        if self.latest is None:
            raise BackendError(f"arm {self.name!r} has delivered no state yet")
        return motions.guiding(self._franky, self.latest.q, damping, lower, upper)

    def waypoint_motion(
        self, times_ms: NDArray[np.int64], poses: FloatArray, velocities: FloatArray, factor: float
    ) -> Any:
        """A replay motion (see :func:`motions.waypoints`)."""
        return motions.waypoints(self._franky, times_ms, poses, velocities, factor)

    def joint_waypoint_motion(
        self, times_ms: NDArray[np.int64], joints: FloatArray, velocities: FloatArray
    ) -> Any:
        """A replay motion through the plan's joints (see :func:`motions.joint_waypoints`)."""
        return motions.joint_waypoints(self._franky, times_ms, joints, velocities)

    def apply_joint_velocity_limit(self, limit: FloatArray) -> None:
        """Set the robot's joint velocity limits (7,) rad/s for the next joint motion, each at
        most the maximum franky allows for that joint.

        franky accepts this only while no motion runs (``DynamicsLimit::set``): call it with the
        arm idle.
        """
        try:
            bound = self.robot.joint_velocity_limit
            bound.set(np.minimum(np.asarray(limit, dtype=np.float64), np.asarray(bound.max)))
        except Exception as error:
            raise messages.explain_motion(error, self.name, self.host) from error

    def halt(self) -> None:
        """End the running motion ramped down to rest with franky's stop motion
        (:meth:`begin_stop_motion`), and with ``robot.stop()`` (:meth:`stop`) where none could
        start or it did not end the motion in time: the other arm's stop after a fault. A stop
        of every arm (the STOP button, closing, a mode change) does the same for all of them,
        starting every stop motion before it waits for any (:meth:`FrankaBackend._halt_all`)."""
        self.last_stop_motion = ""
        self.finish_halt(self.begin_stop_motion())

    def finish_halt(self, started: bool) -> None:
        """The second half of :meth:`halt`, once ``started`` tells whether
        :meth:`begin_stop_motion` started a stop motion: wait for it, and fall back to
        :meth:`stop` while a motion still runs."""
        if started and self.finish_stop_motion():
            return
        if self.commanded:
            self.last_stop_motion = ""
            self.stop()

    def stop(self) -> None:
        """Halt the running motion (franky's ``stop``, which preempts the control loop rather
        than ramping down): the fallback of :meth:`halt`; the robot then holds its pose."""
        self.stop_requested.set()
        robot = self.robot
        if robot is None:
            return
        try:
            robot.stop()
        except Exception as error:
            raise messages.explain_motion(error, self.name, self.host) from error
        self._join()

    def _join(self) -> None:
        """Wait until the stopped motion's control thread ended.

        Until it has, franky refuses a motion of another type ("The type of motion cannot
        change during runtime"); a busy computer can delay the control thread's last cycles.
        """
        finished = False
        try:
            finished = bool(self.robot.join_motion(timeout=STOP_TIMEOUT))
        except Exception as error:
            finished = True  # the motion ended, with an error
            if not messages.ended_by_stop(error):
                raise messages.explain_motion(error, self.name, self.host) from error
        finally:
            if finished:
                self.in_motion.clear()
        if not finished:
            raise BackendError(
                f"arm {self.name!r} at {self.host}: its motion did not end within "
                f"{STOP_TIMEOUT:.0f} s of the stop command; press the external activation "
                "device, then run `dresscapture robot recover`"
            )

    def recover(self) -> bool:
        """Automatic error recovery; True when the robot reports no errors afterwards."""
        try:
            return bool(self.robot.recover_from_errors())
        except Exception as error:
            raise messages.explain_motion(error, self.name, self.host) from error

    def _resting_width(self) -> float:
        """The fingers' width once they stopped closing, m: when their speed between two of the
        hand's states (by its own clock) falls under :data:`_FINGERS_AT_REST`, at most
        :data:`_GRASP_SETTLE` s of the hand's clock after the grasp returned. Fingers stopped
        by cloth are at rest at once; fingers with nothing between them may still be closing."""
        state = first = self.hand.state
        # The settle time on the hand's clock (a simulated hand on a busy machine runs slower
        # than the wall clock), with a wall-clock bound in case that clock stands still.
        deadline = time.monotonic() + 5 * _GRASP_SETTLE
        while time.monotonic() < deadline:
            time.sleep(0.01)
            previous, state = state, self.hand.state
            dt = (state.time.to_msec() - previous.time.to_msec()) / 1000.0
            if dt > 0 and abs(state.width - previous.width) / dt < _FINGERS_AT_REST:
                break
            if (state.time.to_msec() - first.time.to_msec()) / 1000.0 >= _GRASP_SETTLE:
                break
        return float(state.width)

    def grip(self, grasp: bool) -> bool:
        """Open the hand or grasp the garment; True when it ended as asked — for a grasp, when
        libfranka reports it done and the fingers stay at least ``grasp_min_width`` apart."""
        if self.hand is None:
            raise BackendError(f'arm {self.name!r} has no hand configured ("gripper": false)')
        shared = self.shared
        try:
            if grasp:
                done = bool(
                    self.hand.grasp(
                        shared.grasp_width,
                        shared.gripper_speed,
                        shared.grasp_force,
                        epsilon_inner=shared.grasp_epsilon,
                        epsilon_outer=shared.grasp_epsilon,
                    )
                )
                # Fingers that met nothing close on each other, within libfranka's bounds.
                self.width = self._resting_width()
                if done and self.width < shared.grasp_min_width:
                    _log.warning(
                        "hand of arm %r closed to %.1f mm (under grasp_min_width %.1f mm): "
                        "it holds nothing",
                        self.name,
                        self.width * 1000,
                        shared.grasp_min_width * 1000,
                    )
                    return False
                if done:
                    self._load_after_grip(True)
                return done
            opened = bool(self.hand.move(self.max_width, shared.gripper_speed))
            self._load_after_grip(False)
            return opened
        except Exception as error:
            raise BackendError(
                f"hand of arm {self.name!r} at {self.host}: the robot said: {error}. Check that "
                "nothing blocks the fingers, then run `dresscapture robot recover`"
            ) from error
