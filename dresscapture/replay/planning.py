"""Plan a replay: approach, time law, and every check that must pass before anything moves.

:func:`plan_replay` turns a generated bimanual path (world positions per arm, optionally the GMR's
per-point position covariances) into a :class:`ReplayPlan`: a straight approach from where the
arms are to the path's start, the shared jerk-limited time law under the speed cap
(:mod:`dresscapture.replay.timing`), inverse kinematics of every sample on the FR3 model with the
joint-limit and joint-velocity checks, and the workspace check. Its :class:`Preview` is the dry
run: planned duration and the closest approach to each limit.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import SafetyError
from dresscapture.kinematics import ArmKinematics, KinematicsError
from dresscapture.replay import timing
from dresscapture.replay.limits import SafetyLimits
from dresscapture.robots.base import ArmInfo, RobotState, TimedPath, arm_label

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)

#: Spacing of the approach samples, metres.
APPROACH_STEP = 0.005
#: Segments shorter than this (for every arm) are merged, metres.
_MIN_STEP = 1e-6


@dataclass(frozen=True)
class ArmPreview:
    """What one arm's part of a plan comes closest to."""

    arm: int
    approach_distance: float
    """Straight distance from the current position to the path's start, m."""
    path_length: float
    """Length travelled, approach included, m."""
    peak_speed: float
    """Highest planned segment speed, m/s."""
    joint_clearance: float
    """Smallest distance of any joint to its limit along the plan, rad."""
    joint_clearance_index: int
    """Which joint (0-based) comes closest to its limit."""
    peak_joint_velocity_fraction: float
    """Highest planned joint speed as a fraction of that joint's velocity limit."""
    workspace_clearance: float | None
    """Smallest distance to the workspace box's faces, m (``None`` without a box)."""


@dataclass(frozen=True)
class Preview:
    """The dry run of a plan, shown to the operator before anything moves."""

    duration: float
    """Planned duration, approach included, s."""
    approach_duration: float
    """Time until the generated path's first sample is reached, s."""
    speed_limit: float
    """The shared progress speed the plan is built for, m/s."""
    limited_by: str
    """What set :attr:`speed_limit`: ``"speed cap"`` or ``"joint N velocity"``."""
    speed_cap: float
    """The configured cap, m/s."""
    arms: tuple[ArmPreview, ...]

    def lines(self) -> list[str]:
        """Human-readable lines (degrees for angles)."""
        out = [
            f"planned duration {self.duration:.2f} s (approach {self.approach_duration:.2f} s)",
            f"speed cap {self.speed_cap:.3f} m/s; planned for {self.speed_limit:.3f} m/s "
            f"(limited by {self.limited_by})",
        ]
        for arm in self.arms:
            box = (
                "no workspace box"
                if arm.workspace_clearance is None
                else f"workspace clearance {arm.workspace_clearance * 100:.1f} cm"
            )
            out.append(
                f"{arm_label(arm.arm)}: approach {arm.approach_distance * 100:.1f} cm, "
                f"length {arm.path_length:.3f} m, peak speed {arm.peak_speed:.3f} m/s, "
                f"closest joint limit {np.rad2deg(arm.joint_clearance):.1f} deg "
                f"(joint {arm.joint_clearance_index + 1}), peak joint speed "
                f"{arm.peak_joint_velocity_fraction * 100:.0f} % of its limit, {box}"
            )
        return out


@dataclass(frozen=True)
class ReplayPlan:
    """A checked, timed plan ready for :class:`dresscapture.replay.Replay`.

    Attributes
    ----------
    path : TimedPath
        What the backend executes: approach followed by the generated path, shape (A, M, 3).
    band : ndarray, shape (A, M, 3, 3)
        World position covariance of each sample (zero on the approach), m^2.
    joints : ndarray, shape (A, M, 7)
        The IK solution of every sample, rad.
    path_start : int
        Index of the generated path's first sample in ``path``.
    """

    path: TimedPath
    band: FloatArray
    joints: FloatArray
    path_start: int
    preview: Preview
    limits: SafetyLimits


