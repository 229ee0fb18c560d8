"""The twin's arm controller: Cartesian impedance with bounded force, as on the real FR3.

Per arm and control cycle (the torque interface of libfranka's ``cartesian_impedance_control``
example, run inside the simulation)::

    F   = clip(K_t (x_d - x) + D_t (v_d - v), |F| <= F_max)        translational, N
    M   = clip(K_r log(R_d R^T) - D_r omega, |M| <= M_max)         rotational, N m
    tau = J^T [F; M] + N^T (K_n (q_rest - q) - D_n dq) + c(q, dq) + g(q)

with ``J`` the end-effector Jacobian (MuJoCo's ``mj_jacSite`` on the simulated model), ``N`` the
dynamically-inconsistent null-space projector ``I - J^+ J`` and ``c + g`` MuJoCo's bias forces.
The force bound is what lets a jammed garment hold an arm back instead of being torn through the
subject's arm: the arm lags its target by at most ``F_max / K_t`` plus what damping adds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from dresscapture.sim import physical
from dresscapture.sim.scene import ArmHandles
from dresscapture.sim.subject import SceneConfigError

FloatArray = NDArray[np.float64]


#: numpy's own LAPACK ``gesv`` gufunc, the one ``np.linalg.solve`` calls (None where numpy has
#: no such private module).
_GESV = getattr(getattr(np.linalg, "_umath_linalg", None), "solve", None)


def stacked_solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.linalg.solve`` for stacks of float64 systems ``(n, 6, 6) x (n, 6, 1)``, calling the
    LAPACK ``gesv`` gufunc that ``np.linalg.solve`` itself calls, without its per-call checks and
    its ``errstate`` context: on a pair of 6×6 systems the wrapper costs about 13 of its 16 µs,
    a third of both arms' controllers per step. The same routine with the same signature gives
    the same bits (``tests/test_sim_control.py`` checks it). The systems solved here are
    ``J J^T + eps I``, positive definite, so the singular-matrix error the wrapper would raise
    cannot occur; where numpy has no such gufunc, the public function is used."""
    if _GESV is None:  # pragma: no cover - numpy without the private gufunc module
        return np.asarray(np.linalg.solve(a, b))
    return np.asarray(_GESV(a, b, signature="dd->d"))


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of the Cartesian impedance (SI units).

    Attributes
    ----------
    stiffness, damping : float
        Translational stiffness (N/m) and damping (N s/m).
    rotational_stiffness, rotational_damping : float
        N m/rad and N m s/rad.
    force_limit, torque_limit : float
        Bounds on the commanded end-effector force (N) and moment (N m). The defaults are
        :mod:`dresscapture.sim.physical`'s (sources there): stiff, position-like tracking with
        the force bound at half ISO/TS 15066's upper-arm limit.
    nullspace_stiffness, nullspace_damping : float
        Posture task in the null space, N m/rad and N m s/rad.
    """

    stiffness: float = physical.ARM_TRACKING_STIFFNESS
    damping: float = physical.ARM_TRACKING_DAMPING
    rotational_stiffness: float = 40.0
    rotational_damping: float = 2.5
    force_limit: float = physical.ARM_FORCE_LIMIT
    torque_limit: float = 5.0
    nullspace_stiffness: float = 8.0
    nullspace_damping: float = 1.5

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value > 0):
                raise SceneConfigError(f"impedance gain {name} must be positive, got {value}")


def _as_slice(indices: NDArray[np.int64]) -> slice:
    start = int(indices[0])
    if not np.array_equal(indices, np.arange(start, start + len(indices))):
        raise SceneConfigError("an arm's joints must be consecutive in the model")
    return slice(start, start + len(indices))


def _rotation_error(target: FloatArray, current: FloatArray) -> FloatArray:
    """World-frame rotation vector taking ``current`` to ``target`` ((3, 3); ``current`` may be
    MuJoCo's flat row-major (9,))."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target @ current.reshape(3, 3).T).ravel())
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _clip_norm(vector: FloatArray, limit: float) -> FloatArray:
    # The squares summed by numpy's reduction, as ImpedancePair sums each arm's in one call
    # (``vector @ vector``, BLAS's dot, may round differently on other processors).
    norm = math.sqrt(float((vector * vector).sum()))
    return vector * (limit / norm) if norm > limit else vector


class CartesianImpedance:
    """Torque commands for one arm; call :meth:`torques` once per control cycle."""

    def __init__(self, model: mujoco.MjModel, arm: ArmHandles, gains: ImpedanceGains) -> None:
        self._model = model
        self._arm = arm
        self.gains = gains
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        limits = model.actuator_ctrlrange[arm.torque_actuators]
        self._lower, self._upper = limits[:, 0].copy(), limits[:, 1].copy()
        self._jac = np.zeros((6, len(arm.dofs)))
        self._wrench = np.zeros(6)
        self._eps = 1e-4 * np.eye(6)
        self._site = arm.ee_site
        # The arm's joints are consecutive: slices are much cheaper than index arrays here.
        self._dofs = _as_slice(arm.dofs)
        self._qpos = _as_slice(arm.qpos)

    def torques(
        self,
        data: mujoco.MjData,
        position: FloatArray,
        velocity: FloatArray,
        rotation: FloatArray,
        q_rest: FloatArray,
    ) -> FloatArray:
        """Joint torques (7,), N m, tracking ``position`` (3,) m, ``velocity`` (3,) m/s and
        ``rotation`` (3, 3) in world, with ``q_rest`` (7,) rad as the null-space posture."""
        g, dofs, site = self.gains, self._dofs, self._site
        jac = self._jac
        mujoco.mj_jacSite(self._model, data, self._jacp, self._jacr, site)
        jac[:3] = self._jacp[:, dofs]
        jac[3:] = self._jacr[:, dofs]
        dq = data.qvel[dofs]
        twist = jac @ dq
        wrench = self._wrench
        wrench[:3] = _clip_norm(
            g.stiffness * (position - data.site_xpos[site]) + g.damping * (velocity - twist[:3]),
            g.force_limit,
        )
        wrench[3:] = _clip_norm(
            g.rotational_stiffness * _rotation_error(rotation, data.site_xmat[site])
            - g.rotational_damping * twist[3:],
            g.torque_limit,
        )
        posture = (
            g.nullspace_stiffness * (q_rest - data.qpos[self._qpos]) - g.nullspace_damping * dq
        )
        # Null-space projection N^T = I - J^T (J J^T + eps I)^-1 J: the posture task cannot
        # disturb the end effector.
        projected = posture - jac.T @ np.linalg.solve(jac @ jac.T + self._eps, jac @ posture)
        tau = jac.T @ wrench + projected + data.qfrc_bias[dofs]
        return np.clip(tau, self._lower, self._upper)


class JointHold:
    """Joint-space PD around a posture: the arm standing still (``IDLE``), like engaged brakes."""

    def __init__(self, model: mujoco.MjModel, arm: ArmHandles) -> None:
        self._arm = arm
        self._limits = model.actuator_ctrlrange[arm.torque_actuators]
        self.stiffness = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
        self.damping = 2.0 * np.sqrt(self.stiffness * 0.3)

    def torques(self, data: mujoco.MjData, q_hold: FloatArray) -> FloatArray:
        """Joint torques (7,) holding ``q_hold`` (7,) rad."""
        arm = self._arm
        tau = self.stiffness * (q_hold - data.qpos[arm.qpos]) - self.damping * data.qvel[arm.dofs]
        tau += data.qfrc_bias[arm.dofs]
        return np.clip(tau, self._limits[:, 0], self._limits[:, 1])


#: An MjData and its qvel, qpos, site_xpos, site_xmat (3×3) and qfrc_bias arrays.
_DataArrays = tuple[mujoco.MjData, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


class ImpedancePair:
    """:class:`CartesianImpedance` of several arms in one pass: the same control law and the
    same floating-point operations per arm (stacked matrix products, solves and element-wise
    arithmetic give results identical to the per-arm calls, which the tests check), with one
    numpy call for all arms where the per-arm controllers make one each. The twin uses it
    whenever every arm is under the impedance."""

    def __init__(self, controllers: list[CartesianImpedance]) -> None:
        n = len(controllers)
        gains = [c.gains for c in controllers]

        def thrice(values: list[float]) -> FloatArray:
            """One row per arm: its value for each of the three axes."""
            return np.repeat(np.array(values)[:, None], 3, axis=1)

        # The translational and rotational terms as one (n, 6) wrench, K (error) + D (target
        # velocity - twist): the target's angular velocity is zero, and K_r e_r + D_r (0 - w)
        # rounds exactly as K_r e_r - D_r w does.
        self._k6 = np.hstack([thrice([g.stiffness for g in gains]),
                              thrice([g.rotational_stiffness for g in gains])])  # fmt: skip
        self._d6 = np.hstack([thrice([g.damping for g in gains]),
                              thrice([g.rotational_damping for g in gains])])  # fmt: skip
        self._limits = np.array([[g.force_limit, g.torque_limit] for g in gains])
        self._sites = np.array([c._site for c in controllers])

        # The joint-space terms are columns (n, 7, 1): the same element-wise arithmetic as rows,
        # and the matrix products take them without reshaping.
        def columns(rows: list[Any]) -> NDArray[Any]:
            return np.array(rows)[..., None]

        self._kn = columns([[g.nullspace_stiffness] for g in gains])
        self._dn = columns([[g.nullspace_damping] for g in gains])
        self._dofs = columns([np.arange(c._dofs.start, c._dofs.stop) for c in controllers])
        self._qpos = columns([np.arange(c._qpos.start, c._qpos.stop) for c in controllers])
        self._lower = columns([c._lower for c in controllers])
        self._upper = columns([c._upper for c in controllers])
        self._jac = np.zeros((n, 6, self._dofs.shape[1]))
        self._jac_t = self._jac.transpose(0, 2, 1)
        self._eps = controllers[0]._eps
        self._error = np.zeros((n, 6))
        self._target_velocity = np.zeros((n, 6))
        self._quat = np.empty(4)
        self._rotation = np.empty((n, 3, 3))
        self._linear_error, self._linear_velocity = self._error[:, :3], self._target_velocity[:, :3]
        # Views made once: each arm's Jacobian blocks (MuJoCo's buffers and this pair's stack),
        # its rotation matrix flat, and the rotational part of its error.
        self._jac_copies = [
            (c._model, c._jacp, c._jacr, c._site,
             self._jac[k, :3], c._jacp[:, c._dofs], self._jac[k, 3:], c._jacr[:, c._dofs])
            for k, c in enumerate(controllers)
        ]  # fmt: skip
        self._rotation_rows = [(self._rotation[k].reshape(9), self._error[k, 3:]) for k in range(n)]
        self._bound: _DataArrays | None = None

    def _arrays(self, data: mujoco.MjData) -> _DataArrays:
        """``data``'s qvel, qpos, site_xpos, site_xmat (as 3×3 matrices) and qfrc_bias, as
        views kept from the first call with this ``data`` (each attribute read makes a new array
        object; the memory behind them is the MjData's own for its whole life)."""
        bound = self._bound
        if bound is None or bound[0] is not data:
            xmat = data.site_xmat.reshape(-1, 3, 3)
            bound = (data, data.qvel, data.qpos, data.site_xpos, xmat, data.qfrc_bias)
            self._bound = bound
        return bound

    def torques(
        self,
        data: mujoco.MjData,
        positions: FloatArray,
        velocities: FloatArray,
        rotations: FloatArray,
        q_rests: FloatArray,
    ) -> FloatArray:
        """Joint torques (n, 7), N m, of every arm: targets ``positions`` (n, 3) m,
        ``velocities`` (n, 3) m/s, ``rotations`` (n, 3, 3) and null-space postures ``q_rests``
        (n, 7) rad, as :meth:`CartesianImpedance.torques` takes them per arm."""
        _, qvel, qpos, site_xpos, site_xmat, bias = self._arrays(data)
        jac = self._jac
        for model, jacp, jacr, site, to_p, from_p, to_r, from_r in self._jac_copies:
            mujoco.mj_jacSite(model, data, jacp, jacr, site)
            np.copyto(to_p, from_p)
            np.copyto(to_r, from_r)
        jac_t = self._jac_t
        dq = qvel[self._dofs]  # (n, 7, 1): the joint-space terms stay columns
        twist = np.matmul(jac, dq)[..., 0]
        error, quat = self._error, self._quat
        np.subtract(positions, site_xpos[self._sites], out=self._linear_error)
        np.matmul(
            rotations, site_xmat[self._sites].transpose(0, 2, 1),
            out=self._rotation,
        )  # fmt: skip
        for flat, rotational_error in self._rotation_rows:
            mujoco.mju_mat2Quat(quat, flat)
            mujoco.mju_quat2Vel(rotational_error, quat, 1.0)
        np.copyto(self._linear_velocity, velocities)
        wrench = self._k6 * error + self._d6 * (self._target_velocity - twist)
        # Each arm's force and moment bounded on its own norm, as _clip_norm does.
        parts = wrench.reshape(-1, 2, 3)
        norms = np.sqrt(np.add.reduce(parts * parts, axis=2))  # ndarray.sum's own reduction
        over = norms > self._limits
        if np.count_nonzero(over):
            scale = np.ones_like(norms)
            scale[over] = self._limits[over] / norms[over]
            parts *= scale[..., None]
        posture = self._kn * (q_rests[..., None] - qpos[self._qpos]) - self._dn * dq
        gram = np.matmul(jac, jac_t) + self._eps
        solved = stacked_solve(gram, np.matmul(jac, posture))
        projected = posture - np.matmul(jac_t, solved)
        tau = np.matmul(jac_t, wrench[..., None]) + projected + bias[self._dofs]
        # np.clip's bits from its two ufuncs, without the wrapper (a microsecond or two a call).
        return np.minimum(np.maximum(tau, self._lower), self._upper)[..., 0]
