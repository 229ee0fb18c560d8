"""The twin's simulation core: the scene, both arms' controllers and grippers, one step at a time.

Single-threaded and deterministic — :class:`dresscapture.sim.backend.SimBackend` runs it on its
physics thread; tests and benchmarks may step it directly. One :meth:`Twin.step` is one control
cycle (:data:`dresscapture.sim.scene.TIMESTEP`).

Each arm is under one controller at a time: a joint hold (``IDLE``), or the Cartesian impedance
tracking a target that is fixed (``HOLD``), set from outside (``GUIDING``) or read from a
:class:`~dresscapture.robots.base.TimedPath` (``FOLLOW``).

Grippers: ``GRASP`` closes the fingers; if the TCP is within :data:`GRASP_REACH` of the garment's
grasp point assigned to that arm, the cloth is held from then on (a hard point constraint between
hand and cloth, so what limits the pull is the arm's bounded force). The helper who put the
garment on hands each grasp point over to the gripper that takes it, and lets go of the rest once
a gripper has pulled the garment by :data:`HANDOVER_DISTANCE`. ``OPEN`` releases the cloth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from dresscapture.robots.base import ArmState, GarmentState, Gripper, RobotState, TimedPath
from dresscapture.sim.control import CartesianImpedance, ImpedanceGains, ImpedancePair, JointHold
from dresscapture.sim.garment import encircles, strain
from dresscapture.sim.scene import TIMESTEP, Scene
from dresscapture.sim.subject import SceneConfigError, SubjectArm

FloatArray = NDArray[np.float64]

#: Largest TCP distance from its grasp point at which a grasp catches the cloth, m.
GRASP_REACH = 0.03
#: Finger opening per finger when open, and when pinching the cloth, m.
FINGER_OPEN = 0.04
FINGER_ON_CLOTH = 0.002
#: Longest a gripper motion takes, s.
GRIPPER_TIME = 0.4
#: The helper lets go of the whole garment once a gripper has pulled its point this far, m.
HANDOVER_DISTANCE = 0.02
#: How often fall-off is checked, steps.
_FALL_CHECK_EVERY = 10


@dataclass
class _ArmControl:
    kind: str  # "joint" or "cartesian"
    q_hold: FloatArray
    position: FloatArray
    velocity: FloatArray
    rotation: FloatArray


@dataclass
class _GripperState:
    target: float
    holding: bool
    started: float
    result: bool = True


@dataclass(frozen=True)
class TwinSnapshot:
    """What a renderer needs of one instant: simulated time and the full ``qpos``."""

    time: float
    qpos: FloatArray


class Twin:
    """The simulated scene with its controllers; not thread-safe (one thread steps it)."""

    def __init__(
        self,
        scene: Scene,
        gains: ImpedanceGains | None = None,
        subject_motion: Callable[[float], SubjectArm] | None = None,
    ) -> None:
        """``subject_motion(t)``: the subject's posture at simulated time ``t``, for a scene
        built with ``movable_subject``; None keeps the arm still."""
        if subject_motion is not None and scene.subject_mocap is None:
            raise SceneConfigError("a moving subject needs a scene built with movable_subject")
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = scene.start_qpos
        for arm in scene.arms:
            self.data.ctrl[arm.finger_actuators] = FINGER_OPEN
        mujoco.mj_forward(self.model, self.data)
        gains = gains or ImpedanceGains()
        self._impedance = [CartesianImpedance(self.model, arm, gains) for arm in scene.arms]
        self._impedance_pair = ImpedancePair(self._impedance)
        arms = scene.arms
        self._ee_sites = np.array([arm.ee_site for arm in arms])
        self._arm_qpos = np.array([arm.qpos for arm in arms])
        self._arm_dofs = np.array([arm.dofs for arm in arms])
        self._arm_actuators = np.array([arm.torque_actuators for arm in arms])
        self._finger_qpos = np.array([arm.finger_qpos for arm in arms])
        self._joint_hold = [JointHold(self.model, arm) for arm in scene.arms]
        self._control = [self._hold_here(k, "joint") for k in range(2)]
        self._grippers = [_GripperState(FINGER_OPEN, False, 0.0) for _ in range(2)]
        self._path: TimedPath | None = None
        self._path_start = 0.0
        self._path_rotations: list[FloatArray] = []
        self._fell_off = False
        self._grasped_at: list[FloatArray | None] = [None, None]
        self._centreline = scene.config.subject.centreline()
        self._subject_motion = subject_motion
        self._subject_now = scene.config.subject
        self._vert0 = int(self.model.flex_vertadr[0])
        self._nvert = int(self.model.flex_vertnum[0])
        index = np.arange(len(scene.armscye))
        self._armscye_edges = np.column_stack([index, np.roll(index, -1)])
        self._armscye_rest = scene.armscye_rest
        self.seq = 0

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since the start, s."""
        return float(self.data.time)

    def ee_pose(self, arm: int) -> FloatArray:
        """``T_world_ee`` of one arm, shape (4, 4)."""
        handles = self.scene.arms[arm]
        pose = np.eye(4)
        pose[:3, :3] = self.data.site_xmat[handles.ee_site].reshape(3, 3)
        pose[:3, 3] = self.data.site_xpos[handles.ee_site]
        return pose

    def robot_state(self) -> RobotState:
        """Both arms now, as the backend protocol reports them (each arm's arrays are rows of
        arrays made for this state: nothing is shared with the simulation or another state)."""
        data = self.data
        sites = self._ee_sites
        poses = np.zeros((len(sites), 4, 4))
        poses[:, :3, :3] = data.site_xmat[sites].reshape(-1, 3, 3)
        poses[:, :3, 3] = data.site_xpos[sites]
        poses[:, 3, 3] = 1.0
        q, dq = data.qpos[self._arm_qpos], data.qvel[self._arm_dofs]
        tau = data.actuator_force[self._arm_actuators]
        grippers = data.qpos[self._finger_qpos].sum(axis=1).tolist()
        arms = tuple(
            ArmState(q=q[k], dq=dq[k], tau=tau[k], ee_pose=poses[k], gripper_width=grippers[k])
            for k in range(len(sites))
        )
        return RobotState(seq=self.seq, time=float(data.time), arms=arms)

    def cloth_points(self) -> FloatArray:
        """Every cloth point in world, shape (N, 3), m."""
        return self.data.flexvert_xpos[self._vert0 : self._vert0 + self._nvert].copy()

    def armscye(self) -> FloatArray:
        """The armscye ring's points in world, shape (M, 3), m."""
        return self.cloth_points()[self.scene.armscye]

    def garment_state(self) -> GarmentState:
        """Armscye, fall-off, holding and the armscye's strain, now."""
        ring = self.armscye()
        return GarmentState(
            time=self.time,
            armscye=ring,
            fell_off=self._fell_off or not encircles(ring, self._centreline),
            held=tuple(g.holding for g in self._grippers),
            strain=strain(ring, self._armscye_edges, self._armscye_rest),
        )

    def holding(self, arm: int) -> bool:
        """True when this arm's gripper holds the cloth."""
        return self._grippers[arm].holding

    def snapshot(self) -> TwinSnapshot:
        """A copy of what is needed to render this instant."""
        return TwinSnapshot(time=self.time, qpos=self.data.qpos.copy())

    # -- commands --------------------------------------------------------------------------
    def _hold_here(self, arm: int, kind: str) -> _ArmControl:
        pose = self.ee_pose(arm)
        return _ArmControl(
            kind=kind,
            q_hold=self.data.qpos[self.scene.arms[arm].qpos].copy(),
            position=pose[:3, 3].copy(),
            velocity=np.zeros(3),
            rotation=pose[:3, :3].copy(),
        )

    def hold_joints(self, arm: int) -> None:
        """Hold the arm's current joint positions (``IDLE``)."""
        self._control[arm] = self._hold_here(arm, "joint")

    def hold_pose(self, arm: int) -> None:
        """Hold the current end-effector pose under the impedance (``HOLD``, ``GUIDING``)."""
        self._control[arm] = self._hold_here(arm, "cartesian")

    def set_target(
        self, arm: int, position: FloatArray, velocity: FloatArray | None = None
    ) -> None:
        """Move the impedance target of a Cartesian-controlled arm (keeps its orientation)."""
        control = self._control[arm]
        if control.kind != "cartesian":
            self._control[arm] = control = self._hold_here(arm, "cartesian")
        control.position = np.array(position, dtype=np.float64)
        control.velocity = np.zeros(3) if velocity is None else np.array(velocity, dtype=float)

    def start_path(self, path: TimedPath) -> None:
        """Follow ``path`` from now on; arms it does not move hold their pose."""
        self._path = path
        self._path_start = self.time
        self._path_rotations = []
        for row, arm in enumerate(path.arms):
            control = self._control[arm]
            if control.kind != "cartesian":
                self._control[arm] = control = self._hold_here(arm, "cartesian")
            if path.orientations is not None:
                mats = np.empty((len(path.times), 9))
                for i, quat in enumerate(path.orientations[row]):
                    mujoco.mju_quat2Mat(mats[i], quat)
                self._path_rotations.append(mats.reshape(-1, 3, 3))
        for arm in range(2):
            if arm not in path.arms:
                self.hold_pose(arm)

    @property
    def path_active(self) -> bool:
        """True while a path is being followed."""
        return self._path is not None

    def cancel_path(self) -> None:
        """Forget the path (the targets stay where they were)."""
        self._path = None

    def gripper(self, arm: int, command: Gripper) -> None:
        """Start a gripper motion; :meth:`gripper_done` tells when it ended and how."""
        state = self._grippers[arm]
        state.started = self.time
        if command is Gripper.OPEN:
            if state.holding:
                self.data.eq_active[self.scene.hold[arm]] = 0
            state.target, state.holding, state.result = FINGER_OPEN, False, True
            return
        if state.holding:
            state.result = True
            return
        vertex = self.scene.vertex_bodies[self.scene.grasp_points[arm]]
        tcp = self.data.site_xpos[self.scene.arms[arm].ee_site]
        point = self.data.xpos[vertex]
        if np.linalg.norm(point - tcp) > GRASP_REACH:
            state.target, state.result = 0.0, False  # closes on nothing
            return
        hand = self.scene.arms[arm].hand_body
        eq = self.scene.hold[arm]
        rot = self.data.xmat[hand].reshape(3, 3)
        self.model.eq_data[eq, :3] = 0.0
        self.model.eq_data[eq, 3:6] = rot.T @ (point - self.data.xpos[hand])
        self.data.eq_active[eq] = 1
        self.data.eq_active[self.scene.helper[arm]] = 0  # the helper hands this point over
        self._grasped_at[arm] = point.copy()
        state.target, state.holding, state.result = FINGER_ON_CLOTH, True, True

    def gripper_done(self, arm: int) -> bool | None:
        """``None`` while the fingers move, then whether the command ended as asked."""
        state = self._grippers[arm]
        handles = self.scene.arms[arm]
        fingers = self.data.qpos[handles.finger_qpos]
        speeds = self.data.qvel[
            self.model.jnt_dofadr[self.model.actuator_trnid[handles.finger_actuators, 0]]
        ]
        settled = np.all(np.abs(fingers - state.target) < 5e-4) and np.all(np.abs(speeds) < 1e-3)
        if settled or self.time - state.started >= GRIPPER_TIME:
            return state.result
        return None

    # -- stepping --------------------------------------------------------------------------
    def _update_path(self) -> None:
        path = self._path
        if path is None:
            return
        t = self.time - self._path_start
        times = path.times
        if t >= times[-1]:
            for row, arm in enumerate(path.arms):
                self.set_target(arm, path.positions[row, -1])
                if self._path_rotations:
                    self._control[arm].rotation = self._path_rotations[row][-1]
            self._path = None
            return
        i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        dt = times[i + 1] - times[i]
        alpha = (t - times[i]) / dt
        for row, arm in enumerate(path.arms):
            a, b = path.positions[row, i], path.positions[row, i + 1]
            control = self._control[arm]
            control.position = a + alpha * (b - a)
            control.velocity = (b - a) / dt
            if self._path_rotations:
                rots = self._path_rotations[row]
                control.rotation = rots[i] if alpha < 0.5 else rots[i + 1]

    def _check_handover(self) -> None:
        """Once a gripper pulls the garment, the helper lets go of the points it still holds."""
        helpers = self.scene.helper
        if not any(self.data.eq_active[h] for h in helpers):
            return
        for arm, start in enumerate(self._grasped_at):
            if start is None or not self._grippers[arm].holding:
                continue
            point = self.data.xpos[self.scene.vertex_bodies[self.scene.grasp_points[arm]]]
            if np.linalg.norm(point - start) > HANDOVER_DISTANCE:
                for helper in helpers:
                    self.data.eq_active[helper] = 0
                return

    def step(self) -> RobotState:
        """Advance one control cycle; returns the state measured at its start.

        As on the robot: the state is read (positions, velocities and everything derived from
        them, consistent with each other), the controllers compute torques from it, and the
        physics integrates over one step with those torques.
        """
        data = self.data
        if self._subject_motion is not None:
            self._move_subject()
        mujoco.mj_step1(self.model, data)
        state = self.robot_state()
        if self.seq % _FALL_CHECK_EVERY == 0:
            if not self._fell_off:
                self._fell_off = not encircles(self.armscye(), self._centreline)
            self._check_handover()
        self._update_path()
        controls = self._control
        torques = None
        if all(control.kind == "cartesian" for control in controls):  # one pass for all arms
            torques = self._impedance_pair.torques(
                data,
                np.array([control.position for control in controls]),
                np.array([control.velocity for control in controls]),
                np.array([control.rotation for control in controls]),
                np.array([control.q_hold for control in controls]),
            )
        for k, handles in enumerate(self.scene.arms):
            control = controls[k]
            if control.kind == "joint":
                tau = self._joint_hold[k].torques(data, control.q_hold)
            elif torques is not None:
                tau = torques[k]
            else:
                tau = self._impedance[k].torques(
                    data, control.position, control.velocity, control.rotation, control.q_hold
                )
            data.ctrl[handles.torque_actuators] = tau
            data.ctrl[handles.finger_actuators] = self._grippers[k].target
        mujoco.mj_step2(self.model, data)
        self.seq += 1
        return state

    @property
    def subject(self) -> SubjectArm:
        """The subject's posture now (its rest posture unless it moves)."""
        return self._subject_now

    def _move_subject(self) -> None:
        """Place the two mocap segments at ``subject_motion(t)``: each segment's rest pose
        mapped rigidly onto its pose now (origin at the shoulder / the elbow, axes along the
        segment and the arm plane's normal)."""
        assert self._subject_motion is not None and self.scene.subject_mocap is not None
        arm = self._subject_motion(self.time)
        if arm == self._subject_now:
            return
        rest = _segments(self.scene.config.subject)
        for mocap, (origin, axes), (origin0, axes0) in zip(
            self.scene.subject_mocap, _segments(arm), rest, strict=True
        ):
            rotation = axes @ axes0.T
            self.data.mocap_pos[mocap] = origin - rotation @ origin0
            mujoco.mju_mat2Quat(self.data.mocap_quat[mocap], rotation.ravel())
        self._centreline = arm.centreline()
        self._subject_now = arm

    def healthy(self) -> bool:
        """False once the simulation has diverged: MuJoCo met a non-finite or huge state (and
        reset itself), or the state is not finite."""
        warnings = self.data.warning
        for kind in (
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQACC,
        ):
            if warnings[int(kind)].number > 0:
                return False
        return bool(np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel)))


def _segments(arm: SubjectArm) -> list[tuple[FloatArray, FloatArray]]:
    """(origin, axes as columns) of the upper-arm and forearm segments of a posture."""
    _, elbow, shoulder = arm.keypoints()
    normal = arm.arm_plane_normal
    out = []
    for origin, direction in ((shoulder, arm.upper_arm_direction), (elbow, arm.forearm_direction)):
        out.append((origin, np.column_stack([direction, normal, np.cross(direction, normal)])))
    return out


__all__ = ["GRASP_REACH", "TIMESTEP", "Twin", "TwinSnapshot"]
