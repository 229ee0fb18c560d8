"""The synthetic backend: the backend protocol at 1 kHz in real time, and the scripted dresser."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dresscapture.errors import BackendError, GeometryError, NotConnectedError
from dresscapture.robots.base import Gripper, Mode, TimedPath
from dresscapture.robots.synthetic import (
    GRIPPER_GRASPED,
    GRIPPER_OPEN,
    SyntheticBackend,
    SyntheticConfig,
)
from dresscapture.robots.synthetic_driver import PSI_RANGE, SyntheticDresser, synthetic_posture


def _drain_for(robot: SyntheticBackend, seconds: float) -> list:
    states = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        states += robot.drain(timeout=0.05)
    return states


def test_states_come_once_per_control_cycle_in_real_time():
    with SyntheticBackend() as robot:
        states = _drain_for(robot, 0.3)
        seq = np.array([s.seq for s in states])
        times = np.array([s.time for s in states])
    assert np.all(np.diff(seq) == 1), "every cycle exactly once"
    np.testing.assert_allclose(times, seq / 1000.0)
    assert 250 <= len(states) <= 350, "about 1000 cycles per second"
    arm = states[-1].arms[0]
    assert arm.q.shape == arm.dq.shape == arm.tau.shape == (7,)
    assert arm.ee_pose.shape == (4, 4)
    np.testing.assert_allclose(arm.ee_pose[:3, :3] @ arm.ee_pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_guiding_moves_toward_the_target_at_the_speed_cap_and_stops_there():
    config = SyntheticConfig(max_speed=0.5)
    with SyntheticBackend(config) as robot:
        start = robot.read_state().arms[0].ee_position.copy()
        target = start + np.array([0.05, 0.0, -0.05])
        robot.set_mode(Mode.GUIDING)
        robot.guide({0: target})
        states = _drain_for(robot, 0.35)
    positions = np.array([s.arms[0].ee_position for s in states])
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert steps.max() <= 0.5 / 1000 + 1e-12, "never faster than the cap"
    np.testing.assert_allclose(positions[-1], target, atol=1e-12)
    dq = np.array([s.arms[0].dq for s in states])
    assert np.abs(dq[-1]).max() == 0.0, "at rest once the target is reached"
    other = np.array([s.arms[1].ee_position for s in states])
    assert np.all(other == other[0]), "the other arm got no target and stays"


def test_commands_are_refused_in_the_wrong_mode_or_with_bad_input():
    robot = SyntheticBackend()
    with pytest.raises(NotConnectedError):
        robot.drain()
    with robot:
        with pytest.raises(BackendError, match="GUIDING"):
            robot.guide({0: [0.5, 0.0, 0.4]})
        robot.set_mode(Mode.GUIDING)
        with pytest.raises(BackendError, match="finite"):
            robot.guide({0: [np.nan, 0.0, 0.4]})
        with pytest.raises(BackendError, match="follow"):
            robot.set_mode(Mode.FOLLOW)
        far = np.zeros((1, 2, 3))
        with pytest.raises(BackendError, match="approach"):
            robot.follow(TimedPath(times=np.array([0.0, 1.0]), positions=far, arms=(0,)))
    assert not robot.connected


def test_follow_executes_a_timed_path_then_reports_finished():
    with SyntheticBackend() as robot:
        start = robot.read_state().arms[1].ee_position
        end = start + np.array([0.0, 0.03, 0.0])
        path = TimedPath(
            times=np.array([0.0, 0.2]), positions=np.stack([start, end])[None], arms=(1,)
        )
        robot.follow(path)
        assert robot.mode is Mode.FOLLOW and not robot.motion_finished()
        states = _drain_for(robot, 0.3)
        assert robot.motion_finished()
    np.testing.assert_allclose(states[-1].arms[1].ee_position, end, atol=1e-12)
    mid = [s for s in states if abs(s.time - states[0].time - 0.1) < 0.0005]
    assert mid and 0.0 < mid[0].arms[1].ee_position[1] - start[1] < 0.03


def test_stop_halts_both_arms_within_a_cycle_and_holds():
    with SyntheticBackend() as robot:
        robot.set_mode(Mode.GUIDING)
        here = robot.read_state()
        robot.guide({0: here.arms[0].ee_position + 0.2, 1: here.arms[1].ee_position - 0.2})
        _drain_for(robot, 0.05)
        robot.stop()
        stopped = robot.read_state()
        # The drain also returns the cycles that ran (still moving) between the last drain and
        # the stop: on a busy machine several. Only those from the stop on are judged.
        after = [s for s in _drain_for(robot, 0.05) if s.seq >= stopped.seq]
        assert robot.mode is Mode.HOLD
    assert after[-1].seq > stopped.seq + 10  # the arms were watched for a while after the stop
    for arm in range(2):
        moved = [
            np.linalg.norm(s.arms[arm].ee_position - stopped.arms[arm].ee_position) for s in after
        ]
        assert max(moved) <= 0.25 / 1000 + 1e-12, "at most the cycle in progress"


def test_gripper_closes_and_opens():
    with SyntheticBackend() as robot:
        assert robot.read_state().arms[0].gripper_width == GRIPPER_OPEN
        assert robot.gripper(0, Gripper.GRASP)
        states = _drain_for(robot, 0.8)
        assert states[-1].arms[0].gripper_width == pytest.approx(GRIPPER_GRASPED)
        assert states[-1].arms[1].gripper_width == GRIPPER_OPEN
        with pytest.raises(BackendError, match="no arm"):
            robot.gripper(2, Gripper.OPEN)


def test_a_late_reader_sees_gaps_in_seq_not_made_up_states():
    with SyntheticBackend(SyntheticConfig(buffer_cycles=20)) as robot:
        robot.drain()
        time.sleep(0.1)
        states = robot.drain()
    assert len(states) == 20, "only the buffer survives"
    assert np.all(np.diff([s.seq for s in states]) == 1)
    assert states[0].seq > 50, "the cycles before were lost, the clock kept running"


def test_a_simulated_robot_error_is_raised_once_by_drain():
    with SyntheticBackend(SyntheticConfig(fail_after=0.05)) as robot:
        robot.set_mode(Mode.GUIDING)
        with pytest.raises(BackendError, match="reflex"):
            _drain_for(robot, 0.5)
        assert robot.mode is Mode.IDLE
        robot.recover()
        assert _drain_for(robot, 0.02), "states flow again after the error"


def test_posture_elbow_angles_lie_in_the_papers_range():
    psis = [SyntheticDresser.for_seed(seed).frame.psi for seed in range(20)]
    assert PSI_RANGE[0] <= min(psis) and max(psis) <= PSI_RANGE[1]
    assert max(psis) - min(psis) > np.deg2rad(10), "seeds give different postures"
    np.testing.assert_array_equal(synthetic_posture(3)[0], synthetic_posture(3)[0])


def test_dresser_path_sweeps_phi_from_wrist_to_shoulder_on_both_sides_of_the_arm():
    dresser = SyntheticDresser.for_seed(1)
    rtp = dresser.frame.to_spherical(dresser.path(np.linspace(0, 1, 50)).reshape(-1, 3))
    rtp = rtp.reshape(50, 2, 3)
    for arm in range(2):
        phi = rtp[:, arm, 2]
        assert phi[0] == pytest.approx(np.pi / 2) and phi[-1] == pytest.approx(-np.pi / 2)
        assert np.all(np.diff(phi) < 0)
    assert np.all(rtp[:, 0, 1] < np.pi / 2) != np.all(rtp[:, 1, 1] < np.pi / 2), "opposite sides"
    with pytest.raises(GeometryError):
        SyntheticDresser([0, 0, 0], [0.3, 0, 0], [0.6, 0, 0])


def test_dresser_touches_each_keypoint_then_dresses_and_finishes():
    dresser = SyntheticDresser.for_seed(2, demo_duration=0.5)
    touched: dict[str, np.ndarray] = {}
    demonstrating = []
    with SyntheticBackend(SyntheticConfig(max_speed=2.0)) as robot:
        robot.set_mode(Mode.GUIDING)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            states = robot.drain(timeout=0.05)
            if not states:
                continue
            targets = dresser.step(states[-1])
            touching = dresser.touching()
            if touching is not None:
                touched.setdefault(touching[0], states[-1].arms[touching[1]].ee_position)
            demonstrating.append(dresser.demonstrating())
            if targets is None:
                break
            robot.guide(targets)
    assert targets is None, "the dresser finished"
    frame = dresser.frame
    for name, point in (
        ("wrist", frame.wrist),
        ("elbow", frame.elbow),
        ("shoulder", frame.shoulder),
    ):
        np.testing.assert_allclose(touched[name], point, atol=1e-3)
    assert any(demonstrating) and not demonstrating[0]


def test_one_arm_is_guided_while_the_other_holds_its_pose():
    with SyntheticBackend() as robot:
        robot.set_mode(Mode.HOLD)
        robot.set_mode(Mode.GUIDING, arms=[0])
        assert robot.arm_modes == (Mode.GUIDING, Mode.HOLD) and robot.mode is Mode.MIXED
        here = robot.read_state()
        with pytest.raises(BackendError, match="arm 2 in GUIDING mode"):
            robot.guide({1: here.arms[1].ee_position + 0.05})
        robot.guide({0: here.arms[0].ee_position + np.array([0.05, 0.0, 0.0])})
        states = _drain_for(robot, 0.5)
        moved = [
            np.linalg.norm(states[-1].arms[a].ee_position - here.arms[a].ee_position)
            for a in (0, 1)
        ]
        assert moved[0] > 0.04 and moved[1] == 0.0
        robot.set_mode(Mode.GUIDING, arms=(1,))  # now both guide
        assert robot.mode is Mode.GUIDING
        for arms in ([], [0, 0], [2]):
            with pytest.raises(BackendError, match="distinct arm indices"):
                robot.set_mode(Mode.HOLD, arms=arms)
        for mode in (Mode.FOLLOW, Mode.MIXED):
            with pytest.raises(BackendError, match="cannot be set"):
                robot.set_mode(mode)
