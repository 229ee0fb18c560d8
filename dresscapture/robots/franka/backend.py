"""The real FR3 pair behind the backend protocol, through franky.

Each arm is addressed by its own host (:class:`FrankaArmConfig`). States of both arms are merged
into one :class:`RobotState` per control cycle of arm 0: ``seq`` is arm 0's robot clock in
milliseconds since ``connect()``; arm 1 contributes its state of the same instant by its own
clock (:mod:`~dresscapture.robots.franka.pairing`).

A fault on either arm — a reflex, an error the robot reports, or no state for
``stall_timeout`` — stops the other arm at once, and :meth:`drain` raises it as
:class:`BackendError` until :meth:`recover` clears it.

Example::

    with FrankaBackend(load_robot_file("robots.json").config) as robot:
        robot.set_mode(Mode.GUIDING)
        states = robot.drain(timeout=0.1)
"""

from __future__ import annotations

import collections
import datetime as dt
import gc
import logging
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError
from dresscapture.kinematics import ArmKinematics
from dresscapture.robots.base import (
    N_ARMS,
    ArmInfo,
    ArmState,
    Backend,
    BackendInfo,
    FloatArray,
    Gripper,
    Mode,
    RobotState,
    TimedPath,
    mode_request,
)
from dresscapture.robots.franka import messages, motions
from dresscapture.robots.franka.arm import STOP_TIMEOUT, FrankaArm
from dresscapture.robots.franka.config import FrankaConfig
from dresscapture.robots.franka.deadman import Deadman
from dresscapture.robots.franka.pairing import StatePairing
from dresscapture.robots.franka.scheduling import raise_scheduling
from dresscapture.robots.franka.stopper import StopReport, StopThread

_log = logging.getLogger(__name__)

#: Control cycles after a path's last waypoint is due before it counts as finished.
_SETTLE_CYCLES = 50
#: How near each arm must be to its path's last waypoint for the path to count as finished, m
#: (franky's waypoint motion keeps holding the last waypoint, so it never ends on its own; an
#: arm that trails its schedule is still on its way when the end is due).
_ARRIVED = 0.005
#: How far a joint path's first sample may be from the arm's joints, rad: the plan starts where
#: the arm stood when it was made; more means the arm moved since.
_JOINT_START_TOLERANCE = np.deg2rad(1.0)
#: Each joint's velocity limit during a joint path: the plan's peak for that joint times this
#: (room for Ruckig to follow the waypoints' timing), at least _JOINT_SPEED_FLOOR, at most the
#: FR3's limit.
_JOINT_SPEED_MARGIN = 1.10
_JOINT_SPEED_FLOOR = 0.05
#: The largest distance between a joint path's waypoints, m: between them the robot
#: interpolates in joint space, which leaves the planned line by an amount that grows with the
#: square of the spacing (at the speed cap and a 50 ms period waypoints are 12.5 mm apart).
_MAX_WAYPOINT_STEP = 0.02
#: A waiting :meth:`FrankaBackend.drain` wakes once this many states are there (5 ms): a caller
#: draining in a tight loop would otherwise wake every cycle and keep the interpreter lock from
#: the state readers.
_NOTIFY_BATCH = 5
#: How long the watchdog freezes a stalled program, s: the robots stop a motion whose commands
#: stop for 20 ms (:mod:`~dresscapture.robots.franka.deadman`); the rest is margin.
WATCHDOG_FREEZE = 0.25
#: How often the state readers beat the watchdog, s (wall clock).
_BEAT_PERIOD = 0.01
#: States kept for :meth:`FrankaBackend.drain` (60 s at 1 kHz); older ones are dropped.
_BUFFER = 60_000