def _validate(
    positions: ArrayLike, covariances: ArrayLike | None, arms: Sequence[int]
) -> tuple[FloatArray, FloatArray]:
    pts = np.asarray(positions, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] < 2:
        raise SafetyError(f"a path must have shape (A, n, 3) with n >= 2, got {pts.shape}")
    if pts.shape[0] != len(arms):
        raise SafetyError(f"the path has {pts.shape[0]} arms' rows but names arms {tuple(arms)}")
    if not np.all(np.isfinite(pts)):
        raise SafetyError("the path contains NaN or inf positions; generate it again")
    if covariances is None:
        return pts, np.zeros((*pts.shape, 3))
    cov = np.asarray(covariances, dtype=np.float64)
    if cov.shape != (*pts.shape, 3):
        raise SafetyError(f"covariances must have shape {(*pts.shape, 3)}, got {cov.shape}")
    symmetric = 0.5 * (cov + cov.swapaxes(-1, -2))
    if not np.all(np.isfinite(cov)) or np.any(np.linalg.eigvalsh(symmetric) < -1e-12):
        raise SafetyError("covariances must be finite and positive semi-definite")
    return pts, cov


def plan_replay(
    positions: ArrayLike,
    state: RobotState,
    arm_infos: Sequence[ArmInfo],
    limits: SafetyLimits,
    *,
    arms: Sequence[int] = (0, 1),
    covariances: ArrayLike | None = None,
    kinematics: ArmKinematics | None = None,
) -> ReplayPlan:
    """Plan and check a replay; raise :class:`SafetyError` if any check fails.

    Parameters
    ----------
    positions : array-like, shape (A, n, 3)
        The generated path of each moving arm, world frame, metres.
    state : RobotState
        Where the arms are now (start of the approach, orientation kept, IK seed).
    arm_infos : sequence of ArmInfo
        Each arm's placement (``base_pose``), from ``backend.info.arms``.
    limits : SafetyLimits
        Speed cap, joint margins, workspace.
    arms : sequence of int
        Which arm each row of ``positions`` drives; ``(0,)`` is the single-arm baseline.
    covariances : array-like, shape (A, n, 3, 3), optional
        The GMR's world position covariance of each generated sample (the guard band).
    kinematics : ArmKinematics, optional
        The FR3 model (``ArmKinematics.fr3()`` by default).
    """
    arms = tuple(int(a) for a in arms)
    pts, cov = _validate(positions, covariances, arms)
    kin = kinematics if kinematics is not None else ArmKinematics.fr3()
    start = np.stack([state.arms[a].ee_position for a in arms])  # (A, 3)
    distance = np.linalg.norm(pts[:, 0] - start, axis=-1)
    n_approach = int(np.ceil(distance.max() / APPROACH_STEP)) if distance.max() > 0 else 0
    fractions = np.linspace(0.0, 1.0, n_approach + 1)[:-1] if n_approach else np.zeros(1)
    approach = start[:, None] + fractions[None, :, None] * (pts[:, :1] - start[:, None])
    full = np.concatenate([approach, pts], axis=1)
    band = np.concatenate([np.zeros((len(arms), approach.shape[1], 3, 3)), cov], axis=1)
    steps = np.linalg.norm(np.diff(full, axis=1), axis=-1).max(axis=0)
    keep = np.concatenate([[True], steps > _MIN_STEP])
    path_start = int(np.count_nonzero(keep[: approach.shape[1]]))
    full, band = full[:, keep], band[:, keep]
    if full.shape[1] < 2:
        raise SafetyError("the arms are already at the end of this path; nothing to replay")

    workspace_clearance: list[float | None] = [None] * len(arms)
    box = limits.workspace
    if box is not None:
        clear = box.clearance(full)  # (A, M)
        for row, arm in enumerate(arms):
            worst = int(np.argmin(clear[row]))
            workspace_clearance[row] = float(clear[row, worst])
            if clear[row, worst] < 0:
                raise SafetyError(
                    f"{arm_label(arm)}'s planned position {full[row, worst].round(3).tolist()} "
                    "(sample "
                    f"{worst}) is {-clear[row, worst] * 100:.1f} cm outside the workspace box "
                    f"{box.lower.round(3).tolist()}..{box.upper.round(3).tolist()}; "
                    "check the keypoints and the arms' calibration, or widen the workspace"
                )

    joints = np.stack(
        [_solve_ik(kin, state, arm_infos[a], full[row], a, limits) for row, a in enumerate(arms)]
    )
    sigma = timing.progress(full)
    dsigma = np.diff(sigma)  # (M-1,)
    dq = np.abs(np.diff(joints, axis=1))  # (A, M-1, 7)
    allowed = limits.joint_velocity_fraction * kin.velocity_limits  # (7,)
    with np.errstate(divide="ignore"):
        ceiling = np.where(dq > 0, allowed * dsigma[None, :, None] / dq, np.inf)
    joint_speed = float(ceiling.min())
    speed = min(limits.planning_speed, joint_speed)
    limited_by = "speed cap"
    if joint_speed < limits.planning_speed:
        joint = int(np.unravel_index(np.argmin(ceiling), ceiling.shape)[2])
        limited_by = f"joint {joint + 1} velocity"
        _log.info("replay slowed to %.3f m/s by %s", speed, limited_by)
    times = timing.parametrise(
        sigma, velocity=speed, acceleration=limits.acceleration, jerk=limits.jerk
    )
    path = TimedPath(times=times, positions=full, arms=arms, joints=joints)

    seg_speed = timing.speeds(times, full)  # (A, M-1)
    joint_fraction = (dq / np.diff(times)[None, :, None]) / kin.velocity_limits
    previews = []
    for row, arm in enumerate(arms):
        clearance = np.minimum(joints[row] - kin.lower, kin.upper - joints[row])  # (M, 7)
        worst_joint = int(np.unravel_index(np.argmin(clearance), clearance.shape)[1])
        previews.append(
            ArmPreview(
                arm=arm,
                approach_distance=float(distance[row]),
                path_length=float(np.linalg.norm(np.diff(full[row], axis=0), axis=-1).sum()),
                peak_speed=float(seg_speed[row].max()),
                joint_clearance=float(clearance.min()),
                joint_clearance_index=worst_joint,
                peak_joint_velocity_fraction=float(joint_fraction[row].max()),
                workspace_clearance=workspace_clearance[row],
            )
        )
    preview = Preview(
        duration=path.duration,
        approach_duration=float(times[min(path_start, times.size - 1)]),
        speed_limit=speed,
        limited_by=limited_by,
        speed_cap=limits.speed_cap,
        arms=tuple(previews),
    )
    return ReplayPlan(
        path=path, band=band, joints=joints, path_start=path_start, preview=preview, limits=limits
    )


