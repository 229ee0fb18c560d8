"""The twin's arm controllers: the impedance of both arms in one pass is the per-arm impedance,
to the last bit, and the states the twin reports own their arrays."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dresscapture.sim.control import (
    CartesianImpedance,
    ImpedanceGains,
    ImpedancePair,
    stacked_solve,
)
from dresscapture.sim.scene import SceneConfig, build_scene
from dresscapture.sim.subject import SubjectArm
from dresscapture.sim.twin import Twin


@pytest.fixture(scope="module")
def scene():
    return build_scene(SceneConfig(subject=SubjectArm(psi=np.deg2rad(131.87))))


@pytest.mark.parametrize(
    "gains",
    [
        ImpedanceGains(),
        ImpedanceGains(force_limit=5.0, torque_limit=0.5),  # every wrench clipped
        ImpedanceGains(stiffness=300.0, damping=40.0, nullspace_stiffness=20.0),
    ],
)
def test_both_arms_in_one_pass_give_exactly_the_per_arm_torques(scene, gains):
    model = scene.model
    data = mujoco.MjData(model)
    per_arm = [CartesianImpedance(model, arm, gains) for arm in scene.arms]
    pair = ImpedancePair([CartesianImpedance(model, arm, gains) for arm in scene.arms])
    rng = np.random.default_rng(7)
    for _ in range(200):
        for arm in scene.arms:
            data.qpos[arm.qpos] = rng.uniform(-1.5, 1.5, 7)
            data.qvel[arm.dofs] = rng.normal(0.0, 0.5, 7)
        mujoco.mj_forward(model, data)
        positions = rng.normal(0.5, 0.3, (2, 3))
        velocities = rng.normal(0.0, 0.2, (2, 3))
        rotations = np.linalg.qr(rng.normal(size=(2, 3, 3)))[0]
        rotations[np.linalg.det(rotations) < 0, :, 2] *= -1  # proper rotations
        q_rests = rng.uniform(-1.0, 1.0, (2, 7))
        expected = np.array(
            [
                controller.torques(data, positions[k], velocities[k], rotations[k], q_rests[k])
                for k, controller in enumerate(per_arm)
            ]
        )
        got = pair.torques(data, positions, velocities, rotations, q_rests)
        assert np.array_equal(got, expected), np.abs(got - expected).max()


def test_the_stacked_solve_is_numpys_solve_to_the_last_bit():
    rng = np.random.default_rng(3)
    for scale in (1e-6, 1.0, 1e4):
        jac = scale * rng.normal(size=(2, 6, 7))
        gram = np.matmul(jac, jac.transpose(0, 2, 1)) + 1e-6
        rhs = rng.normal(size=(2, 6, 1))
        got = stacked_solve(gram, rhs)
        assert got.shape == (2, 6, 1)
        assert np.array_equal(got, np.linalg.solve(gram, rhs))


def test_the_reported_state_is_the_simulations_and_owns_its_arrays(scene):
    twin = Twin(scene)
    for _ in range(20):
        twin.step()
    state = twin.robot_state()
    data = twin.data
    for arm, handles in zip(state.arms, scene.arms, strict=True):
        assert np.array_equal(arm.q, data.qpos[handles.qpos])
        assert np.array_equal(arm.dq, data.qvel[handles.dofs])
        assert np.array_equal(arm.tau, data.actuator_force[handles.torque_actuators])
        np.testing.assert_array_equal(arm.ee_pose[:3, 3], data.site_xpos[handles.ee_site])
        assert np.array_equal(arm.ee_pose[3], [0.0, 0.0, 0.0, 1.0])
        assert arm.gripper_width == float(data.qpos[handles.finger_qpos].sum())
        assert arm.ee_pose.flags.c_contiguous and arm.q.shape == (7,)
    before = data.qpos.copy()
    for arm in state.arms:
        arm.q[:] = 99.0
        arm.ee_pose[:] = 99.0
    assert np.array_equal(data.qpos, before), "a state's arrays are not the simulation's"
    again = twin.robot_state()
    assert not np.any(again.arms[0].q == 99.0) and not np.any(again.arms[1].ee_pose == 99.0)