class FrankaBackend(Backend):
    """Two FR3 arms through franky (see the module docstring)."""

    def __init__(self, config: FrankaConfig) -> None:
        self.config = config
        self._kin = ArmKinematics.fr3()
        self._arms = [
            FrankaArm(i, arm, config, self._on_state, self._on_fault)
            for i, arm in enumerate(config.arms)
        ]
        self._connected = False
        self._modes = [Mode.IDLE] * N_ARMS
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._buffer: collections.deque[RobotState] = collections.deque(maxlen=_BUFFER)
        self._pairing = self._new_pairing()
        self._newest_state: RobotState | None = None
        self._fault: BackendError | None = None
        self._reconnect = False
        """Whether recovering from the fault takes a new connection (the readers stopped)."""
        self._fault_halted = threading.Event()
        """Set unless the first fault's halt of the other arms (:meth:`_on_fault`, in the
        faulting arm's reader thread) still runs: :meth:`recover` waits for it."""
        self._fault_halted.set()
        self._follow_arms: tuple[int, ...] = ()
        self._follow_end_seq = 0
        self._follow_ends: dict[int, np.ndarray] = {}
        self._stopper: StopThread | None = None
        self._deadman: Deadman | None = None
        self._last_beat = 0.0
        self._drains_watched = False
        """Whether a caller judges every state it drains and must drain often
        (:meth:`watch_drains`)."""
        self._last_drain = 0.0
        self.last_stop: StopReport | None = None
        self._saved_switch = sys.getswitchinterval()
        self.reports: Path | None = None
        """Where ``robot validate`` keeps this pair's reports (set by whoever opened the robot
        file, ``cli.robot.open_pair``): :attr:`info` then names the newest, with a warning when
        there is none, it failed or it is old (:func:`validation_report.reference_facts`)."""

    # -- protocol: identity -------------------------------------------------------------------

    @property
    def info(self) -> BackendInfo:
        # franky reports no robot server or firmware version; the library is recorded below.
        arms = tuple(ArmInfo(name=a.name, base_pose=a.base_pose) for a in self.config.arms)
        extra = {f"arm{i}.host": a.host for i, a in enumerate(self.config.arms)}
        extra.update({f"arm{i}.guiding": a.guiding for i, a in enumerate(self.config.arms)})
        for arm in self._arms:
            if arm.reader_realtime is not None:
                extra[f"arm{arm.index}.reader_realtime"] = "yes" if arm.reader_realtime else "no"
        if self.reports is not None:
            from dresscapture.robots.franka.validation_report import PairArm, reference_facts

            pair = [PairArm(a.name, a.host) for a in self.config.arms]
            extra.update(reference_facts(self.reports, pair, dt.datetime.now(dt.UTC)))
        return BackendInfo(
            kind="real",
            control_rate_hz=1000.0,
            arms=arms,
            library=f"franky-control {messages.franky_version()}",
            extra=extra,
        )

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def tool_offset(self) -> FloatArray:
        """The robot file's tool offset (:attr:`FrankaConfig.tool_offset`)."""
        return np.array(self.config.tool_offset)

    @property
    def consumer_priority(self) -> int:
        """Just below the state readers, when they run at realtime priority."""
        if any(arm.reader_realtime for arm in self._arms):
            return max(1, self.config.reader_priority - 1)
        return 0

    @property
    def arm_modes(self) -> tuple[Mode, ...]:
        return tuple(self._modes)

    # -- connection ---------------------------------------------------------------------------

    def connect(self) -> None:
        if self._connected:
            return
        self._fault = None
        self._reconnect = False
        self._buffer.clear()
        self._pairing = self._new_pairing()
        self._newest_state = None
        self._saved_switch = sys.getswitchinterval()
        wanted = self.config.switch_interval
        if wanted is not None and wanted < self._saved_switch:
            sys.setswitchinterval(wanted)
        if self.config.freeze_gc:
            gc.freeze()
        try:
            for arm in self._arms:
                arm.connect()
        except BackendError:
            for arm in self._arms:
                arm.close()
            sys.setswitchinterval(self._saved_switch)
            if self.config.freeze_gc:
                gc.unfreeze()
            raise
        self._stopper = StopThread(
            self._halt_all,
            priority=self.config.reader_priority + 1,
            raise_priority=raise_scheduling,
        )
        if self.config.watchdog_timeout is not None:
            self._deadman = Deadman(self.config.watchdog_timeout, WATCHDOG_FREEZE, self._frozen)
            self._deadman.start()
        self._connected = True
        self._modes = [Mode.IDLE] * N_ARMS
        _log.info("connected to %s", ", ".join(f"{a.name} ({a.host})" for a in self._arms))

    def close(self) -> None:
        if not self._connected:
            return
        for error in self._halt_all()[2]:
            _log.warning("stopping an arm while closing failed: %s", error)
        for arm in self._arms:
            arm.close()
        if self._deadman is not None:  # after the readers that beat it have stopped
            self._deadman.close()
            self._deadman = None
        if self._stopper is not None:
            self._stopper.close()
            self._stopper = None
        sys.setswitchinterval(self._saved_switch)
        if self.config.freeze_gc:
            gc.unfreeze()
        self._connected = False
        self._modes = [Mode.IDLE] * N_ARMS

    # -- states -------------------------------------------------------------------------------

    def _new_pairing(self) -> StatePairing:
        """The pairing, holding a reference state back for up to twice ``stall_timeout``.

        An arm that delivers nothing for ``stall_timeout`` is a lost arm (a fault); until then
        its partner states are waited for, not repeated. The factor two covers the reference
        clock (at most real time) against the wall clock the silence is measured on, so a
        silent arm's repeated state never reaches a guard before the fault does.
        """
        wait = max(1, round(2.0 * self.config.stall_timeout * 1000.0))
        return StatePairing(len(self._arms), max_wait=wait)

    def _on_state(self, index: int, ms: int, state: ArmState, read_at: float) -> None:
        if read_at - self._last_beat >= _BEAT_PERIOD:
            # The readers beat the watchdog: while any runs, this program runs Python (they
            # need the interpreter lock), so its checks run too.
            self._last_beat = read_at
            self._beat()
            self._check_watched(read_at)
        with self._ready:
            pairs = self._pairing.add(index, ms, state, read_at)
            if not pairs:
                return
            t0 = self._arms[0].t0_ms
            for ref_ms, arms in pairs:
                robot_state = RobotState(seq=ref_ms - t0, time=(ref_ms - t0) / 1000.0, arms=arms)
                self._buffer.append(robot_state)
            self._newest_state = robot_state
            if len(self._buffer) >= _NOTIFY_BATCH:
                self._ready.notify_all()

    def _on_fault(self, index: int, error: BackendError, *, robot_alive: bool = False) -> None:
        """Record the first fault (arm ``index``'s) and halt every other arm — and arm
        ``index`` too when its robot is still there (``robot_alive``: this program stalled)."""
        with self._ready:
            first = self._fault is None
            if first:
                self._fault = error
                self._reconnect = robot_alive
                self._fault_halted.clear()
            self._ready.notify_all()
        if not first:
            return
        try:
            self._halt_after_fault(index, error, robot_alive=robot_alive)
        finally:
            self._fault_halted.set()

    def _halt_after_fault(self, index: int, error: BackendError, *, robot_alive: bool) -> None:
        """The halt of :meth:`_on_fault`, once its fault is recorded."""
        _log.error("%s", error)
        # Halt every other arm, ramped down. A faulty robot has already stopped: a reflex or a
        # robot error stops it, and a robot whose connection is lost stops itself when its
        # control loop misses commands (libfranka's communication_constraints_violation). One
        # whose state this program stopped reading is still running its motion: it is halted
        # last, after the arms that are watched.
        halted = [arm for arm in self._arms if arm.index != index]
        if robot_alive:
            halted.append(self._arms[index])
        for arm in halted:
            if arm.in_motion.is_set():
                try:
                    arm.halt()
                except BackendError:
                    _log.exception("stopping arm %r after a fault failed", arm.name)
        self._modes = [Mode.IDLE] * N_ARMS
        self._beat()

    def _frozen(self, report: str) -> None:
        """The watchdog froze this program (nothing watched a running replay): a fault of the
        program, every arm halted (their robots stopped the motion while it was frozen)."""
        self._on_fault(0, messages.explain_frozen(report), robot_alive=True)

    @property
    def _following(self) -> bool:
        """A replay moves an arm."""
        return any(mode is Mode.FOLLOW for mode in self._modes)

    def _beat(self) -> None:
        """Tell the watchdog this program runs, and whether a replay moves the arms."""
        if self._deadman is not None:
            self._deadman.beat(self._following)

    def watch_drains(self, on: bool) -> None:
        """While ``on``, hold the caller to draining at least every :attr:`unwatched_limit` s
        as long as an arm follows a path.

        A replay's watch judges every state it drains (the guard band, the speed cap, the
        workspace); the state readers run on in their own threads whatever that watch does. If
        its thread stops draining — it hangs in a hook, waits on a lock, or is starved of time
        — while the arms move, nothing judges the motion: the readers then record the fault
        and halt every arm (:meth:`_check_watched`), and the watch's next drain raises it. The
        whole program stalling, readers included, is the watchdog's case
        (:mod:`~dresscapture.robots.franka.deadman`).
        """
        self._last_drain = time.monotonic()
        self._drains_watched = on

    @property
    def unwatched_limit(self) -> float:
        """How long a watched replay may go without a drain before every arm is halted, s: the
        watchdog's ``watchdog_timeout`` (at the 0.25 m/s cap an arm goes at most 12.5 cm
        unjudged), or :attr:`program_stall` where no watchdog runs."""
        limit = self.config.watchdog_timeout
        return self.program_stall if limit is None else limit

    def _check_watched(self, now: float) -> None:
        """In a state reader's thread: record a fault of this program and halt every arm when
        a watched replay's caller has not drained for :attr:`unwatched_limit` s."""
        if not self._drains_watched or self._fault is not None:
            return
        if not self._following:
            return
        unwatched = now - self._last_drain
        if unwatched > self.unwatched_limit:
            self._drains_watched = False
            self._on_fault(0, messages.explain_unwatched(unwatched), robot_alive=True)

    def _check_fresh(self) -> None:
        """Record a lost connection for an arm whose reader has waited on the robot for more
        than ``stall_timeout`` s without a new state, judged here in the consumer's thread.

        Each reader also watches its own arm, but a reader can be stuck inside franky's state
        call (without a running motion it blocks for libfranka's network timeout, about 1 s):
        meanwhile the pairing keeps repeating that arm's last state beside the other arm's new
        ones. Checking on every drain means a replay sees the lost arm as an error before any
        guard judges its stale position. A reader that is merely late (this process was busy,
        the reader outside franky's call) is not a lost robot.
        """
        if self._fault is not None:
            return
        now = time.monotonic()
        stall = self.config.stall_timeout
        # The arm silent longest first: when one arm is lost, another may be just past the
        # limit too (this process was busy), and the lost one is what the operator must hear.
        for arm in sorted(self._arms, key=lambda a: a.last_state_wall):
            silent = now - arm.last_state_wall
            if silent > stall and arm.waiting_on_robot(now) > stall:
                detail = f"no new state for {silent * 1000:.0f} ms"
                self._on_fault(arm.index, messages.explain_lost(arm.name, arm.host, detail))
                return
            if silent > self.program_stall:
                # Outside franky's call all that time: the reader, not the robot, stopped.
                detail = f"no state handed on for {silent * 1000:.0f} ms"
                error = messages.explain_stalled(arm.name, arm.host, detail)
                self._on_fault(arm.index, error, robot_alive=True)
                return

    @property
    def program_stall(self) -> float:
        """How long an arm's reader may hand on no state while it is not waiting on the robot
        before this program counts as stalled (a reader that died, a computer too busy to run
        it), s: 1.5 times ``stall_timeout`` — before the pairing repeats that arm's last state
        (after twice ``stall_timeout`` of the reference arm's clock, which runs at most at real
        time), so no guard judges a stale state. The robot is then still running its motion
        with nothing watching it, so every arm is halted, that one too."""
        return 1.5 * self.config.stall_timeout

    def read_state(self) -> RobotState:
        self.require_connected()
        self._check_fresh()
        with self._lock:
            if self._fault is not None:
                raise self._fault
            state = self._newest_state
        if state is None:
            arms = tuple(a.latest for a in self._arms if a.latest is not None)
            return RobotState(seq=0, time=0.0, arms=arms)
        return state

    def drain(self, timeout: float = 0.1) -> list[RobotState]:
        """Every paired state since the last call; see :meth:`Backend.drain`.

        Waits until at least :data:`_NOTIFY_BATCH` states are there (5 ms at 1 kHz) or
        ``timeout`` passed, then returns what there is; raises the recorded fault, if any.
        """
        self.require_connected()
        self._last_drain = time.monotonic()
        self._check_fresh()
        with self._ready:
            if len(self._buffer) < _NOTIFY_BATCH and self._fault is None and timeout > 0:
                self._ready.wait(timeout)
        self._check_fresh()  # again after the wait (outside the lock: it may stop arms)
        with self._ready:
            if self._fault is not None:
                raise self._fault
            states = list(self._buffer)
            self._buffer.clear()
        return states

    # -- modes and motions --------------------------------------------------------------------

    def _check_usable(self) -> None:
        self.require_connected()
        if self._fault is not None:
            raise BackendError(f"{self._fault} (the arms refuse new commands until recovered)")

    def _halt_all(
        self, arms: Iterable[int] | None = None
    ) -> tuple[list[float], list[float], list[BackendError]]:
        """End every arm's motion (of ``arms``, every arm by default) ramped down with franky's
        stop motions, all started before any is waited for; ``robot.stop()`` where one cannot
        end it (:meth:`FrankaArm.halt`).

        Returns when each arm's stop went out and when each was at rest (monotonic s), and the
        errors of the arms whose stop failed — every arm is tried whatever another's did."""
        sent, done, errors = [], [], []
        started = []
        halted = self._arms if arms is None else [self._arms[i] for i in arms]
        for arm in halted:
            arm.last_stop_motion = ""
            sent.append(time.monotonic())
            if arm.begin_stop_motion():
                started.append(arm)
        for arm in halted:
            try:
                arm.finish_halt(arm in started)
            except BackendError as error:
                errors.append(error)
            done.append(time.monotonic())
        return sent, done, errors

    def _end_motions(self, arms: Iterable[int] | None = None) -> None:
        """:meth:`_halt_all` before a new mode or motion starts; raises the first arm's error."""
        errors = self._halt_all(arms)[2]
        if errors:
            raise errors[0]

    def set_mode(self, mode: Mode, arms: Iterable[int] | None = None) -> None:
        chosen = mode_request(mode, arms)
        self._check_usable()
        self._end_motions(chosen)
        collision = self.config.collision
        for arm in (self._arms[i] for i in chosen):
            # Set while the arm is idle, before the mode's motion starts.
            arm.apply_collision(collision.guiding if mode is Mode.GUIDING else collision.hold)
            arm.apply_load()
            if mode is Mode.GUIDING and arm.config.guiding == "zero-torque":
                arm.start(
                    arm.guiding_motion(
                        np.array(self.config.guiding_damping), self._kin.lower, self._kin.upper
                    )
                )
            # "robot" guiding: no FCI motion; the operator guides with the flange buttons.
            elif mode is Mode.HOLD:
                arm.start_hold()
            self._modes[arm.index] = mode

    def follow(self, path: TimedPath) -> None:
        """Start ``path`` on its arms.

        A path with joints (every replay's: :func:`dresscapture.replay.plan_replay`) runs as
        franky joint waypoint motions through those joints, so each robot executes the joint
        trajectory whose limits, speeds and workspace the plan checked, under per-joint
        velocity limits a little above the plan's peaks. A path without joints runs as Cartesian
        waypoint motions, the elbow left to the robot's own IK, under the Cartesian limits.
        """
        self._check_usable()
        ms = np.round(path.times * 1000.0).astype(np.int64)
        keep = motions.waypoint_samples(ms, self.config.waypoint_period_ms)
        speed = np.linalg.norm(np.diff(path.positions, axis=1), axis=-1) / np.diff(path.times)
        peak = float(speed.max())
        if peak > self.config.max_speed:
            raise BackendError(
                f"the path's peak speed {peak:.3f} m/s exceeds this backend's limit "
                f"{self.config.max_speed:.3f} m/s; plan it with dresscapture.replay"
            )
        for row, index in enumerate(path.arms):
            current = self._arms[index].latest
            if current is None:
                raise BackendError(f"arm {self._arms[index].name!r} has delivered no state yet")
            gap = float(np.linalg.norm(path.positions[row, 0] - current.ee_position))
            if gap > 0.01:
                raise BackendError(
                    f"the path for arm {self._arms[index].name!r} starts {gap:.3f} m from the "
                    "arm; plan the approach with dresscapture.replay"
                )
        if path.joints is not None:
            self._follow_joints(path, ms, keep)
        else:
            self._follow_cartesian(path, ms, keep, peak)
        self._follow_arms = tuple(path.arms)
        self._follow_ends = {arm: path.positions[row, -1] for row, arm in enumerate(path.arms)}
        now = self._newest_state.seq if self._newest_state is not None else 0
        self._follow_end_seq = now + int(ms[-1]) + _SETTLE_CYCLES
        for index in path.arms:
            self._modes[index] = Mode.FOLLOW
        self._beat()  # armed: from here a stall of this program freezes it

    def _follow_joints(
        self, path: TimedPath, ms: NDArray[np.int64], keep: NDArray[np.bool_]
    ) -> None:
        assert path.joints is not None
        sent = np.concatenate([[0], np.flatnonzero(keep)])  # the start, then the waypoints
        step = np.linalg.norm(np.diff(path.positions[:, sent], axis=1), axis=-1).max()
        if step > _MAX_WAYPOINT_STEP:
            raise BackendError(
                f"the path's waypoints are up to {step * 100:.1f} cm apart (at most "
                f"{_MAX_WAYPOINT_STEP * 100:.0f} cm): between waypoints the robot interpolates "
                "in joint space, away from the planned line; plan it with dresscapture.replay"
            )
        vmax = self._kin.velocity_limits
        ready = []
        for row, index in enumerate(path.arms):
            arm = self._arms[index]
            joints = path.joints[row]
            current = arm.latest
            assert current is not None  # checked by follow()
            offset = np.abs(joints[0] - current.q)
            if offset.max() > _JOINT_START_TOLERANCE:
                joint = int(np.argmax(offset))
                raise BackendError(
                    f"the path for arm {arm.name!r} starts {np.rad2deg(offset[joint]):.1f} deg "
                    f"from the arm's joint {joint + 1} (at most "
                    f"{np.rad2deg(_JOINT_START_TOLERANCE):.1f} deg): the arm moved since the "
                    "plan was made; plan the replay again"
                )
            peak = np.abs(np.diff(joints, axis=0) / np.diff(path.times)[:, None]).max(axis=0)
            if np.any(peak > vmax):
                joint = int(np.argmax(peak / vmax))
                raise BackendError(
                    f"the path for arm {arm.name!r} moves joint {joint + 1} at "
                    f"{peak[joint]:.2f} rad/s, over its limit {vmax[joint]:.2f} rad/s; plan it "
                    "with dresscapture.replay"
                )
            limit = np.clip(peak * _JOINT_SPEED_MARGIN, _JOINT_SPEED_FLOOR, vmax)
            velocities = motions.joint_velocities(path.times, joints)
            ready.append((arm, (joints[0], ms[keep], joints[keep], velocities[keep]), limit))
        # A joint motion cannot take over a Cartesian one (franky's InvalidMotionTypeException):
        # every arm of the path ends its motion first, ramped down by its stop motion. The
        # thresholds and joint limits are set while the arms are idle.
        self._end_motions(path.arms)
        replay = self.config.collision.replay
        for arm, _, limit in ready:
            arm.apply_collision(replay)
            arm.apply_joint_velocity_limit(limit)
        for arm, waypoints, _ in ready:  # back to back
            arm.start_replay(*waypoints)

    def _follow_cartesian(
        self, path: TimedPath, ms: NDArray[np.int64], keep: NDArray[np.bool_], peak: float
    ) -> None:
        # The generator's per-axis limit for this motion: the plan's peak with 5 % to spare, at
        # most the robot's per-axis limit (motions.axis_speed) — so the true speed stays under
        # max_speed. A plan faster than that along one axis is slowed there, never sped up.
        axis_limit = motions.axis_speed(self.config.max_speed)
        factor = float(np.clip(peak * 1.05 / axis_limit, 1e-3, 1.0))
        limit = 0.98 * factor * axis_limit  # waypoint velocities: within every axis' limit
        # A hold is a Cartesian motion: follow takes over from it; other motions end first.
        if moving := [i for i in path.arms if self._modes[i] is not Mode.HOLD]:
            self._end_motions(moving)
        ready = []
        for row, index in enumerate(path.arms):
            arm = self._arms[index]
            current = arm.latest
            assert current is not None  # checked by follow()
            poses, vel = motions.follow_targets(
                path, row, arm.config.base_pose, current.ee_pose, limit
            )
            ready.append((arm, arm.waypoint_motion(ms[keep], poses[keep], vel[keep], factor)))
        replay = self.config.collision.replay
        for index in path.arms:  # thresholds change only while idle: halt a hold that differs
            arm = self._arms[index]
            if arm.collision != replay:
                if arm.in_motion.is_set() or arm.robot.is_in_control:
                    arm.stop()
                arm.apply_collision(replay)
        # Start both arms back to back: the motions were built beforehand.
        for arm, motion in ready:
            arm.start(motion)

    def motion_finished(self) -> bool:
        """True once the path's last waypoint is due and every arm is within :data:`_ARRIVED`
        of it (the arms then hold it: mode ``HOLD``).

        Also True when a follow motion ended early (stopped, or the robot reported an error).
        An arm that never arrives is the replay's to judge (its guard, its robot-clock limit).
        """
        if not any(self._modes[i] is Mode.FOLLOW for i in self._follow_arms):
            return True
        self._check_fresh()
        if self._fault is not None:
            return True  # ended by the fault; drain() raises it
        if not all(self._arms[i].in_motion.is_set() for i in self._follow_arms):
            for i in self._follow_arms:
                self._modes[i] = Mode.IDLE
            return True
        newest = self._newest_state
        if newest is None or newest.seq < self._follow_end_seq:
            return False
        for arm, end in self._follow_ends.items():
            latest = self._arms[arm].latest
            if latest is None or np.linalg.norm(latest.ee_position - end) > _ARRIVED:
                return False
        for i in self._follow_arms:
            self._arms[i].mark_holding()  # the motion holds the path's end from here on
            self._modes[i] = Mode.HOLD
        return True

    def stop(self) -> None:
        """Halt both arms now: the stop thread starts every arm's stop motion, then waits until
        all are at rest (:meth:`_halt_all`)."""
        if not self._connected or self._stopper is None:
            return
        # A halt waits for its stop motion, then for robot.stop()'s, each up to STOP_TIMEOUT.
        report, errors = self._stopper.stop_all(timeout=2 * STOP_TIMEOUT + 1.0)
        self.last_stop = report
        self._modes = [Mode.HOLD if not errors and self._fault is None else Mode.IDLE] * N_ARMS
        if errors:
            # A stop the robot did not take (a lost connection found by the stop itself) is a
            # fault like any other: recorded, so the arms refuse commands until recovered.
            with self._ready:
                first = self._fault is None
                if first:
                    self._fault = errors[0]
                self._ready.notify_all()
            if first:
                _log.error("%s", errors[0])
                raise errors[0]

    @property
    def hands(self) -> tuple[int, ...]:
        return tuple(i for i, arm in enumerate(self.config.arms) if arm.gripper)

    @property
    def fault(self) -> str | None:
        with self._ready:
            return None if self._fault is None else str(self._fault)

    def recover(self) -> None:
        """Automatic error recovery on both arms; reconnects an arm whose connection was lost."""
        self.require_connected()
        # The fault is recorded (and drain() raises it) before its halt of the other arms has
        # ended: recovering while that halt still runs would race its stop motions against the
        # next mode's motion.
        wait = N_ARMS * 2 * STOP_TIMEOUT + 1.0  # each arm's halt: its stop motion, robot.stop()
        if not self._fault_halted.wait(wait):
            raise BackendError(
                f"the arms' halt after the fault did not end within {wait:.0f} s; press the "
                "emergency stop, then run `dresscapture robot recover`"
            )
        with self._lock:
            fault, self._fault = self._fault, None
        lost = fault is not None and "lost the connection" in str(fault)
        if lost or self._reconnect:
            self._reconnect = False
            self.close()
            self.connect()
            return
        for arm in self._arms:
            if arm.commanded:
                # A motion the fault's halt did not end: a hold restarted after a planner
                # failure while the other arm's fault halted it. Recovering under it would
                # leave it running, and the next mode's motion would be refused.
                _log.warning("arm %r still ran a motion at recovery; stopping it", arm.name)
                arm.halt()
        failed = [arm.name for arm in self._arms if not arm.recover()]
        if failed:
            raise BackendError(
                f"automatic error recovery did not clear the errors of {', '.join(failed)}; "
                "check the robot's Desk for the error, release the emergency stop, and retry"
            )
        self._modes = [Mode.IDLE] * N_ARMS

    def gripper(self, arm: int, command: Gripper) -> bool:
        """Grasp or open arm ``arm``'s hand. After a fault the hands still OPEN — so that they
        can release the person's arm before recovery (the hand is a device of its own) — but
        never grasp."""
        if command is Gripper.OPEN:
            self.require_connected()
        else:
            self._check_usable()
        return self._arms[arm].grip(command is Gripper.GRASP)