def _solve_ik(
    kin: ArmKinematics,
    state: RobotState,
    info: ArmInfo,
    world_positions: FloatArray,
    arm: int,
    limits: SafetyLimits,
) -> FloatArray:
    """Joint positions (M, 7) for each world position (M, 3), keeping the start orientation."""
    base_inv = np.linalg.inv(info.base_pose)
    current = state.arms[arm]
    target = base_inv @ current.ee_pose  # T_base_ee now; its rotation is kept along the path
    q = np.asarray(current.q, dtype=np.float64)
    out = np.empty((world_positions.shape[0], 7))
    for k, p in enumerate(world_positions):
        target[:3, 3] = (base_inv @ np.append(p, 1.0))[:3]
        try:
            q = kin.ik(target, q, tolerance=1e-5, rotation_tolerance=1e-4, attempts=3)
        except KinematicsError as error:
            raise SafetyError(
                f"{arm_label(arm)} cannot reach planned sample {k} at {p.round(3).tolist()} "
                "(world) with "
                f"its current hand orientation: {error}. Check the keypoints and the arms' "
                "calibration, or move the person closer"
            ) from error
        clearance = np.minimum(q - kin.lower, kin.upper - q)
        if clearance.min() < limits.joint_margin:
            joint = int(np.argmin(clearance))
            raise SafetyError(
                f"{arm_label(arm)} would come within {np.rad2deg(clearance[joint]):.1f} deg of "
                "joint "
                f"{joint + 1}'s limit at planned sample {k} (margin "
                f"{np.rad2deg(limits.joint_margin):.1f} deg); start from a posture further from "
                "the limit or move the person"
            )
        out[k] = q
    return out
