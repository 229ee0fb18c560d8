"""The MuJoCo twin as a robot backend: two simulated FR3 arms, a subject and a garment.

A physics thread steps :class:`dresscapture.sim.twin.Twin` one control cycle (2 ms) at a time,
paced at real time (``SimConfig.realtime``) or free-running. Every cycle's state is buffered for
:meth:`SimBackend.drain`. Commands (mode switches, guiding targets, paths, stop) take effect at
the next cycle: they are applied between two steps under the same lock.

Free-running, the simulation advances only while someone waits for it: each :meth:`drain`
that finds no state runs ``SimConfig.free_lead`` seconds of cycles (and returns them), and a
blocking call (:meth:`gripper`, :meth:`run_for`) runs it to the cycle the call waits for. So a
recording loses nothing, a driver's targets never lag, and a run is the same every time — the
commands between two drains land on the same cycle whatever the machine's speed. A caller that
only polls :meth:`motion_finished` without draining sees the simulation stand still.

Example::

    config = SimConfig.posture(psi_deg=135.0, garment="tight", realtime=False)
    with SimBackend(config) as robot:
        robot.set_mode(Mode.GUIDING)
        robot.guide({0: robot.read_state().arms[0].ee_position + [0, 0, 0.05]})
        states = robot.drain(timeout=0.5)
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture import __version__
from dresscapture.errors import BackendError
from dresscapture.kinematics import ArmKinematics
from dresscapture.robots.base import (
    N_ARMS,
    ArmInfo,
    Backend,
    BackendInfo,
    GarmentState,
    Gripper,
    Mode,
    RobotState,
    TimedPath,
    arm_label,
    mode_request,
)
from dresscapture.sim.control import ImpedanceGains
from dresscapture.sim.garment import GarmentSpec
from dresscapture.sim.scene import TIMESTEP, Scene, SceneConfig, build_scene
from dresscapture.sim.subject import SceneConfigError, SubjectArm
from dresscapture.sim.twin import FINGER_ON_CLOTH, Twin, TwinSnapshot

FloatArray = NDArray[np.float64]
T = TypeVar("T")

_log = logging.getLogger(__name__)

#: Farthest a path may start from where its arm is, m.
PATH_START_TOLERANCE = 0.03
#: States kept for drain() before the oldest are dropped, s of simulated time.
BUFFER_SECONDS = 20.0
#: Operator-facing names of arm 0 and arm 1.
ARM_NAMES = ("right", "left")


@dataclass(frozen=True)
class SimConfig:
    """What the twin simulates and how fast.

    Attributes
    ----------
    subject : SubjectArm
        The subject's arm: elbow angle ``psi`` (rad, 110°–160°), lengths, circumferences (the
        upper arm's is the paper's 0.30 m by default) and shoulder pose.
    garment : GarmentSpec
        The garment (``GarmentSpec.tight()``: 45 cm armscye; ``.loose()``: 55 cm).
    realtime : bool
        Pace the physics at wall-clock time (the app); False runs as fast as it is read.
    free_lead : float
        Free-running only: simulated time each empty :meth:`SimBackend.drain` advances, s.
    seed : int
        Seeds the garment's placement on the hand (a few degrees and millimetres).
    start_grasped : bool
        Start with both grippers already holding the armscye at the wrist (the paper's
        assumption), instead of at the ready postures with the helper holding the garment.
    gains : ImpedanceGains
        The arms' Cartesian impedance.
    solver_iterations : int
        Constraint-solver iterations per step.
    subject_motion : callable ``(t) -> SubjectArm``, optional
        The subject's posture at simulated time ``t``, for a subject that moves during the
        trial (the studies' moving arm); None: the arm stays as ``subject`` says.
    """

    subject: SubjectArm = field(default_factory=lambda: SubjectArm(psi=float(np.deg2rad(135.0))))
    garment: GarmentSpec = field(default_factory=GarmentSpec.tight)
    realtime: bool = True
    free_lead: float = 0.02
    seed: int = 0
    start_grasped: bool = False
    gains: ImpedanceGains = field(default_factory=ImpedanceGains)
    solver_iterations: int = 100
    subject_motion: Callable[[float], SubjectArm] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.subject, SubjectArm):
            raise SceneConfigError("subject must be a SubjectArm")
        if not isinstance(self.garment, GarmentSpec):
            raise SceneConfigError("garment must be a GarmentSpec (GarmentSpec.tight()/.loose())")
        if not TIMESTEP <= self.free_lead <= 1.0:
            raise SceneConfigError(f"free_lead must lie in {TIMESTEP}–1.0 s")

    @classmethod
    def posture(
        cls,
        psi_deg: float,
        garment: str = "tight",
        *,
        realtime: bool = True,
        seed: int = 0,
        start_grasped: bool = False,
        **subject: float,
    ) -> SimConfig:
        """Config for an elbow angle in degrees and a garment name (``"tight"``/``"loose"``);
        extra keyword arguments set :class:`SubjectArm` fields."""
        arm = SubjectArm(psi=float(np.deg2rad(psi_deg)), **subject)  # type: ignore[arg-type]
        return cls(
            subject=arm,
            garment=GarmentSpec.named(garment),
            realtime=realtime,
            seed=seed,
            start_grasped=start_grasped,
        )

    def scene_config(self) -> SceneConfig:
        """The scene this config describes."""
        return SceneConfig(
            subject=self.subject,
            garment=self.garment,
            solver_iterations=self.solver_iterations,
            movable_subject=self.subject_motion is not None,
        )


class SimBackend(Backend):
    """The MuJoCo twin behind the backend protocol (see the module docstring)."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        self._scene: Scene = build_scene(self.config.scene_config())
        self._twin: Twin | None = None
        self._lock = threading.Lock()  # the twin's state: held while stepping
        self._command_lock = threading.Lock()  # guiding targets waiting for the next step
        self._pending_targets: dict[int, FloatArray] = {}
        self._new_state = threading.Condition(self._lock)
        self._buffer: collections.deque[RobotState] = collections.deque(
            maxlen=int(BUFFER_SECONDS / TIMESTEP)
        )
        self._latest: RobotState | None = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._error: BaseException | None = None
        self._error_reported = False
        self._modes = [Mode.IDLE] * N_ARMS
        # Free-running: the physics may step up to this cycle count (granted by drain()), or
        # while a blocking call waits for ``_waiter()`` to return something.
        self._granted = 0
        self._lead = max(1, round(self.config.free_lead / TIMESTEP))
        self._waiter: Callable[[], object | None] | None = None
        self._waiter_result: object | None = None
        self._wait_lock = threading.Lock()
        self._info = self._make_info()

    def _make_info(self) -> BackendInfo:
        import mujoco

        subject = self.config.subject
        arms = tuple(
            ArmInfo(name=ARM_NAMES[k], base_pose=self._scene.arms[k].base_pose, version=__version__)
            for k in range(N_ARMS)
        )
        return BackendInfo(
            kind="sim",
            control_rate_hz=1.0 / TIMESTEP,
            arms=arms,
            library=f"mujoco {mujoco.__version__}",
            can_guide_by_targets=True,
            extra={
                "garment": self.config.garment.name,
                "armscye_circumference_m": f"{self.config.garment.armscye_circumference:.3f}",
                "psi_deg": f"{np.rad2deg(subject.psi):.2f}",
                "arm_circumference_m": f"{subject.arm_circumference:.3f}",
                "realtime": str(self.config.realtime),
                "seed": str(self.config.seed),
                "start_grasped": str(self.config.start_grasped),
            },
        )

    # -- protocol: connection ----------------------------------------------------------------
    @property
    def info(self) -> BackendInfo:
        return self._info

    @property
    def connected(self) -> bool:
        return self._running

    @property
    def arm_modes(self) -> tuple[Mode, ...]:
        return tuple(self._modes)

    @property
    def scene(self) -> Scene:
        """The compiled scene (model, handles); the model must not be edited while connected."""
        return self._scene

    def connect(self) -> None:
        if self._running:
            return
        twin = Twin(self._scene, self.config.gains, subject_motion=self.config.subject_motion)
        _place_garment_jitter(twin, self.config.seed)
        if self.config.start_grasped:
            _start_at_grasp_points(twin)
        for arm in range(N_ARMS):
            twin.hold_joints(arm)
        self._twin = twin
        self._latest = twin.robot_state()
        self._modes = [Mode.IDLE] * N_ARMS
        self._error = None
        self._running = True
        self._thread = threading.Thread(target=self._physics, name="sim-physics", daemon=True)
        self._thread.start()
        _log.info("twin connected: %s", dict(self._info.extra))

    def close(self) -> None:
        with self._lock:
            self._running = False
            self._new_state.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    # -- physics thread ----------------------------------------------------------------------
    def _may_step(self) -> bool:
        """Whether the physics may take its next step (called with the lock held)."""
        if self.config.realtime or self._waiter is not None:
            return True
        assert self._twin is not None
        return self._twin.seq < self._granted

    def _batch_running(self) -> bool:
        """Free-running: a drain's cycles are still being computed (lock held)."""
        if self.config.realtime or self._twin is None:
            return False
        return self._twin.seq < self._granted

    def _physics(self) -> None:
        twin = self._twin
        assert twin is not None
        realtime = self.config.realtime
        start_wall = time.perf_counter()
        start_sim = twin.time
        try:
            while True:
                with self._lock:
                    while self._running and not self._may_step():
                        self._new_state.wait(0.05)
                    if not self._running:
                        return
                    if self._pending_targets:
                        with self._command_lock:
                            for arm, point in self._pending_targets.items():
                                twin.set_target(arm, point)
                            self._pending_targets.clear()
                    state = twin.step()
                    if twin.seq % 25 == 0 and not twin.healthy():
                        raise BackendError(
                            "the simulation diverged (non-finite state); reconnect the twin"
                        )
                    if not twin.path_active:
                        for arm, mode in enumerate(self._modes):
                            if mode is Mode.FOLLOW:
                                self._modes[arm] = Mode.HOLD
                    self._buffer.append(state)
                    self._latest = state
                    if self._waiter is not None and (result := self._waiter()) is not None:
                        self._waiter, self._waiter_result = None, result
                    self._new_state.notify_all()
                if realtime:
                    ahead = (twin.time - start_sim) - (time.perf_counter() - start_wall)
                    if ahead > 0.002:
                        time.sleep(ahead)
                    elif ahead < -0.2:  # fell behind (a slow machine): do not try to catch up
                        start_wall, start_sim = time.perf_counter(), twin.time
        except BaseException as error:  # reported by drain(); the thread must not die silently
            _log.exception("twin physics thread failed")
            with self._lock:
                self._error = error
                self._running = False
                self._new_state.notify_all()

    def _twin_or_raise(self) -> Twin:
        self.require_connected()
        assert self._twin is not None
        return self._twin

    # -- protocol: state ---------------------------------------------------------------------
    def read_state(self) -> RobotState:
        self._raise_pending_error()
        self.require_connected()
        with self._lock:
            assert self._latest is not None
            return self._latest

    def clock(self) -> float:
        self.require_connected()
        with self._lock:
            assert self._latest is not None
            return self._latest.time

    def drain(self, timeout: float = 0.1) -> list[RobotState]:
        self._raise_pending_error()
        self.require_connected()
        deadline = time.monotonic() + timeout
        with self._lock:
            if not self._buffer and timeout > 0 and self._twin is not None:
                # Free-running, the physics advances only here (and in blocking calls): the
                # reader's guiding targets and commands land on the same cycles every run.
                self._granted = self._twin.seq + self._lead
                self._new_state.notify_all()
            while self._running and (not self._buffer or self._batch_running()):
                remaining = deadline - time.monotonic()
                if remaining <= 0 and not (self._buffer and self._batch_running()):
                    break
                # A started batch is always completed (a few ms past the timeout on a slow
                # machine) so that what the reader sees does not depend on the machine.
                self._new_state.wait(max(remaining, 0.01))
            states = list(self._buffer)
            self._buffer.clear()
            self._new_state.notify_all()
        self._raise_pending_error()
        return states

    def _raise_pending_error(self) -> None:
        if self._error is not None and not self._error_reported:
            self._error_reported = True
            raise BackendError(f"the twin stopped: {self._error}") from self._error

    # -- protocol: motion --------------------------------------------------------------------
    def set_mode(self, mode: Mode, arms: Iterable[int] | None = None) -> None:
        chosen = mode_request(mode, arms)
        twin = self._twin_or_raise()
        with self._lock, self._command_lock:
            for arm in chosen:
                self._pending_targets.pop(arm, None)
            if twin.path_active and any(self._modes[arm] is Mode.FOLLOW for arm in chosen):
                # The twin follows one path for every arm it moves: a path arm left out holds.
                twin.cancel_path()
                for arm, current in enumerate(self._modes):
                    if current is Mode.FOLLOW and arm not in chosen:
                        twin.hold_pose(arm)
                        self._modes[arm] = Mode.HOLD
            for arm in chosen:
                if mode is Mode.IDLE:
                    twin.hold_joints(arm)
                else:
                    twin.hold_pose(arm)
                self._modes[arm] = mode

    def guide(self, targets: Mapping[int, ArrayLike]) -> None:
        self._twin_or_raise()
        checked = {}
        for arm, target in targets.items():
            if arm not in range(N_ARMS):
                raise BackendError(f"no arm index {arm}; arm indices are 0 and 1")
            point = np.asarray(target, dtype=np.float64)
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise BackendError(
                    f"guiding target of {arm_label(arm)} must be 3 finite numbers (m)"
                )
            checked[arm] = point
        # Targets wait in a slot the physics thread applies before its next step, so guiding
        # never waits for a step to finish.
        with self._command_lock:
            for arm in checked:
                if self._modes[arm] is not Mode.GUIDING:
                    raise BackendError(
                        f"guide() needs {arm_label(arm)} in GUIDING mode (it is in "
                        f"{self._modes[arm].value}); call set_mode(Mode.GUIDING) first"
                    )
            self._pending_targets.update(checked)

    def follow(self, path: TimedPath) -> None:
        twin = self._twin_or_raise()
        with self._lock:
            for row, arm in enumerate(path.arms):
                here = twin.ee_pose(arm)[:3, 3]
                gap = float(np.linalg.norm(path.positions[row, 0] - here))
                if gap > PATH_START_TOLERANCE:
                    raise BackendError(
                        f"the path for {arm_label(arm)} starts {gap * 100:.1f} cm from where "
                        "the arm is "
                        f"(at most {PATH_START_TOLERANCE * 100:.0f} cm); plan an approach first"
                    )
            with self._command_lock:
                self._pending_targets.clear()
                twin.start_path(path)
                for arm in path.arms:
                    self._pending_targets.pop(arm, None)
                    self._modes[arm] = Mode.FOLLOW

    def motion_finished(self) -> bool:
        twin = self._twin_or_raise()
        with self._lock:
            return not twin.path_active

    def stop(self) -> None:
        if not self._running or self._twin is None:
            return
        with self._lock, self._command_lock:
            self._pending_targets.clear()
            self._twin.cancel_path()
            for arm in range(N_ARMS):
                self._twin.hold_pose(arm)
            self._modes = [Mode.HOLD] * N_ARMS

    def gripper(self, arm: int, command: Gripper) -> bool:
        twin = self._twin_or_raise()
        if arm not in range(N_ARMS):
            raise BackendError(f"no arm index {arm}; arm indices are 0 and 1")
        with self._lock:
            twin.gripper(arm, command)
        return bool(self._wait(lambda: twin.gripper_done(arm), timeout=5.0))

    def _wait(self, done: Callable[[], T | None], timeout: float) -> T:
        """Let the physics run (even unread) until ``done()`` is not None; return that value.

        The physics thread evaluates ``done`` after every step and stops at the first cycle it
        holds, so a blocking call ends on the same cycle every run. ``timeout`` is wall time.
        """
        deadline = time.monotonic() + timeout
        with self._wait_lock, self._lock:
            first = done()
            if first is not None:
                return first
            self._waiter, self._waiter_result = done, None
            self._new_state.notify_all()
            try:
                while self._waiter is not None:
                    if not self._running:
                        raise BackendError("the twin stopped while waiting; reconnect it")
                    if time.monotonic() > deadline:
                        raise BackendError(f"the twin did not finish within {timeout:.0f} s")
                    self._new_state.wait(0.05)
                return self._waiter_result
            finally:
                self._waiter = None

    def run_for(self, seconds: float) -> None:
        """Block until ``seconds`` of simulated time have passed (states are still buffered)."""
        twin = self._twin_or_raise()
        end = twin.time + seconds
        self._wait(lambda: True if twin.time >= end else None, timeout=60.0 + 20 * seconds)

    def garment_state(self) -> GarmentState:
        twin = self._twin_or_raise()
        with self._lock:
            return twin.garment_state()

    # -- twin-only ---------------------------------------------------------------------------
    def subject_keypoints(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The subject's true ``(wrist, elbow, shoulder)`` in world, each (3,), m (now, for a
        subject that moves)."""
        if self.config.subject_motion is not None and self._twin is not None:
            with self._lock:
                return self._twin.subject.keypoints()
        return self.config.subject.keypoints()

    def grasp_points(self) -> tuple[FloatArray, FloatArray]:
        """Where the garment's two grasp points are now (arm 0's, arm 1's), world, m."""
        twin = self._twin_or_raise()
        with self._lock:
            points = twin.cloth_points()
        return points[self._scene.grasp_points[0]], points[self._scene.grasp_points[1]]

    def snapshot(self) -> TwinSnapshot:
        """A thread-safe copy of the instant for :class:`dresscapture.sim.render.Renderer`."""
        twin = self._twin_or_raise()
        with self._lock:
            return twin.snapshot()


def _start_at_grasp_points(twin: Twin) -> None:
    """Put both arms (IK on the FR3 model) at their grasp points and close the grippers."""
    import mujoco

    kin = ArmKinematics.fr3()
    points = twin.cloth_points()[list(twin.scene.grasp_points)]
    for arm, handles in enumerate(twin.scene.arms):
        target = twin.ee_pose(arm)
        target[:3, 3] = points[arm]
        q = kin.ik(np.linalg.inv(handles.base_pose) @ target, twin.data.qpos[handles.qpos])
        twin.data.qpos[handles.qpos] = q
    mujoco.mj_forward(twin.model, twin.data)
    for arm in range(N_ARMS):
        twin.gripper(arm, Gripper.GRASP)
        twin.data.qpos[twin.scene.arms[arm].finger_qpos] = FINGER_ON_CLOTH
    mujoco.mj_forward(twin.model, twin.data)


def _place_garment_jitter(twin: Twin, seed: int) -> None:
    """Turn the garment slightly about the forearm and shift it along it (seeded), as a helper
    putting it on would; the cloth points are moved rigidly through their slide joints."""
    if seed == 0:
        return
    rng = np.random.default_rng(seed)
    subject = twin.scene.config.subject
    axis = subject.forearm_direction
    angle = rng.uniform(-np.deg2rad(8.0), np.deg2rad(8.0))
    shift = rng.uniform(-0.01, 0.01)
    wrist = subject.keypoints()[0]
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    model, data = twin.model, twin.data
    points = twin.cloth_points()
    moved = (points - wrist) @ rot.T + wrist + shift * axis
    for body, old, new in zip(twin.scene.vertex_bodies, points, moved, strict=True):
        adr = model.jnt_qposadr[model.body_jntadr[body]]
        data.qpos[adr : adr + 3] += new - old
    for k_arm, helper in enumerate(twin.scene.helper):
        model.eq_data[helper, 3:6] = moved[twin.scene.grasp_points[k_arm]]
    import mujoco

    mujoco.mj_forward(model, data)


__all__ = ["SimBackend", "SimConfig"]
