"""The one backend protocol every robot backend implements.

A backend is the pair of arms the tool works with: the MuJoCo twin (``sim.backend``), the real
FR3 pair (``robots.franka``) or the synthetic motion source the recording tests use
(``robots.synthetic``). Everything above the driver — the recording loop, keypoint capture,
replay with its safety checks, the app — talks to this protocol only.

Conventions
-----------
* Arms are indexed 0 and 1 in code (and in the stored protobuf ``arm`` fields, topic names such
  as ``/arm0/ee_pose`` and metadata keys such as ``arm0_name``); everything a person reads
  names them as the paper does, arm 1 and arm 2 (:func:`arm_label`). Arm 1 (index 0) is the
  one the single-arm baseline uses.
* Every pose and position is in the shared world frame W, metres; each arm's base pose in W comes
  from its :class:`ArmInfo` (calibration on the real pair, the scene on the twin).
* ``RobotState.seq`` counts control cycles: it grows by exactly 1 per cycle, so a gap means cycles
  whose state never reached the reader. ``RobotState.time`` is the backend's own clock in seconds
  since ``connect()`` (the robot's clock on the real arms, simulated time on the twin).

Usage::

    with SimBackend(config) as robot:          # connect() ... stop() + close()
        robot.set_mode(Mode.GUIDING)
        for state in robot.drain(timeout=0.1):  # every control cycle since the last drain
            ...
"""

from __future__ import annotations

import enum
import logging
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Literal, Protocol, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import BackendError, NotConnectedError

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)

#: Joints per FR3 arm.
ARM_DOF = 7
#: Number of arms of every backend.
N_ARMS = 2
#: The highest Cartesian end-effector speed any motion beside the person may be configured to,
#: m/s: the replay's speed cap and the real arms' own cap are checked against it.
HARD_MAX_SPEED = 0.25


class Mode(enum.Enum):
    """What the arms are doing."""

    IDLE = "idle"
    """Connected, no controller commanding the arms."""
    GUIDING = "guiding"
    """Kinesthetic teaching: real arms are moved by hand (guiding mode or gravity-compensated
    zero torque); the twin's arms follow the targets given to :meth:`Backend.guide`."""
    HOLD = "hold"
    """Hold the current pose under impedance control."""
    FOLLOW = "follow"
    """Executing a :class:`TimedPath` started by :meth:`Backend.follow`."""
    MIXED = "mixed"
    """The arms are in different modes (:attr:`Backend.arm_modes`), none following a path: one
    guided while the other holds, say. Only reported by :attr:`Backend.mode`, never set."""


class Gripper(enum.Enum):
    """Gripper commands."""

    OPEN = "open"
    GRASP = "grasp"


@dataclass(frozen=True, slots=True)
class ArmState:
    """One arm at one control cycle.

    Attributes
    ----------
    q, dq, tau : ndarray, shape (7,)
        Joint positions (rad), velocities (rad/s) and measured torques (N m).
    ee_pose : ndarray, shape (4, 4)
        End-effector pose in world, ``T_world_ee`` (the FR3's ``O_T_EE`` composed with the
        arm's base pose).
    gripper_width : float
        Distance between the fingers, metres.
    clock : float, optional
        The arm's own robot clock at this state, s, where the arms run on separate clocks (the
        real pair: each FR3 stamps its states). The :class:`RobotState` time is arm 0's clock;
        another arm's state is paired to it by an estimated offset, so speeds of that arm are
        taken on its own clock. ``None`` where all arms share the state's time.
    commanded : ndarray, shape (3,), optional
        Where the arm's controller is told to be at this state, world frame, m: the real FR3's
        last commanded end-effector position (``O_T_EE_c``), which franky's trajectory
        generator sets every cycle of a motion. A replay's guard judges the measured position
        against the path near the commanded one (:class:`dresscapture.replay.watch.Watch`).
        ``None`` where the backend moves the arm along the schedule itself (the twin).
    commanded_q : ndarray, shape (7,), optional
        The joint positions the arm's controller is told to hold at this state, rad: the real
        FR3's desired joint positions (``q_d``), which franky's joint trajectory generator sets
        every cycle of a joint motion (a replay). ``None`` where the backend has none.
    command_success_rate : float, optional
        The share of the last 100 control commands that reached the robot in time, 0..1: the
        real FR3's ``control_command_success_rate`` (0 while no motion runs), what libfranka's
        ``communication_test`` judges a network by. ``None`` where the backend has none.
    external_wrench : ndarray, shape (6,), optional
        The robot's estimate of the external force (N) and torque (N m) on the end effector,
        in the arm's *base* frame as the robot reports it (the real FR3's ``O_F_ext_hat_K``;
        turning it into the world frame would double the cost of converting a state in the
        1 kHz reader, and its norms, which ``robot validate`` reports, are the same in every
        frame). ``None`` where the backend has none.
    """

    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    ee_pose: FloatArray
    gripper_width: float
    clock: float | None = None
    commanded: FloatArray | None = None
    commanded_q: FloatArray | None = None
    command_success_rate: float | None = None
    external_wrench: FloatArray | None = None

    @property
    def ee_position(self) -> FloatArray:
        """End-effector position in world, shape (3,)."""
        return self.ee_pose[:3, 3]


