"""The MuJoCo twin through the backend protocol."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dresscapture.errors import BackendError, NotConnectedError
from dresscapture.robots.base import Gripper, Mode, TimedPath
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.sim.scene import TIMESTEP


def _free(**kw) -> SimConfig:
    return SimConfig.posture(135.0, "tight", realtime=False, **kw)


def _advance(robot: SimBackend, seconds: float) -> list:
    """Drain states until ``seconds`` of robot time passed; all of them."""
    states = robot.drain(timeout=1.0)
    end = states[0].time + seconds
    while states[-1].time < end:
        states += robot.drain(timeout=1.0)
    return states


def test_identity_and_connection_guard():
    robot = SimBackend(_free())
    info = robot.info
    assert info.kind == "sim" and info.can_guide_by_targets
    assert info.control_rate_hz == pytest.approx(1 / TIMESTEP)
    assert info.library.startswith("mujoco ")
    assert [a.name for a in info.arms] == ["right", "left"]
    assert info.extra["garment"] == "tight" and info.extra["psi_deg"] == "135.00"
    with pytest.raises(NotConnectedError, match="connect"):
        robot.read_state()
    with robot:
        assert robot.connected and robot.mode is Mode.IDLE
        state = robot.read_state()
        assert len(state.arms) == 2 and state.arms[0].q.shape == (7,)
        assert state.arms[0].ee_pose.shape == (4, 4)
        assert state.arms[0].gripper_width == pytest.approx(0.08, abs=1e-3)
        _, elbow, shoulder = robot.subject_keypoints()
        assert np.linalg.norm(shoulder - elbow) == pytest.approx(0.30)
        assert robot.snapshot().qpos.shape == (robot.scene.model.nq,)
    assert not robot.connected
    robot.close()  # twice is fine
    with pytest.raises(NotConnectedError):
        robot.drain()


def test_every_cycle_is_drained_once_in_order():
    with SimBackend(_free()) as robot:
        states = _advance(robot, 0.5)
        seqs = np.array([s.seq for s in states])
        times = np.array([s.time for s in states])
        assert np.all(np.diff(seqs) == 1)
        np.testing.assert_allclose(np.diff(times), TIMESTEP, atol=1e-9)
        assert robot.read_state().seq >= seqs[-1]


def test_guiding_moves_the_arm_to_its_target_and_is_refused_otherwise():
    with SimBackend(_free()) as robot:
        start = robot.read_state().arms[0].ee_position
        with pytest.raises(BackendError, match="GUIDING"):
            robot.guide({0: start})
        robot.set_mode(Mode.GUIDING)
        target = start + np.array([0.0, 0.03, 0.04])
        robot.guide({0: target})
        states = _advance(robot, 1.5)
        assert np.linalg.norm(states[-1].arms[0].ee_position - target) < 0.003
        # The other arm, without a target, holds still.
        assert (
            np.linalg.norm(states[-1].arms[1].ee_position - states[0].arms[1].ee_position) < 0.002
        )
        with pytest.raises(BackendError, match="3 finite"):
            robot.guide({0: [0.0, np.nan, 1.0]})
        with pytest.raises(BackendError, match="no arm"):
            robot.guide({2: target})


def test_follow_tracks_a_path_and_stop_halts_within_a_cycle():
    with SimBackend(_free()) as robot:
        robot.set_mode(Mode.HOLD)
        here = robot.read_state().arms[0].ee_position
        times = np.linspace(0.0, 2.0, 41)
        line = here + np.outer(times / 2.0, [0.0, 0.0, 0.10])
        with pytest.raises(BackendError, match="starts"):
            robot.follow(
                TimedPath(times=times, positions=(line + np.array([0, 0, 0.1]))[None], arms=(0,))
            )
        robot.follow(TimedPath(times=times, positions=line[None], arms=(0,)))
        assert robot.mode is Mode.FOLLOW and not robot.motion_finished()
        states = _advance(robot, 1.0)
        t0 = states[0].time
        expected = here + np.outer(
            np.clip([(s.time - t0) / 2.0 for s in states], 0, 1), [0, 0, 0.1]
        )
        error = np.linalg.norm([s.arms[0].ee_position for s in states] - expected, axis=1)
        assert error.max() < 0.012  # the impedance lags by about v D / K
        robot.stop()
        assert robot.motion_finished() and robot.mode is Mode.HOLD
        stop_seq = robot.read_state().seq
        after = _advance(robot, 0.6)
        stopped_at = after[0].arms[0].ee_position
        assert after[0].seq <= stop_seq + 2
        # Halted: the path would have carried it 3 cm further; it stays within 5 mm of the stop.
        drift = np.linalg.norm([s.arms[0].ee_position - stopped_at for s in after], axis=1)
        assert drift.max() < 0.005


def test_a_finished_path_leaves_the_arms_holding_its_end():
    with SimBackend(_free()) as robot:
        robot.set_mode(Mode.HOLD)
        here = robot.read_state().arms[1].ee_position
        times = np.array([0.0, 0.6])
        end = here + np.array([0.05, 0.0, 0.0])
        robot.follow(TimedPath(times=times, positions=np.array([[here, end]]), arms=(1,)))
        states = _advance(robot, 1.2)
        assert robot.motion_finished() and robot.mode is Mode.HOLD
        assert np.linalg.norm(states[-1].arms[1].ee_position - end) < 0.003


def test_gripper_grasps_only_at_the_grasp_point_and_releases():
    with SimBackend(_free()) as robot:
        assert robot.gripper(0, Gripper.GRASP) is False  # nothing between the fingers
        assert robot.read_state().arms[0].gripper_width < 0.002
        assert robot.garment_state().held == (False, False)
        robot.gripper(0, Gripper.OPEN)
        robot.set_mode(Mode.GUIDING)
        point = robot.grasp_points()[0]
        robot.guide({0: point})
        # The force bound caps the approach at about F_max / D = 0.1 m/s.
        states = _advance(robot, 3.0)
        assert np.linalg.norm(states[-1].arms[0].ee_position - point) < 0.01
        assert robot.gripper(0, Gripper.GRASP) is True
        garment = robot.garment_state()
        assert garment.held == (True, False) and garment.armscye.shape == (24, 3)
        assert not garment.fell_off
        assert robot.read_state().arms[0].gripper_width == pytest.approx(0.004, abs=1e-3)
        assert robot.gripper(0, Gripper.OPEN) is True
        assert robot.garment_state().held == (False, False)


def test_realtime_pacing_does_not_run_ahead_of_the_clock():
    with SimBackend(SimConfig.posture(135.0, "loose", realtime=True)) as robot:
        start_wall, start_sim = time.perf_counter(), robot.read_state().time
        time.sleep(0.4)
        states = robot.drain(timeout=0.5)
        elapsed_sim = states[-1].time - start_sim
        assert elapsed_sim <= time.perf_counter() - start_wall + 0.01
        assert elapsed_sim > 0.05  # and it did run


def test_a_diverged_simulation_is_reported_by_drain(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log into the working directory
    with SimBackend(_free()) as robot:
        robot.drain()
        robot._twin.data.qvel[:] = np.inf  # a numerical blow-up
        with pytest.raises(BackendError, match=r"diverged|stopped"):
            for _ in range(50):
                robot.drain(timeout=0.2)


def test_free_running_is_the_same_every_run():
    def run() -> np.ndarray:
        with SimBackend(_free(seed=3)) as robot:
            robot.set_mode(Mode.GUIDING)
            start = robot.read_state().arms[1].ee_position
            states = robot.drain(timeout=1.0)
            while states[-1].time < 0.6:  # a driver reacting to each batch of states
                robot.guide({1: start + np.array([0.0, 0.0, 0.2 * states[-1].time])})
                states = robot.drain(timeout=0.01)
            assert robot.gripper(1, Gripper.GRASP) is False
            return np.concatenate([robot.read_state().arms[1].q, robot.snapshot().qpos])

    np.testing.assert_array_equal(run(), run())


def test_starting_grasped_holds_the_armscye_and_the_expert_can_pull_at_once():
    with SimBackend(_free(start_grasped=True)) as robot:
        assert robot.garment_state().held == (True, True)
        assert robot.gripper(0, Gripper.GRASP) is True  # already holding
        points = robot.grasp_points()
        state = robot.read_state()
        for arm in range(2):
            assert np.linalg.norm(state.arms[arm].ee_position - points[arm]) < 0.005
        robot.run_for(0.5)
        assert robot.garment_state().held == (True, True)
        assert not robot.garment_state().fell_off


def test_the_twin_guides_one_arm_while_the_other_holds_its_pose():
    with SimBackend(_free()) as robot:
        robot.set_mode(Mode.HOLD)
        robot.set_mode(Mode.GUIDING, arms=[1])
        assert robot.arm_modes == (Mode.HOLD, Mode.GUIDING) and robot.mode is Mode.MIXED
        start = robot.read_state()
        with pytest.raises(BackendError, match="arm 1 in GUIDING mode"):
            robot.guide({0: start.arms[0].ee_position})
        target = start.arms[1].ee_position + np.array([0.0, -0.03, 0.04])
        robot.guide({1: target})
        states = _advance(robot, 1.5)
        assert np.linalg.norm(states[-1].arms[1].ee_position - target) < 0.003
        held = np.linalg.norm(states[-1].arms[0].ee_position - start.arms[0].ee_position)
        assert held < 0.002
