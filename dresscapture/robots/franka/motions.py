"""The franky motions the backend runs, and how a :class:`TimedPath` becomes one.

All targets are in the arm's base frame (franky's ``O_T_EE``); every motion runs in franky's C++
control loop.

* :func:`hold` — keep the current pose (Cartesian impedance, never finishes by itself).
* :func:`guiding` — kinesthetic teaching: zero torque on top of the robot's gravity
  compensation, joint damping, soft repulsion near the joint limits.
* :func:`joint_waypoints` — a replay: the plan's checked joint positions with their velocities
  and arrival times, jerk-limited by Ruckig under per-joint velocity limits; holds the last
  waypoint when done. The robot runs the joint trajectory the replay's checks ran on.
* :func:`waypoints` — a path without joints: Cartesian waypoints with planned velocities and
  arrival times under the robot's Cartesian limits, the elbow left to the robot.
* :func:`follow_targets` — one arm's row of a :class:`TimedPath` as base-frame poses and
  velocities, thinned to about one waypoint per period.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dresscapture.robots.base import TimedPath

FloatArray = NDArray[np.float64]

#: franky's Cartesian trajectory generator (Ruckig) limits x, y and z each on its own, in a frame
#: it re-anchors at every waypoint (src/motion/cartesian_waypoint_motion.cpp,
#: getAbsoluteInputLimits): a vector whose every component is within a limit can be sqrt(3)
#: times as long. Each axis gets its share of the true (Euclidean) limit.
AXES_PER_NORM = math.sqrt(3.0)


#: The share of the speed cap that franky's generator is given. Where franky's control thread
#: missed cycles it extrapolates its target (``PositionWaypointMotion::extrapolateMotion``): the
#: position advances by the mean of the robot's desired velocity ``O_dP_EE_d``, which is not
#: clipped to the limit, and the clipped next one. That velocity follows libfranka's low-pass
#: filtered commands, which overshoot after a late command. With the per-axis limit at the full
#: cap the generator's true speed reached 0.2503 m/s over 10 ms under a 0.25 m/s cap, with 9
#: late commands within 20 ms of it (the simulated pair beside three busy processes, no realtime
#: priority; tests/test_franka_safety.py, the diagonal move).
SPEED_HEADROOM = 0.95


def per_axis(norm_limit: float) -> float:
    """The per-axis limit under which no velocity (acceleration, jerk) is longer than
    ``norm_limit``, whatever its direction: ``norm_limit / sqrt(3)``."""
    return norm_limit / AXES_PER_NORM


def axis_speed(cap: float) -> float:
    """The generator's per-axis speed limit under the true speed ``cap``: its share
    (:data:`SPEED_HEADROOM`) divided among the axes (:func:`per_axis`)."""
    return per_axis(SPEED_HEADROOM * cap)


def hold(franky: Any, pose: FloatArray) -> Any:
    """Hold ``pose`` (4, 4), base frame, under the robot's Cartesian impedance."""
    return franky.CartesianWaypointMotion(
        [franky.CartesianWaypoint(franky.Affine(pose))], return_when_finished=False
    )


def guiding(
    franky: Any, q: FloatArray, damping: FloatArray, lower: FloatArray, upper: FloatArray
) -> Any:
    """Guiding from joint positions ``q`` (7,): zero torque on top of gravity compensation, less
    ``damping`` (7,) N m s/rad times the joint velocities; repulsion near ``lower``/``upper``
    (7,) rad.

    With damping, franky's joint impedance controller without stiffness (``JointImpedanceMotion``:
    its torque ``-damping * dq`` computed at 1 kHz in the control loop, no spring to ``q``); with
    all zeros, a zero-torque motion. Neither finishes by itself.
    """
    limits = {
        "lower_joint_limits": np.asarray(lower, dtype=np.float64),
        "upper_joint_limits": np.asarray(upper, dtype=np.float64),
    }
    damping = np.asarray(damping, dtype=np.float64)
    if not np.any(damping):
        return franky.SimpleTorqueMotion(initial_torque=np.zeros(7), signal_timeout=None, **limits)
    return franky.JointImpedanceMotion(
        target=np.asarray(q, dtype=np.float64),
        stiffness=np.zeros(7),
        damping=damping,
        compensate_coriolis=False,  # as zero torque: only the damping is added
        **limits,
    )


