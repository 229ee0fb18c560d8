"""A backend that produces synthetic two-arm motion at the control rate, in real time.

:class:`SyntheticBackend` implements the whole backend protocol without a simulator: its control
loop "runs" on the monotonic clock at ``control_rate_hz`` (1 kHz by default) and the states of
every cycle are produced when they are drained. The end effectors move toward guiding targets
under a speed cap, follow timed paths, hold, and stop; grippers open and close. Joint values are
a fixed smooth function of the end-effector positions (synthetic, not a kinematic model), with
seeded noise on the torques.

It is what the recording tests and ``dresscapture record --backend synthetic`` use: it has the
timing of the real arms (1 kHz, a bounded buffer whose overflow shows as ``seq`` gaps) and can
inject a robot error (``fail_after``), without MuJoCo or hardware.

Example::

    with SyntheticBackend(SyntheticConfig(seed=1)) as robot:
        robot.set_mode(Mode.GUIDING)
        robot.guide({0: [0.5, -0.2, 0.4]})
        states = robot.drain()
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.errors import BackendError
from dresscapture.robots.base import (
    ARM_DOF,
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
    arm_label,
    mode_request,
)

#: Gripper widths, m, and finger speed, m/s.
GRIPPER_OPEN = 0.08
GRIPPER_GRASPED = 0.01
GRIPPER_SPEED = 0.1
#: How far a path may start from where an arm is, m.
PATH_START_TOLERANCE = 0.01


@dataclass(frozen=True)
class SyntheticConfig:
    """Settings of a :class:`SyntheticBackend`."""

    control_rate_hz: float = 1000.0
    """Control cycles per second."""
    buffer_cycles: int = 10_000
    """States kept between drains (10 s at 1 kHz); older ones are lost and show as gaps in
    ``seq``."""
    max_speed: float = 0.25
    """End-effector speed cap when guiding, m/s."""
    base_positions: tuple[tuple[float, float, float], ...] = ((0.0, -0.55, 0.0), (0.0, 0.55, 0.0))
    """Arm base positions in world, m (bases are not rotated)."""
    home: tuple[tuple[float, float, float], ...] = ((0.45, -0.3, 0.45), (0.45, 0.3, 0.45))
    """End-effector positions at connect, world, m."""
    fail_after: float | None = None
    """Raise a simulated robot error (a reflex) from ``drain()`` after this many seconds."""
    seed: int = 0
    """Seed of the torque noise."""

    def __post_init__(self) -> None:
        if not self.control_rate_hz > 0:
            raise ValueError(f"control_rate_hz must be positive, got {self.control_rate_hz}")
        if self.buffer_cycles < 1:
            raise ValueError(f"buffer_cycles must be at least 1, got {self.buffer_cycles}")
        if not self.max_speed > 0:
            raise ValueError(f"max_speed must be positive, got {self.max_speed}")
        for name in ("base_positions", "home"):
            points = np.asarray(getattr(self, name), dtype=np.float64)
            if points.shape != (N_ARMS, 3) or not np.all(np.isfinite(points)):
                raise ValueError(f"{name} must be {N_ARMS} finite points (x, y, z)")


# Fixed synthetic map from end-effector displacement to joint angles, rad/m, shape (7, 3).
_JOINT_MAP = np.random.default_rng(12345).normal(scale=1.5, size=(ARM_DOF, 3))
_Q_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
# Gripper pointing down: x forward, z down.
_EE_ROTATION = np.diag([1.0, -1.0, -1.0])


class SyntheticBackend(Backend):
    """Synthetic two-arm motion through the backend protocol (thread-safe)."""

    def __init__(self, config: SyntheticConfig | None = None) -> None:
        self.config = config or SyntheticConfig()
        self._lock = threading.Lock()
        self._connected = False
        self._modes = [Mode.IDLE] * N_ARMS
        self._origin_ns = 0
        self._rng = np.random.default_rng(self.config.seed)
        self._home = np.asarray(self.config.home, dtype=np.float64)
        self._bases = [np.eye(4) for _ in range(N_ARMS)]
        for base, position in zip(self._bases, self.config.base_positions, strict=True):
            base[:3, 3] = position
        self._reset_motion()

    def _reset_motion(self) -> None:
        self._position = self._home.copy()
        self._velocity = np.zeros((N_ARMS, 3))
        self._targets: dict[int, FloatArray] = {}
        self._path: TimedPath | None = None
        self._path_start = 0.0
        self._width = np.full(N_ARMS, GRIPPER_OPEN)
        self._width_target = self._width.copy()
        self._next_seq = 0
        self._buffer: deque[RobotState] = deque(maxlen=self.config.buffer_cycles)
        self._latest: RobotState | None = None
        self._fault_fired = False  # fail_after fires once per connection
        self._fault: str | None = None  # until recover(), as the real pair refuses commands

    # -- identity and connection -------------------------------------------------------------

    @property
    def info(self) -> BackendInfo:
        extra = {"clock": "CLOCK_MONOTONIC", "seed": str(self.config.seed)}
        if self._origin_ns:
            extra["clock_origin_monotonic_ns"] = str(self._origin_ns)
        return BackendInfo(
            kind="synthetic",
            control_rate_hz=self.config.control_rate_hz,
            arms=tuple(
                ArmInfo(name=f"synthetic{i}", base_pose=self._bases[i], version="synthetic 1")
                for i in range(N_ARMS)
            ),
            library=f"dresscapture synthetic, numpy {np.__version__}",
            can_guide_by_targets=True,
            extra=extra,
        )

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def arm_modes(self) -> tuple[Mode, ...]:
        return tuple(self._modes)

    def connect(self) -> None:
        with self._lock:
            if self._connected:
                return
            self._reset_motion()
            self._origin_ns = time.monotonic_ns()
            self._modes = [Mode.IDLE] * N_ARMS
            self._connected = True
            self._advance()

    def close(self) -> None:
        with self._lock:
            self._connected = False
            self._targets.clear()
            self._path = None

    # -- the control loop --------------------------------------------------------------------

    def _now(self) -> float:
        return (time.monotonic_ns() - self._origin_ns) * 1e-9

    def _advance(self) -> None:
        """Produce every control cycle due by now (under the lock)."""
        rate = self.config.control_rate_hz
        due = int(self._now() * rate) + 1  # cycles 0 .. due-1 have happened
        n = due - self._next_seq
        if n <= 0:
            return
        # Only the newest buffer_cycles states survive; the motion still covers every cycle.
        seqs = np.arange(self._next_seq, due)
        times = seqs / rate
        start_position = self._position.copy()
        positions = np.empty((n, N_ARMS, 3))
        for arm in range(N_ARMS):
            positions[:, arm] = self._motion(arm, times)
        dt = 1.0 / rate
        velocities = np.diff(np.concatenate([start_position[None], positions]), axis=0) / dt
        widths = self._gripper_widths(n, dt)
        self._position = positions[-1].copy()
        self._velocity = velocities[-1].copy()
        self._next_seq = due
        keep = min(n, self.config.buffer_cycles)
        displacement = positions[-keep:] - self._home  # (keep, arms, 3)
        q = _Q_HOME + np.einsum("jk,nak->naj", _JOINT_MAP, displacement)
        dq = np.einsum("jk,nak->naj", _JOINT_MAP, velocities[-keep:])
        tau = 4.0 * np.sin(q) + self._rng.normal(scale=0.05, size=q.shape)
        poses = np.tile(np.eye(4), (keep, N_ARMS, 1, 1))
        poses[..., :3, :3] = _EE_ROTATION
        poses[..., :3, 3] = positions[-keep:]
        for k in range(keep):
            i = n - keep + k
            arms = tuple(
                ArmState(
                    q=q[k, a],
                    dq=dq[k, a],
                    tau=tau[k, a],
                    ee_pose=poses[k, a],
                    gripper_width=float(widths[i, a]),
                )
                for a in range(N_ARMS)
            )
            self._buffer.append(RobotState(seq=int(seqs[i]), time=float(times[i]), arms=arms))
        self._latest = self._buffer[-1]

    def _motion(self, arm: int, times: FloatArray) -> FloatArray:
        """End-effector positions of one arm at ``times``, shape (n, 3)."""
        start = self._position[arm]
        path = self._path
        if self._modes[arm] is Mode.FOLLOW and path is not None and arm in path.arms:
            local = np.clip(times - self._path_start, 0.0, path.duration)
            points = path.positions_of(arm)
            return np.stack([np.interp(local, path.times, points[:, k]) for k in range(3)], 1)
        target = self._targets.get(arm)
        if self._modes[arm] is not Mode.GUIDING or target is None:
            return np.tile(start, (times.size, 1))
        offset = target - start
        distance = float(np.linalg.norm(offset))
        step = self.config.max_speed / self.config.control_rate_hz
        travelled = np.minimum(step * np.arange(1, times.size + 1), distance)
        direction = offset / distance if distance > 0 else np.zeros(3)
        return start + travelled[:, None] * direction

    def _gripper_widths(self, n: int, dt: float) -> FloatArray:
        steps = GRIPPER_SPEED * dt * np.arange(1, n + 1)[:, None]
        delta = self._width_target - self._width
        widths = self._width + np.sign(delta) * np.minimum(steps, np.abs(delta))
        self._width = widths[-1].copy()
        return widths

    def read_state(self) -> RobotState:
        self.require_connected()
        with self._lock:
            self._advance()
            assert self._latest is not None
            return self._latest

    def drain(self, timeout: float = 0.1) -> list[RobotState]:
        self.require_connected()
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                self._advance()
                fail_after = self.config.fail_after
                if fail_after is not None and not self._fault_fired and self._now() >= fail_after:
                    self._fault_fired = True
                    self._modes = [Mode.IDLE] * N_ARMS
                    self._targets.clear()
                    self._path = None
                    self._buffer.clear()
                    self._fault = (
                        f"synthetic robot error (a simulated reflex) at t = {fail_after:.3f} s; "
                        "the arms stopped. Recover them (the app's Recover arms, recover()) "
                        "before moving them again."
                    )
                    raise BackendError(self._fault)
                if self._buffer:
                    states = list(self._buffer)
                    self._buffer.clear()
                    return states
                wait = (self._next_seq / self.config.control_rate_hz) - self._now()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return []
            time.sleep(max(0.0, min(wait, remaining)))

    # -- commands ----------------------------------------------------------------------------

    @property
    def fault(self) -> str | None:
        return self._fault

    def _check_usable(self) -> None:
        self.require_connected()
        if self._fault is not None:
            raise BackendError(f"{self._fault} (the arms refuse new commands until recovered)")

    def set_mode(self, mode: Mode, arms: Iterable[int] | None = None) -> None:
        chosen = mode_request(mode, arms)
        self._check_usable()
        with self._lock:
            self._advance()
            for arm in chosen:
                self._modes[arm] = mode
                self._targets.pop(arm, None)
            if Mode.FOLLOW not in self._modes:
                self._path = None

    def guide(self, targets: Mapping[int, ArrayLike]) -> None:
        self.require_connected()
        checked = {}
        for arm, target in targets.items():
            point = np.asarray(target, dtype=np.float64)
            if arm not in range(N_ARMS) or point.shape != (3,) or not np.all(np.isfinite(point)):
                raise BackendError(f"guide target for {arm_label(arm)} must be a finite (3,) point")
            checked[arm] = point
        with self._lock:
            for arm in checked:
                if self._modes[arm] is not Mode.GUIDING:
                    raise BackendError(
                        f"guide() needs {arm_label(arm)} in GUIDING mode (it is in "
                        f"{self._modes[arm].value}); call set_mode(Mode.GUIDING) first"
                    )
            self._advance()
            self._targets.update(checked)

    def follow(self, path: TimedPath) -> None:
        self._check_usable()
        with self._lock:
            self._advance()
            for arm in path.arms:
                distance = float(np.linalg.norm(path.positions_of(arm)[0] - self._position[arm]))
                if distance > PATH_START_TOLERANCE:
                    raise BackendError(
                        f"the path starts {distance * 1000:.0f} mm from {arm_label(arm)}; plan an "
                        "approach to its first point first"
                    )
            self._path = path
            self._path_start = self._next_seq / self.config.control_rate_hz
            for arm in path.arms:
                self._modes[arm] = Mode.FOLLOW
                self._targets.pop(arm, None)

    def motion_finished(self) -> bool:
        with self._lock:
            if self._connected:
                self._advance()
            path = self._path
            return (
                path is None
                or all(self._modes[arm] is not Mode.FOLLOW for arm in path.arms)
                or self._now() >= self._path_start + path.duration
            )

    def stop(self) -> None:
        with self._lock:
            if self._connected:
                self._advance()
            self._targets.clear()
            self._path = None
            self._modes = [Mode.HOLD] * N_ARMS

    def gripper(self, arm: int, command: Gripper) -> bool:
        self.require_connected()
        if arm not in range(N_ARMS):
            raise BackendError(f"there is no arm index {arm}; arm indices are 0..{N_ARMS - 1}")
        with self._lock:
            self._advance()
            self._width_target[arm] = GRIPPER_OPEN if command is Gripper.OPEN else GRIPPER_GRASPED
        return True

    def recover(self) -> None:
        with self._lock:
            self._fault = None
            self._modes = [Mode.IDLE] * N_ARMS