@dataclass(frozen=True, slots=True)
class RobotState:
    """Both arms at one control cycle."""

    seq: int
    time: float
    arms: tuple[ArmState, ...]


@dataclass(frozen=True, slots=True)
class GarmentState:
    """What the twin knows of the garment at one instant (real backends report none).

    Attributes
    ----------
    time : float
        Backend clock, seconds.
    armscye : ndarray, shape (M, 3)
        Points of the armscye ring in world, metres.
    fell_off : bool
        True once the garment no longer encircles the arm.
    held : tuple of bool
        Whether each gripper holds the cloth.
    strain : ndarray, shape (M,)
        Strain of the fabric along the armscye, edge ``i`` from point ``i`` to ``i + 1``:
        ``length / rest length - 1`` (0.3 = stretched by 30 %). Empty when not known.
    """

    time: float
    armscye: FloatArray
    fell_off: bool
    held: tuple[bool, ...]
    strain: FloatArray = field(default_factory=lambda: np.zeros(0))


def mode_request(mode: Mode, arms: Iterable[int] | None) -> tuple[int, ...]:
    """The arms a :meth:`Backend.set_mode` call names (every arm for None), checked: a mode
    that can be set, arm indices that exist, none twice."""
    if mode in (Mode.FOLLOW, Mode.MIXED):
        raise BackendError(
            f"{mode.value.upper()} cannot be set: FOLLOW is entered by follow(path), MIXED is "
            "what arms in different modes report"
        )
    chosen = tuple(range(N_ARMS)) if arms is None else tuple(int(a) for a in arms)
    if not chosen or len(set(chosen)) != len(chosen) or any(a not in range(N_ARMS) for a in chosen):
        raise BackendError(
            f"set_mode needs distinct arm indices in 0..{N_ARMS - 1} (arm 1 is 0), got "
            f"{list(chosen)}"
        )
    return chosen


def arm_label(index: int) -> str:
    """How a person reads arm ``index`` (0-based): ``"arm 1"`` or ``"arm 2"``, as the paper."""
    return f"arm {index + 1}"


