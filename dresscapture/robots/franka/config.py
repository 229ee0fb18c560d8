"""Configuration of the real FR3 pair: one host per arm, its base pose, how it is guided.

Example::

    config = FrankaConfig(arms=(
        FrankaArmConfig(name="left", host="172.16.0.2", base_pose=T_world_left),
        FrankaArmConfig(name="right", host="172.16.1.2", base_pose=T_world_right),
    ))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dresscapture.errors import BackendError
from dresscapture.robots.base import HARD_MAX_SPEED, N_ARMS
from dresscapture.robots.franka.collision import CollisionThresholds
from dresscapture.robots.franka.end_effector import EndEffector

FloatArray = NDArray[np.float64]

Guiding = Literal["zero-torque", "robot"]

#: The FR3's rated payload, kg, end effector included (Franka Research 3 datasheet, "Payload").
FR3_PAYLOAD = 3.0

#: The joint damping of libfranka's joint impedance example, N m s/rad per joint
#: (``examples/joint_impedance_control.cpp``, ``d_gains``): the damping Franka ships as running
#: on the FR3 in its 1 kHz torque loop, the most :attr:`FrankaConfig.guiding_damping` may ask.
LIBFRANKA_EXAMPLE_DAMPING = (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0)
#: Guiding's default joint damping, N m s/rad: a tenth of :data:`LIBFRANKA_EXAMPLE_DAMPING`.
#: Moving the arm by hand at 0.5 rad/s, the operator feels 2.5 N m about each of joints 1–4
#: (about 5 N at the hand half a metre out); a released arm slows with a time constant of the
#: link's inertia over its damping instead of floating on, and a residual torque the gravity
#: model leaves (the garment's weight before its load is set, say) drifts it at only its size
#: over the damping: 0.1 rad/s for 0.5 N m on a shoulder joint.
GUIDING_DAMPING = tuple(d / 10 for d in LIBFRANKA_EXAMPLE_DAMPING)


@dataclass(frozen=True)
class FrankaArmConfig:
    """One FR3 arm."""

    name: str
    """Operator-facing name, e.g. ``"left"``."""
    host: str
    """Host name or IP address of the arm's control box (FCI), e.g. ``"172.16.0.2"``."""
    base_pose: FloatArray = field(default_factory=lambda: np.eye(4))
    """``T_world_base``, shape (4, 4), from the calibration file."""
    guiding: Guiding = "zero-torque"
    """How kinesthetic teaching moves the arm: ``"zero-torque"`` runs a zero-torque controller
    (the robot compensates gravity; the arm moves freely under the hand); ``"robot"`` uses the
    robot's own guiding mode (all six axes and the elbow unlocked; the operator holds the
    guiding buttons at the flange). Only choose ``"robot"`` for servers that implement the
    guiding-mode command — real FR3 control boxes do; the franky-sim test server does not."""
    gripper: bool = True
    """Whether a Franka Hand is mounted and should be connected."""

    def __post_init__(self) -> None:
        if not self.name or not self.host:
            raise BackendError("every arm needs a name and a host in the robot configuration")
        pose = np.asarray(self.base_pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise BackendError(f"base_pose of arm {self.name!r} must be a finite (4, 4) transform")
        rot = pose[:3, :3]
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise BackendError(
                f"base_pose of arm {self.name!r} has no proper rotation; calibrate the arms again"
            )
        if self.guiding not in ("zero-torque", "robot"):
            raise BackendError(
                f"guiding of arm {self.name!r} must be 'zero-torque' or 'robot', got "
                f"{self.guiding!r}"
            )
        object.__setattr__(self, "base_pose", pose)


@dataclass(frozen=True)
class FrankaConfig:
    """The pair of arms and the settings shared by both."""

    arms: tuple[FrankaArmConfig, ...]
    """Exactly two arms; arm 0 is the paper's "robot arm 1" (single-arm baseline)."""
    realtime: bool = True
    """Require a realtime kernel (libfranka's default on the real arms). Set False only for
    simulated servers or a quick look at the state: without it the 1 kHz loop may miss cycles."""
    max_speed: float = HARD_MAX_SPEED
    """Cap on the end effector's true (Euclidean) speed, m/s (at most 0.25). franky's trajectory
    generator limits x, y and z separately, so each axis gets 95 % of ``max_speed / sqrt(3)``
    (:func:`~dresscapture.robots.franka.motions.axis_speed`: the rest is headroom for the
    cycles a busy computer misses)."""
    max_acceleration: float = 2.0
    """Cap on the end effector's true acceleration, m/s^2 (per axis: divided by sqrt(3))."""
    max_jerk: float = 100.0
    """Cap on the end effector's true jerk, m/s^3 (per axis: divided by sqrt(3))."""
    waypoint_period_ms: int = 50
    """Spacing of the waypoints handed to franky's trajectory generator, ms of path time."""
    stall_timeout: float = 0.1
    """An arm that delivers no new state for this long is treated as disconnected, s."""
    watchdog_timeout: float | None = 0.5
    """How long a replay may run while no Python thread of this program runs (its state
    readers beat the watchdog) before the watchdog process freezes it, so that the robots stop
    the motion, s
    (:mod:`~dresscapture.robots.franka.deadman`). At the 0.25 m/s cap an arm goes at most
    12.5 cm unwatched before it stops. ``None`` starts no watchdog: only for simulated servers."""
    switch_interval: float | None = 0.0005
    """Python's thread switch interval while connected, s (``sys.setswitchinterval``; restored
    on close). The state readers need the interpreter lock within a control cycle; with the
    default 5 ms any busy Python thread holds it for five cycles and states are lost.
    ``None`` leaves the interpreter's setting alone."""
    freeze_gc: bool = True
    """Move every object alive at connect into the collector's permanent generation
    (``gc.freeze()``; undone on close), so that a full collection — which holds the interpreter
    lock while it walks every object — does not stall the state readers for tens of cycles in
    a process with large models loaded."""
    reader_priority: int = 10
    """Realtime (FIFO) priority of the state-reader threads where the system permits it, so
    that a busy machine cannot starve them; below libfranka's control loop (99). 0 keeps the
    normal scheduler."""
    grasp_width: float = 0.0
    """Width the gripper closes to when grasping the garment, m."""
    grasp_force: float = 40.0
    """Grasping force, N."""
    grasp_epsilon: float = 0.03
    """Accepted width error when grasping (cloth is thin and soft), m."""
    grasp_min_width: float = 0.001
    """A grasp that ends with the fingers closer than this closed on nothing, m, and fails.
    libfranka reports a grasp as done whenever the fingers end within ``grasp_width`` ±
    ``grasp_epsilon`` (``include/franka/gripper.h``), which with the defaults includes fingers
    closed on each other (the Franka Hand's fully closed width is 0). Set it below the thickness
    of the garment's edge as the fingers pinch it (measure it with the hand: ``robot check``
    prints the gripper width)."""
    gripper_speed: float = 0.05
    """Finger speed, m/s."""
    garment_load: float = 0.0
    """The mass each hand carries once it grasped the garment, kg: half the garment's weighed
    mass when both hands hold it. Set on the robot as its payload (libfranka ``setLoad``) at the
    fingertips while the hand holds it, 0 again once it opens, so gravity compensation and the
    contact estimate include it: above the 0.05 kg mass tolerance of the end-effector check
    (:mod:`~dresscapture.robots.franka.end_effector`), an unmodelled load would make a
    zero-torque arm sink and read as a contact force. 0: no load is set."""
    collision: CollisionThresholds = field(default_factory=CollisionThresholds)
    """Collision thresholds of the reflexes per mode (hold, replay, guiding), set before each
    mode's motion starts (:mod:`~dresscapture.robots.franka.collision`)."""
    end_effector: EndEffector = field(default_factory=EndEffector)
    """What each arm must report as mounted at connect (Desk → Settings → End effector) and
    the hand's stroke: by default the Franka Hand
    (:mod:`~dresscapture.robots.franka.end_effector`)."""
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The touching point of the tool used for keypoints and calibration, in the end-effector
    frame, m (the robot file's ``tool_offset``): every keypoint the arms touch, in the CLI and in
    the app, is taken there (:attr:`FrankaBackend.tool_offset`)."""
    guiding_damping: tuple[float, ...] = GUIDING_DAMPING
    """Joint damping while guiding (``"zero-torque"`` arms), N m s/rad per joint: the robot adds
    ``-guiding_damping * dq`` to the zero torque on top of its gravity compensation, in franky's
    1 kHz loop, so that a released arm comes to rest instead of drifting. All zeros: no damping
    (the arm floats). At most libfranka's example damping (:data:`LIBFRANKA_EXAMPLE_DAMPING`);
    the default is a tenth of it (:data:`GUIDING_DAMPING`)."""
    home_hands: bool = False
    """Home each hand at connect before its stroke is checked (the fingers close and open
    fully, so only with nothing and no one between them: ``robot check --home``). Off, the
    stroke the hand measured at its last homing is checked."""

    def __post_init__(self) -> None:
        if len(self.arms) != N_ARMS:
            raise BackendError(f"the robot configuration needs {N_ARMS} arms, got {len(self.arms)}")
        hosts = [arm.host for arm in self.arms]
        if len(set(hosts)) != len(hosts):
            raise BackendError(f"each arm needs its own host; got {hosts}")
        if not (0 < self.max_speed <= HARD_MAX_SPEED):
            raise BackendError(
                f"max_speed must be in (0, {HARD_MAX_SPEED}] m/s, got {self.max_speed}"
            )
        for name in (
            "max_acceleration",
            "max_jerk",
            "stall_timeout",
            "grasp_force",
            "grasp_epsilon",
            "gripper_speed",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise BackendError(f"{name} must be a positive number, got {value}")
        if self.watchdog_timeout is not None and not (0.05 <= self.watchdog_timeout <= 2.0):
            raise BackendError(
                f"watchdog_timeout must be in [0.05, 2] s or null, got {self.watchdog_timeout}"
            )
        if self.switch_interval is not None and not (0 < self.switch_interval <= 0.005):
            raise BackendError(
                f"switch_interval must be in (0, 0.005] s or null, got {self.switch_interval}"
            )
        offset = np.asarray(self.tool_offset, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise BackendError(
                f"tool_offset must be three numbers in metres, got {self.tool_offset}"
            )
        object.__setattr__(self, "tool_offset", tuple(float(v) for v in offset))
        damping = np.asarray(self.guiding_damping, dtype=np.float64)
        most = np.array(LIBFRANKA_EXAMPLE_DAMPING)
        if damping.shape != (7,) or not np.all(np.isfinite(damping)):
            raise BackendError(
                f"guiding_damping must be seven numbers in N m s/rad, got {self.guiding_damping}"
            )
        if np.any(damping < 0) or np.any(damping > most):
            raise BackendError(
                f"guiding_damping must be between 0 and libfranka's example damping "
                f"{list(most)} N m s/rad per joint, got {damping.tolist()}"
            )
        object.__setattr__(self, "guiding_damping", tuple(float(v) for v in damping))
        if not (0 <= self.reader_priority <= 98):
            raise BackendError(f"reader_priority must be in 0..98, got {self.reader_priority}")
        if not (1 <= self.waypoint_period_ms <= 1000):
            raise BackendError(
                f"waypoint_period_ms must be in 1..1000, got {self.waypoint_period_ms}"
            )
        if not (0 <= self.grasp_min_width < 0.08):
            raise BackendError(
                f"grasp_min_width must be within the hand's 0..0.08 m, got {self.grasp_min_width}"
            )
        payload = FR3_PAYLOAD - self.end_effector.mass
        if not (np.isfinite(self.garment_load) and 0 <= self.garment_load <= payload):
            raise BackendError(
                f"garment_load must be in 0..{payload:.2f} kg (the FR3's {FR3_PAYLOAD:.0f} kg "
                f"payload less the end effector's {self.end_effector.mass:.2f} kg), got "
                f"{self.garment_load}"
            )
        if not (0 <= self.grasp_width <= 0.08):
            raise BackendError(
                f"grasp_width must be within the hand's 0..0.08 m, got {self.grasp_width}"
            )
