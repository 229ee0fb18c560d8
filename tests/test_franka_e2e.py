"""The real-arm backend end to end: franky against simulated FR3 servers on loopback.

Everything here goes through the real bindings (franky-control, its bundled libfranka) and the
libfranka network protocol served by franky-sim. The servers use fixed ports per address, so
these tests share one module and run in one process.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from dresscapture.errors import BackendError
from dresscapture.geometry import closest_on_segments
from dresscapture.kinematics import ArmKinematics
from dresscapture.policy import BimanualPolicy
from dresscapture.replay import EndReason, Replay, SafetyLimits, Workspace, plan_replay
from dresscapture.replay.runner import robot_time_limit
from dresscapture.robots.base import Gripper, Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.scheduling import raise_scheduling, restore_scheduling, scheduling
from dresscapture.synthetic import seated_arm, synthetic_demonstrations
from tests.franka_servers import (
    HANG_GUARD,
    STALL_TIMEOUT,
    KillMidPath,
    SimProcess,
    base_pose,
    realtime_readers,
    robot_rate,
    steady_rate,
    stream_bounds,
    wait_robot_time,
    wall_timeout,
)

pytestmark = [pytest.mark.franky_sim, pytest.mark.timeout(HANG_GUARD)]

KIN = ArmKinematics.fr3()
#: How far (rad, Euclidean over the 7 joints) a replayed posture may be from the planned joint
#: polyline, and each joint from the plan's last posture once the replay completed.
JOINT_PATH_TOLERANCE = np.deg2rad(0.5)
JOINT_END_TOLERANCE = np.deg2rad(0.3)


def config(hosts, **shared) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i))
        for i, (name, host) in enumerate(zip(("left", "right"), hosts, strict=True))
    )
    shared.setdefault("stall_timeout", STALL_TIMEOUT)
    return FrankaConfig(arms=arms, realtime=False, **shared)


@pytest.fixture(scope="module")
def sim_pair():
    """Both simulated arms in one process (one scene, one clock), started once per module."""
    server = SimProcess(count=2)
    try:
        yield server
    finally:
        server.kill()


@pytest.fixture
def robot(sim_pair):
    sim_pair.ensure_running()
    with FrankaBackend(config(sim_pair.hosts)) as backend:
        yield backend


def dressing_like_path(state, n=200, length=0.28):
    """Both arms sweep an arc along world +x and back down, like a sleeve pulled up an arm.

    Returns positions (2, n, 3) and covariances (2, n, 3, 3) growing towards the middle, the
    shapes ``BimanualPolicy.generate`` returns.
    """
    s = np.linspace(0.0, 1.0, n)
    positions, covariances = [], []
    for arm in (0, 1):
        start = state.arms[arm].ee_position + np.array([0.01, 0.0, 0.0])
        lateral = 0.04 * np.sin(np.pi * s) * (1 if arm == 0 else -1)
        pts = start + np.stack([-length * s, lateral, 0.05 * np.sin(np.pi * s)], axis=-1)
        positions.append(pts)
        sigma = 0.004 + 0.01 * np.sin(np.pi * s)
        covariances.append(sigma[:, None, None] ** 2 * np.eye(3))
    return np.stack(positions), np.stack(covariances)


def test_connect_reads_both_arms_in_world_at_the_control_rate(robot):
    info = robot.info
    assert info.kind == "real" and info.control_rate_hz == 1000.0
    assert [a.name for a in info.arms] == ["left", "right"]
    assert "franky-control" in info.library and info.extra["arm1.host"] == robot.config.arms[1].host
    state = robot.read_state()
    for arm in (0, 1):
        s = state.arms[arm]
        # The robot's O_T_EE composed with the base pose agrees with our FR3 model.
        np.testing.assert_allclose(s.ee_pose, base_pose(arm) @ KIN.fk(s.q), atol=2e-3)
        assert 0.0 < s.gripper_width <= 0.08
    # One second of the robot clock, once the simulated robots run steadily after start-up.
    rate = steady_rate(robot)
    robot.drain(timeout=0.0)
    time.sleep(1.0 / rate)
    states = robot.drain(timeout=0.0)
    seq = np.array([s.seq for s in states])
    coverage, largest = stream_bounds(robot, 0.8, 10)
    share = len(seq) / (seq[-1] - seq[0] + 1)
    print(f"{share:.1%} of {seq[-1] - seq[0] + 1} cycles at {rate:.0%} of real time")
    assert np.all(np.diff(seq) >= 1)
    assert np.diff(seq).max() <= largest
    assert share >= coverage
    np.testing.assert_allclose(np.diff([s.time for s in states]), np.diff(seq) / 1000.0)


def test_zero_torque_guiding_streams_10_s_without_gaps(robot):
    robot.set_mode(Mode.GUIDING)
    assert robot.mode is Mode.GUIDING
    robot.drain(timeout=0.0)
    first = robot.read_state()
    # Keep what the check needs, not 10 000 state objects (as a recorder writes and drops them).
    seqs: list[int] = []
    last = first
    # Drained as a recorder's capture loop drains: every 20 ms, at the backend's consumer
    # priority (a consumer at normal priority that another process preempts while it holds the
    # interpreter lock holds the realtime state readers up).
    saved = scheduling()
    raise_scheduling(robot.consumer_priority)
    try:
        while not seqs or seqs[-1] - seqs[0] < 10_000:
            time.sleep(0.02)
            states = robot.drain(timeout=0.1)
            seqs += [s.seq for s in states]
            last = states[-1] if states else last
    finally:
        restore_scheduling(saved)
    seq = np.array(seqs)
    gaps = np.diff(seq)
    coverage, largest = stream_bounds(robot, 0.95, 10)
    share = len(seq) / (seq[-1] - seq[0] + 1)
    where = "realtime" if realtime_readers(robot) else "no realtime priority"
    assert gaps.min() >= 1 and gaps.max() <= largest, f"largest gap {gaps.max()} cycles ({where})"
    assert share >= coverage, f"{share:.1%} of the control cycles ({where})"
    # Gravity compensated: with no hand on it the arm does not sag.
    drift = [np.linalg.norm(last.arms[a].ee_position - first.arms[a].ee_position) for a in (0, 1)]
    assert max(drift) < 0.01
    robot.set_mode(Mode.HOLD)
    assert robot.mode is Mode.HOLD


def test_gripper_grasps_and_opens(robot):
    # Nothing between franky-sim's fingers: they close to about 0 mm, an empty grasp.
    assert robot.gripper(0, Gripper.GRASP) is False
    assert robot.gripper(1, Gripper.OPEN) is True
    time.sleep(0.2)
    state = robot.read_state()
    assert state.arms[0].gripper_width < 0.03
    assert state.arms[1].gripper_width > 0.07
    assert robot.gripper(0, Gripper.OPEN) is True


@pytest.fixture(scope="module")
def policy():
    """The bimanual policy trained on the synthetic demonstrations (small K sweep: fast)."""
    return BimanualPolicy.train(synthetic_demonstrations(seed=0), seed=0, k_range=range(1, 5))


def test_generated_path_replays_on_both_arms_under_the_speed_cap(robot, policy):
    wrist, elbow, shoulder = seated_arm(np.deg2rad(135.0))
    generated = policy.generate(wrist, elbow, shoulder, n=200)
    box = Workspace.around(np.stack([wrist, elbow, shoulder]), padding=0.35)
    limits = SafetyLimits(speed_cap=0.1, workspace=box)
    plan = plan_replay(
        generated.positions,
        robot.read_state(),
        robot.info.arms,
        limits,
        covariances=generated.position_covariances,
    )
    assert plan.preview.duration > 5.0 and plan.preview.limited_by == "speed cap"
    joints: list[np.ndarray] = []  # (2, 7) per state: what each robot's joints did

    def keep_joints(states) -> None:
        joints.extend(np.stack([arm.q for arm in s.arms]) for s in states)

    result = Replay(robot, plan, on_states=keep_joints).run(
        timeout=wall_timeout(robot, robot_time_limit(plan.path.duration))
    )
    assert result.reason is EndReason.COMPLETED, result.message
    # Each robot ran the joint path the plan checked (limits, joint speeds), not an IK of its
    # own: every measured posture lies near the planned joint polyline, and the arm rests on
    # the plan's last posture (judged once it had 0.5 s of robot time to settle: the replay
    # ends once the hands are within 5 mm of the end, and joint 7 does not move them).
    wait_robot_time(robot, 0.5)
    settled = robot.read_state()
    measured = np.stack(joints).swapaxes(0, 1)  # (2, K, 7)
    for arm in (0, 1):
        planned = plan.joints[arm]
        _, _, distance = closest_on_segments(
            measured[arm, ::5], planned[:-1], np.diff(planned, axis=0)
        )
        deviation = float(distance.min(axis=-1).max())
        end_error = float(np.abs(settled.arms[arm].q - planned[-1]).max())
        print(
            f"arm {arm + 1}: joints at most {np.rad2deg(deviation):.3f} deg from the planned "
            f"joint path, ending {np.rad2deg(end_error):.3f} deg from its last posture"
        )
        assert deviation < JOINT_PATH_TOLERANCE, np.rad2deg(deviation)
        assert end_error < JOINT_END_TOLERANCE, np.rad2deg(end_error)
    assert result.peak_speed.shape == (2,)
    assert np.all(result.peak_speed > 0.8 * limits.planning_speed), result.peak_speed
    assert np.all(result.peak_speed < limits.speed_cap), result.peak_speed
    # On time, but for what franky's generator lost and reported as lag (cycles this computer
    # missed: it never makes them up; see Watch._generator_times).
    lag = float(result.max_lag.max())
    assert result.times[-1] == pytest.approx(plan.path.duration + lag, rel=0.1), lag
    end = robot.read_state()
    for arm in (0, 1):
        assert np.linalg.norm(end.arms[arm].ee_position - generated.positions[arm, -1]) < 0.01
    assert np.all(result.max_deviation < limits.guard_margin)


def test_stop_during_replay_halts_both_arms_within_a_cycle(robot):
    state = robot.read_state()
    positions, covariances = dressing_like_path(state)
    plan = plan_replay(positions, state, robot.info.arms, SafetyLimits(), covariances=covariances)
    replay = Replay(robot, plan)
    results = []
    runner = threading.Thread(target=lambda: results.append(replay.run()))
    runner.start()
    wait_robot_time(robot, 1.5)  # 1.5 s into the path, on the robot clock
    replay.stop()
    runner.join(timeout=10)
    result = results[0]
    assert result.reason is EndReason.STOPPED
    assert robot.last_stop is not None
    spreads = [robot.last_stop.send_spread]
    # Both arms ramped down with franky's stop motion of the replay's joint motion (its
    # distance at the speed cap: test_franka_safety.py); the replay waited until both were at
    # rest.
    assert [arm.last_stop_motion for arm in robot._arms] == ["JointStopMotion"] * 2
    assert result.stop_latency is not None and result.stop_latency >= robot.last_stop.latency
    assert robot.mode is Mode.HOLD
    # Both arms were moving when stopped and are at rest right after.
    assert result.peak_speed.min() > 0.02
    wait_robot_time(robot, 0.2)
    robot.drain(timeout=0.0)
    wait_robot_time(robot, 0.3)
    after = robot.drain(timeout=0.0)
    for arm in (0, 1):
        moved = np.linalg.norm(after[-1].arms[arm].ee_position - after[0].arms[arm].ee_position)
        assert moved < 0.001
    travelled = np.linalg.norm(result.positions[:, -1] - plan.path.positions[:, -1], axis=-1)
    assert np.all(travelled > 0.05)  # stopped well before the end
    # More stops of running controllers: both commands leave within one control cycle.
    for _ in range(6):
        robot.set_mode(Mode.GUIDING)
        time.sleep(0.05)
        robot.stop()
        spreads.append(robot.last_stop.send_spread)
    # Typically a fraction of a cycle; a busy machine can delay a wake-up by a few cycles.
    assert np.median(spreads) < 0.001, spreads
    assert max(spreads) < 0.01, spreads


def test_killed_server_mid_replay_stops_the_other_arm_with_a_clear_error(sim_pair):
    sim_pair.kill()  # two single-arm processes instead, to kill one arm on its own
    servers = [SimProcess(count=1) for _ in range(2)]
    try:
        for server in servers:
            server.start()
        hosts = (servers[0].hosts[0], servers[1].hosts[0])
        with FrankaBackend(config(hosts)) as robot:
            state = robot.read_state()
            positions, covariances = dressing_like_path(state)
            # Two separate simulations drift apart in time; this test is about the kill, so the
            # cap sits well above the planned 0.1 m/s.
            limits = SafetyLimits(speed_cap=0.25, planning_fraction=0.4)
            plan = plan_replay(positions, state, robot.info.arms, limits, covariances=covariances)
            rate = robot_rate(robot)  # robot seconds per wall second, for the waits below
            kill = KillMidPath(servers[1], plan.path, at=0.8)
            timeout = wall_timeout(robot, robot_time_limit(plan.path.duration))
            result = Replay(robot, plan, on_states=kill).run(timeout=timeout)
            ended = time.monotonic()
            assert kill.killed_at is not None, (
                f"the replay ended before the server was killed: {result.reason} {result.message}"
            )
            assert result.reason is EndReason.ERROR
            assert "lost the connection to arm 'right'" in result.message
            assert "robot recover" in result.message
            # Detected once the arm was silent for the stall allowance, both arms stopped and the
            # replay ended within a second after that.
            assert ended - kill.killed_at < STALL_TIMEOUT + 1.0
            with pytest.raises(BackendError, match="lost the connection"):
                robot.drain(timeout=0.0)
            # The surviving arm was halted: once settled on its stop pose it no longer moves.
            left = robot._arms[0]
            assert not left.in_motion.is_set()
            time.sleep(0.5 / rate)  # the other arm's clock is unreadable now: the measured rate
            q = np.array(left.robot.state.q)
            time.sleep(0.3 / rate)
            assert np.abs(np.array(left.robot.state.q) - q).max() < 1e-3
            # Recovery reconnects once the server is back.
            servers[1].fixed = servers[1].hosts  # back on the same address
            servers[1].start()
            robot.recover()
            assert robot.read_state().arms[1].q.shape == (7,)
    finally:
        for server in servers:
            server.kill()