def waypoints(
    franky: Any,
    times_ms: NDArray[np.int64],
    poses: FloatArray,
    velocities: FloatArray,
    factor: float,
) -> Any:
    """A Cartesian waypoint motion through ``poses`` (M, 4, 4).

    ``times_ms`` (M,) are the planned arrival times (robot ms from the start, strictly
    increasing, the first > 0), each waypoint's minimum time the gap to the previous one;
    ``velocities`` (M, 3) the planned linear velocities (m/s); ``factor`` scales the robot's
    Cartesian velocity limit. The motion keeps holding its last waypoint when done: the arms stay
    where the path ends (holding the garment) instead of dropping to the robot's idle hold.
    """
    targets = []
    previous = 0
    for ms, pose, vel in zip(times_ms, poses, velocities, strict=True):
        twist = franky.Twist(np.asarray(vel, dtype=np.float64), np.zeros(3))
        state = franky.CartesianState(
            franky.RobotPose(franky.Affine(pose)), franky.RobotVelocity(twist)
        )
        targets.append(
            franky.CartesianWaypoint(state, minimum_time=franky.Duration(int(ms - previous)))
        )
        previous = int(ms)
    return franky.CartesianWaypointMotion(
        targets,
        relative_dynamics_factor=franky.RelativeDynamicsFactor(factor, 1.0, 1.0),
        return_when_finished=False,
    )


def joint_waypoints(
    franky: Any, times_ms: NDArray[np.int64], joints: FloatArray, velocities: FloatArray
) -> Any:
    """A joint waypoint motion through ``joints`` (M, 7), rad.

    ``times_ms`` (M,) are the planned arrival times as for :func:`waypoints`, ``velocities``
    (M, 7) the planned joint velocities (rad/s). Ruckig runs each joint under the robot's joint
    limits (``joint_velocity_limit`` et al., set per replay while the arm is idle). The motion
    keeps holding its last waypoint when done.
    """
    targets = []
    previous = 0
    for ms, q, dq in zip(times_ms, joints, velocities, strict=True):
        state = franky.JointState(np.asarray(q, dtype=np.float64), np.asarray(dq, dtype=np.float64))
        targets.append(
            franky.JointWaypoint(state, minimum_time=franky.Duration(int(ms - previous)))
        )
        previous = int(ms)
    return franky.JointWaypointMotion(targets, return_when_finished=False)


def joint_velocities(times: FloatArray, joints: FloatArray) -> FloatArray:
    """Planned joint velocities (M, 7) of ``joints`` (M, 7) at ``times`` (M,): central
    differences, zero at both ends (the path starts and ends at rest)."""
    dq = np.gradient(joints, times, axis=0)
    dq[0] = dq[-1] = 0.0
    return dq


def waypoint_samples(ms: NDArray[np.int64], period_ms: int) -> NDArray[np.bool_]:
    """Mask of the samples sent as waypoints: about one per ``period_ms``, always the last.

    The start (where the arm is) is never a waypoint. Ruckig interpolates between waypoints with
    the planned velocities, so a smooth path needs few; every waypoint switch costs the
    generator a replanning step.
    """
    keep = np.zeros(ms.size, dtype=bool)
    last = ms[0]
    for k in range(1, ms.size - 1):
        if ms[k] - last >= period_ms:
            keep[k] = True
            last = ms[k]
    keep[-1] = True
    return keep


def follow_targets(
    path: TimedPath, row: int, base_pose: FloatArray, current_pose: FloatArray, limit: float
) -> tuple[FloatArray, FloatArray]:
    """Base-frame poses (M, 4, 4) and velocities (M, 3) of row ``row`` of ``path``.

    Without orientations in the path the arm keeps ``current_pose``'s (world) orientation;
    velocities are the path's central differences, zero at both ends, at most ``limit`` m/s.
    """
    base_inv = np.linalg.inv(base_pose)
    world = path.positions[row]
    poses = np.repeat((base_inv @ current_pose)[None], world.shape[0], axis=0)
    poses[:, :3, 3] = world @ base_inv[:3, :3].T + base_inv[:3, 3]
    if path.orientations is not None:
        from scipy.spatial.transform import Rotation

        quats = np.asarray(path.orientations[row])[:, [1, 2, 3, 0]]  # (w,x,y,z) -> (x,y,z,w)
        poses[:, :3, :3] = base_inv[:3, :3] @ Rotation.from_quat(quats).as_matrix()
    vel = np.gradient(poses[:, :3, 3], path.times, axis=0)
    vel[0] = vel[-1] = 0.0
    norm = np.linalg.norm(vel, axis=-1, keepdims=True)
    vel = np.where(norm > limit, vel * limit / np.maximum(norm, 1e-12), vel)
    return poses, vel
