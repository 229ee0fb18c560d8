"""Forward and inverse kinematics of one FR3 arm with its Franka Hand, through Pinocchio.

The model is the project's own MJCF (``resources/fr3.xml``, generated from Franka's published
modified-DH parameters), loaded with ``pinocchio.buildModelFromMJCF`` — the same file the MuJoCo
twin simulates, so both backends agree on where the end effector is. The end effector is the
hand's TCP (the ``ee`` site, libfranka's ``O_T_EE`` with the Franka Hand): 0.107 m flange plus
0.1034 m hand along the last axis, the hand turned by -pi/4.

All poses are in the arm's base frame (``T_base_ee``), metres and radians. Compose with the arm's
``ArmInfo.base_pose`` for world coordinates.

An :class:`ArmKinematics` owns a Pinocchio ``Data`` workspace: use one instance per thread
(``ArmKinematics.fr3()`` is cheap after the first call; the parsed model is shared read-only).

Example::

    kin = ArmKinematics.fr3()
    T = kin.fk(kin.HOME)                   # (4, 4); T[:3, 3] ~ (0.307, 0, 0.487)
    q = kin.ik(T[:3, 3] + [0, 0.1, 0], kin.HOME, position_only=True)
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dresscapture.errors import DresscaptureError
from dresscapture.resources import resource_path

FloatArray = NDArray[np.float64]

#: Name of the end-effector site (frame) in the MJCF.
EE_FRAME = "ee"
#: The FR3's usual home posture, rad.
FR3_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
FR3_HOME.setflags(write=False)


#: Largest joint step of one IK iteration, rad.
_MAX_STEP = 0.2


class KinematicsError(DresscaptureError, ValueError):
    """A pose that cannot be reached within the joint limits, or malformed kinematic input."""


@dataclass(frozen=True)
class _ParsedModel:
    model: Any  # pinocchio.Model of the 7 arm joints (fingers locked open)
    frame_id: int
    velocity_limits: FloatArray


def _import_pinocchio() -> Any:
    try:
        import pinocchio as pin
    except ImportError as error:  # pragma: no cover - part of the base install
        raise KinematicsError(
            "Pinocchio is not installed; run scripts/setup (it installs the 'pin' package)"
        ) from error
    return pin


@functools.cache
def _parse(path: Path) -> _ParsedModel:
    pin = _import_pinocchio()
    full = pin.buildModelFromMJCF(str(path))
    arm_joints = [f"joint{i}" for i in range(1, 8)]
    lock = [
        full.getJointId(name)
        for name in full.names[1:]
        if name not in arm_joints  # the finger slides: kinematically irrelevant for the TCP
    ]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if model.nq != 7:
        raise KinematicsError(f"{path} must describe a 7-joint arm, found {model.nq} joints")
    if not model.existFrame(EE_FRAME):
        raise KinematicsError(f"{path} has no {EE_FRAME!r} site for the end effector")
    root = ET.parse(path).getroot()
    numeric = root.find("./custom/numeric[@name='velocity_limits']")
    if numeric is None:
        raise KinematicsError(f"{path} has no custom numeric 'velocity_limits'")
    velocity = np.array([float(v) for v in numeric.attrib["data"].split()])
    if velocity.shape != (7,) or np.any(velocity <= 0):
        raise KinematicsError(f"{path}: velocity_limits must be 7 positive numbers")
    velocity.setflags(write=False)
    return _ParsedModel(model=model, frame_id=model.getFrameId(EE_FRAME), velocity_limits=velocity)


def _as_q(q: ArrayLike, name: str = "q") -> FloatArray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (7,):
        raise KinematicsError(f"{name} must have shape (7,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise KinematicsError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class ArmKinematics:
    """FK, Jacobian and IK of one arm (7 joints) at its end-effector frame.

    Attributes
    ----------
    lower, upper : ndarray, shape (7,)
        Joint position limits, rad.
    velocity_limits : ndarray, shape (7,)
        Joint speed limits, rad/s.
    HOME : ndarray, shape (7,)
        The home posture, rad.
    """

    HOME: FloatArray = FR3_HOME

    def __init__(self, model_path: Path) -> None:
        pin = _import_pinocchio()
        parsed = _parse(Path(model_path).resolve())
        self._pin = pin
        self._model = parsed.model
        self._data = parsed.model.createData()
        self._frame = parsed.frame_id
        self.model_path = Path(model_path)
        self.lower: FloatArray = np.array(parsed.model.lowerPositionLimit)
        self.upper: FloatArray = np.array(parsed.model.upperPositionLimit)
        self.velocity_limits: FloatArray = parsed.velocity_limits
        for array in (self.lower, self.upper):
            array.setflags(write=False)

    @classmethod
    def fr3(cls) -> ArmKinematics:
        """The project's FR3 + Franka Hand model (``resources/fr3.xml``)."""
        return cls(resource_path("fr3.xml"))

    def within_limits(self, q: ArrayLike, margin: float = 0.0) -> bool:
        """True when every joint is inside its limits shrunk by ``margin`` rad."""
        arr = _as_q(q)
        return bool(np.all(arr >= self.lower + margin) and np.all(arr <= self.upper - margin))

    def fk(self, q: ArrayLike) -> FloatArray:
        """End-effector pose ``T_base_ee``, shape (4, 4), for joint positions ``q`` (7,) rad."""
        pin = self._pin
        pin.framesForwardKinematics(self._model, self._data, _as_q(q))
        return np.array(self._data.oMf[self._frame].homogeneous)

    def jacobian(self, q: ArrayLike) -> FloatArray:
        """Geometric Jacobian at the end effector, shape (6, 7), rows ``(v; omega)``.

        Expressed in the base frame's orientation at the end-effector point
        (``LOCAL_WORLD_ALIGNED``): ``[v_ee; omega] = J @ dq``.
        """
        pin = self._pin
        return np.array(
            pin.computeFrameJacobian(
                self._model, self._data, _as_q(q), self._frame, pin.LOCAL_WORLD_ALIGNED
            )
        )

    def ik(
        self,
        target: ArrayLike,
        q_init: ArrayLike,
        *,
        position_only: bool = False,
        tolerance: float = 1e-6,
        rotation_tolerance: float = 1e-5,
        max_iterations: int = 300,
        attempts: int = 10,
        seed: int = 0,
    ) -> FloatArray:
        """Joint positions that put the end effector at ``target``, within the joint limits.

        Damped least squares on Pinocchio's FK and Jacobian, each step clamped to the limits,
        started from ``q_init`` and, if that fails, from seeded random postures near it.

        Parameters
        ----------
        target : array-like, shape (4, 4) or (3,)
            ``T_base_ee`` or an end-effector position (base frame, metres).
        q_init : array-like, shape (7,)
            Where to start (the current posture): the solution stays close to it when possible.
        position_only : bool
            Ignore the orientation of a (4, 4) target (a (3,) target is always position-only).
        tolerance, rotation_tolerance : float
            Accepted position error (m) and orientation error (rad).
        max_iterations, attempts : int
            Iterations per start, number of starts.
        seed : int
            Seed of the restart postures.

        Raises
        ------
        KinematicsError
            If no start converges within the limits (the target is out of reach).
        """
        pin = self._pin
        tgt = np.asarray(target, dtype=np.float64)
        if tgt.shape == (3,):
            position_only = True
            goal = pin.SE3(np.eye(3), tgt)
        elif tgt.shape == (4, 4):
            goal = pin.SE3(tgt[:3, :3], tgt[:3, 3])
        else:
            raise KinematicsError(
                f"target must have shape (4, 4) (a pose) or (3,) (a position), got {tgt.shape}"
            )
        if not np.all(np.isfinite(tgt)):
            raise KinematicsError("target must be finite")
        q0 = np.clip(_as_q(q_init, "q_init"), self.lower, self.upper)
        rng = np.random.default_rng(seed)
        best: tuple[float, FloatArray] = (np.inf, q0)
        for attempt in range(attempts):
            if attempt == 0:
                start = q0
            elif attempt == 1 and not position_only:
                # Reach the position first, then turn: escapes most orientation local minima.
                start = self._solve(goal, q0, True, tolerance, rotation_tolerance, max_iterations)
            else:
                spread = 0.2 + 0.8 * attempt / attempts
                start = np.clip(q0 + rng.normal(scale=spread, size=7), self.lower, self.upper)
            q = self._solve(
                goal, start, position_only, tolerance, rotation_tolerance, max_iterations
            )
            pos_err, rot_err = self._errors(goal, q)
            if position_only:
                rot_err = 0.0
            if pos_err <= tolerance and rot_err <= rotation_tolerance:
                return q
            score = pos_err + 0.1 * rot_err
            if score < best[0]:
                best = (score, q)
        pos_err, rot_err = self._errors(goal, best[1])
        raise KinematicsError(
            f"target {tgt[:3, 3].tolist() if tgt.ndim == 2 else tgt.tolist()} (base frame) is out "
            f"of reach within the joint limits: best attempt off by {pos_err * 1000:.1f} mm"
            + ("" if position_only else f" and {np.rad2deg(rot_err):.1f} deg")
            + "; move the target closer to the arm or relax the orientation"
        )

    def _errors(self, goal: Any, q: FloatArray) -> tuple[float, float]:
        current = self._pose(q)
        pos = float(np.linalg.norm(goal.translation - current.translation))
        rot = float(np.linalg.norm(self._pin.log3(current.rotation.T @ goal.rotation)))
        return pos, rot

    def _pose(self, q: FloatArray) -> Any:
        self._pin.framesForwardKinematics(self._model, self._data, q)
        return self._data.oMf[self._frame]

    def _solve(
        self,
        goal: Any,
        q: FloatArray,
        position_only: bool,
        tolerance: float,
        rotation_tolerance: float,
        max_iterations: int,
    ) -> FloatArray:
        pin = self._pin
        damping = 1e-4
        q = q.copy()
        for _ in range(max_iterations):
            current = self._pose(q)
            if position_only:
                error = goal.translation - current.translation
                jac = pin.computeFrameJacobian(
                    self._model, self._data, q, self._frame, pin.LOCAL_WORLD_ALIGNED
                )[:3]
                done = np.linalg.norm(error) <= tolerance
            else:
                # Error twist in the end-effector frame, and the matching local Jacobian.
                error = pin.log6(current.actInv(goal)).vector
                jac = pin.Jlog6(current.actInv(goal)) @ pin.computeFrameJacobian(
                    self._model, self._data, q, self._frame, pin.LOCAL
                )
                done = (
                    np.linalg.norm(current.translation - goal.translation) <= tolerance
                    and np.linalg.norm(error[3:]) <= rotation_tolerance
                )
            if done:
                break
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(jac.shape[0]), error)
            largest = float(np.max(np.abs(dq)))
            if largest > _MAX_STEP:  # far targets: short steps keep the linearisation valid
                dq *= _MAX_STEP / largest
            q = np.clip(q + dq, self.lower, self.upper)
        return q