@dataclass(frozen=True)
class ArmInfo:
    """Identity and placement of one arm."""

    name: str
    """Operator-facing name, e.g. ``"left"``/``"right"`` or the robot's host name."""
    base_pose: FloatArray
    """``T_world_base``, shape (4, 4)."""
    serial: str | None = None
    """Robot serial number (real arms)."""
    version: str | None = None
    """Robot server / firmware version (real arms) or model version (twin)."""

    def __post_init__(self) -> None:
        pose = np.asarray(self.base_pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ValueError(f"base_pose of arm {self.name!r} must be a finite (4, 4) transform")
        object.__setattr__(self, "base_pose", pose)


@dataclass(frozen=True)
class BackendInfo:
    """What a backend is, recorded into every session's metadata."""

    kind: Literal["sim", "real", "synthetic"]
    control_rate_hz: float
    arms: tuple[ArmInfo, ...]
    library: str
    """Driver library and version, e.g. ``"mujoco 3.3.0"`` or ``"franky 2.0.0"``."""
    can_guide_by_targets: bool = False
    """True when :meth:`Backend.guide` moves the arms (the twin's teleoperation and expert)."""
    extra: Mapping[str, str] = field(default_factory=dict)
    """Backend-specific facts worth recording (host names, scene parameters)."""


@dataclass(frozen=True)
class TimedPath:
    """A time-parametrised Cartesian path for one or both arms.

    Attributes
    ----------
    times : ndarray, shape (M,)
        Seconds from the start of the motion; ``times[0] == 0``, strictly increasing.
    positions : ndarray, shape (A, M, 3)
        End-effector positions in world for each moving arm, metres.
    arms : tuple of int
        Which arm each of the ``A`` rows drives (``(0, 1)`` dual, ``(0,)`` single).
    orientations : ndarray, shape (A, M, 4), optional
        End-effector orientations as unit quaternions ``(w, x, y, z)``; ``None`` keeps each arm's
        orientation at the start.
    joints : ndarray, shape (A, M, 7), optional
        The joint positions of every sample, rad: the inverse kinematics the replay's checks ran
        on (:func:`dresscapture.replay.plan_replay`). A backend that drives joints executes
        these, so the robot runs the checked trajectory rather than an IK of its own.
    """

    times: FloatArray
    positions: FloatArray
    arms: tuple[int, ...]
    orientations: FloatArray | None = None
    joints: FloatArray | None = None

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64)
        positions = np.asarray(self.positions, dtype=np.float64)
        if times.ndim != 1 or times.size < 2:
            raise ValueError(f"times must have shape (M,) with M >= 2, got {times.shape}")
        if positions.ndim != 3 or positions.shape[1:] != (times.size, 3):
            raise ValueError(
                f"positions must have shape (A, {times.size}, 3), got {positions.shape}"
            )
        if len(self.arms) != positions.shape[0] or len(set(self.arms)) != len(self.arms):
            raise ValueError(
                f"arms {self.arms} must name each of the {positions.shape[0]} rows once"
            )
        if any(a not in range(N_ARMS) for a in self.arms):
            raise ValueError(f"arms {self.arms} must be in 0..{N_ARMS - 1}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise ValueError("times and positions must be finite")
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise ValueError("times must start at 0 and increase strictly")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        if self.orientations is not None:
            quats = np.asarray(self.orientations, dtype=np.float64)
            if quats.shape != (*positions.shape[:2], 4):
                raise ValueError(
                    f"orientations must have shape {(*positions.shape[:2], 4)}, got {quats.shape}"
                )
            norms = np.linalg.norm(quats, axis=-1)
            if not np.all(np.isfinite(quats)) or np.any(np.abs(norms - 1.0) > 1e-6):
                raise ValueError("orientations must be finite unit quaternions (w, x, y, z)")
            object.__setattr__(self, "orientations", quats)
        if self.joints is not None:
            joints = np.asarray(self.joints, dtype=np.float64)
            if joints.shape != (*positions.shape[:2], 7):
                raise ValueError(
                    f"joints must have shape {(*positions.shape[:2], 7)}, got {joints.shape}"
                )
            if not np.all(np.isfinite(joints)):
                raise ValueError("joints must be finite")
            object.__setattr__(self, "joints", joints)

    @property
    def duration(self) -> float:
        """Planned duration, seconds."""
        return float(self.times[-1])

    def positions_of(self, arm: int) -> FloatArray:
        """Positions of one arm, shape (M, 3); raises ``KeyError`` if the path does not move it."""
        if arm not in self.arms:
            raise KeyError(f"this path does not move arm {arm} (it moves {self.arms})")
        return self.positions[self.arms.index(arm)]


class Driver(Protocol):
    """Something that moves a target-guided backend's arms in ``GUIDING`` mode.

    The twin's scripted expert and keyboard/mouse teleoperation are drivers; the recording loop
    calls :meth:`step` with the newest state after each drain and passes the targets it returns to
    :meth:`Backend.guide`. Real arms are guided by hand and need no driver.
    """

    def step(self, state: RobotState) -> Mapping[int, FloatArray] | None:
        """Guiding targets per arm (world positions, shape (3,)), or ``None`` when finished."""
        ...


class Backend(ABC):
    """Base of every backend. Use it as a context manager; ``__exit__`` stops and closes.

    Subclasses implement the ``_``-free abstract methods; the base class provides the
    context-manager behaviour and the connection guard.
    """

    @property
    @abstractmethod
    def info(self) -> BackendInfo:
        """What this backend is (kind, control rate, arms)."""

    @property
    @abstractmethod
    def connected(self) -> bool:
        """True between a successful ``connect()`` and ``close()``."""

    @property
    @abstractmethod
    def arm_modes(self) -> tuple[Mode, ...]:
        """Each arm's mode, in arm order."""

    @property
    def mode(self) -> Mode:
        """``FOLLOW`` while a path runs on any arm; else the arms' mode where they agree, else
        :attr:`Mode.MIXED`."""
        modes = set(self.arm_modes)
        if Mode.FOLLOW in modes:
            return Mode.FOLLOW
        return modes.pop() if len(modes) == 1 else Mode.MIXED

    @property
    def tool_offset(self) -> FloatArray:
        """Where a touching arm's tool tip is, in its end-effector frame (3,), m: the point
        keypoints are taken at (:meth:`Recorder.capture_keypoint`). Zero: the end effector
        itself (the twin's and the synthetic arms' keypoints are their end effectors)."""
        return np.zeros(3)

    @property
    def consumer_priority(self) -> int:
        """Realtime (FIFO) priority for the threads that consume this backend's states (a
        recorder's), 0 for normal scheduling.

        A backend whose own threads read the robot at realtime priority (the real pair) asks
        for it: a consumer thread at normal priority that another process preempts while it
        holds the interpreter lock would hold those readers up for as long (measured: up to
        0.1 s beside a busy process).
        """
        return 0

    def watch_drains(self, on: bool) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Tell the backend whether a caller now judges every state it drains (a replay's
        watch), so that it drains at least every few control cycles; see
        :meth:`FrankaBackend.watch_drains`. A backend whose arms cannot run on unwatched
        (this default) ignores it."""

    @abstractmethod
    def connect(self) -> None:
        """Open the connection (start the simulation); raise :class:`BackendError` if impossible."""

    @abstractmethod
    def close(self) -> None:
        """Stop every motion and release the connection. Safe to call twice."""

    @abstractmethod
    def read_state(self) -> RobotState:
        """The newest state of both arms."""

    def clock(self) -> float:
        """The robot clock of the newest state, s: when an event happens (an operator's mark).

        Leaves any error the robot reported to :meth:`drain` (a backend that reports an error
        once must not hand it to a caller that only asks the time); raises
        :class:`BackendError` where it has no time to give.
        """
        return self.read_state().time

    @abstractmethod
    def drain(self, timeout: float = 0.1) -> list[RobotState]:
        """Every state since the previous call, oldest first, one per control cycle.

        Waits up to ``timeout`` seconds for at least one state. States the backend could not keep
        (its buffer overflowed) show as gaps in ``seq``. Raises :class:`BackendError` if the robot
        reported an error (a reflex, a lost connection) since the previous call.
        """

    @abstractmethod
    def set_mode(self, mode: Mode, arms: Iterable[int] | None = None) -> None:
        """Switch ``arms`` (every arm by default) to ``GUIDING``, ``HOLD`` or ``IDLE``; the
        others keep theirs, so one arm can be guided while the other holds its pose (``FOLLOW``
        is entered by :meth:`follow`). Check the arguments with :func:`mode_request`."""

    @abstractmethod
    def follow(self, path: TimedPath) -> None:
        """Start executing ``path`` on the arms it names; returns at once.

        The path must start where the arms are (the caller plans the approach). Progress shows in
        the states; :meth:`motion_finished` tells when it ended. Safety checks belong to the
        caller (``dresscapture.replay``); the backend only refuses what it cannot execute.
        """

    @abstractmethod
    def motion_finished(self) -> bool:
        """True when no path is executing (it finished, was stopped, or failed)."""

    @abstractmethod
    def stop(self) -> None:
        """Halt every arm now and switch to ``HOLD`` (``IDLE`` if holding is impossible).

        Must reach both arms within one control cycle; safe to call at any time, repeatedly.
        """

    @abstractmethod
    def gripper(self, arm: int, command: Gripper) -> bool:
        """Open or grasp with one arm's gripper; True when it ended as asked."""

    def guide(self, targets: Mapping[int, ArrayLike]) -> None:
        """Set guiding targets (world positions, shape (3,), per arm) in ``GUIDING`` mode.

        Only backends whose arms have no human hand on them (the twin) support this; the real
        arms are guided by hand.
        """
        raise BackendError(
            f"the {self.info.kind} backend is guided by hand, not by targets; "
            "move the arms physically in guiding mode"
        )

    def garment_state(self) -> GarmentState | None:
        """The garment's state when the backend simulates one (the twin), else ``None``."""
        return None

    def recover(self) -> None:  # noqa: B027 - optional hook, a no-op where there is nothing to clear
        """Clear a robot error (e.g. after a reflex) so motion can resume; no-op by default."""

    @property
    def hands(self) -> tuple[int, ...]:
        """The arms with a hand (every arm unless the backend is told otherwise)."""
        return tuple(range(len(self.info.arms)))

    @property
    def fault(self) -> str | None:
        """The robot error that stopped the arms and that :meth:`recover` clears (the arms
        refuse motion commands until then), or None. Never raises: safe to poll."""
        return None

    def require_connected(self) -> None:
        """Raise :class:`NotConnectedError` unless connected."""
        if not self.connected:
            raise NotConnectedError(
                f"the {self.info.kind} backend is not connected; call connect() "
                "(or use it in a with-block) first"
            )

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Stop and close even when leaving because of an error, and never replace that error:
        # a failure while cleaning up is logged, and the original exception propagates.
        try:
            if self.connected:
                self.stop()
        except Exception:
            if exc is None:
                raise
            _log.exception(
                "stop() failed while leaving after %s",
                exc_type.__name__ if exc_type else "an error",
            )
        finally:
            try:
                self.close()
            except Exception:
                if exc is None:
                    raise
                _log.exception("close() failed while leaving after an error")


def release_garment(backend: Backend) -> None:
    """Open every hand (:attr:`Backend.hands`), each whatever another's did: what the operator
    does first to free the person after a fault — the real pair's hands open while its arms
    are faulted. Raises :class:`BackendError` naming each hand that did not open, and why."""
    failed = []
    for arm in backend.hands:
        try:
            opened = backend.gripper(arm, Gripper.OPEN)
        except BackendError as error:
            failed.append(f"{arm_label(arm)}: {error}")
            continue
        if not opened:
            failed.append(f"{arm_label(arm)}: the hand reported that it did not open")
    if failed:
        raise BackendError(
            "not every hand opened (" + "; ".join(failed) + "); open it by hand as the release "
            "procedure says (docs/real-arms.md)"
        )


def grasp_garment(backend: Backend, arms: tuple[int, ...] | None = None) -> None:
    """Close the hands of ``arms`` (every arm by default) on the garment, and check each one.

    A hand that reports its grasp failed — on the real pair also fingers that closed on
    nothing — is opened again, and a :class:`BackendError` names every such arm, so the
    operator can put the garment's edge between its fingers and try again. What the app and
    ``dresscapture record`` call before a demonstration.
    """
    missed = [
        arm
        for arm in arms or range(len(backend.info.arms))
        if not backend.gripper(arm, Gripper.GRASP)
    ]
    for arm in missed:
        backend.gripper(arm, Gripper.OPEN)
    if missed:
        names = " and ".join(arm_label(arm) for arm in missed)
        raise BackendError(
            f"{names} closed on nothing (opened again): put the garment's edge between the "
            "fingers and start again"
        )
