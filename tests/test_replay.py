"""Replay planning and watching: the shared time law, the pre-motion checks, the guard.

Execution on a backend through the real bindings is tested in ``tests/test_franka_e2e.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.errors import SafetyError
from dresscapture.kinematics import ArmKinematics
from dresscapture.replay import (
    HARD_MAX_SPEED,
    EndReason,
    SafetyLimits,
    Workspace,
    plan_replay,
    timing,
)
from dresscapture.replay.watch import Watch
from dresscapture.robots.base import ArmInfo, ArmState, RobotState

KIN = ArmKinematics.fr3()
#: A comfortable working posture of each arm (elbow bent, hand pointing down).
Q_START = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
#: The two arms face each other 0.9 m apart along world y.
BASES = (
    np.array([[1, 0, 0, 0], [0, 1, 0, -0.45], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
    np.array([[-1, 0, 0, 0], [0, -1, 0, 0.45], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
)
INFOS = tuple(ArmInfo(name=f"arm{i}", base_pose=b) for i, b in enumerate(BASES))


def arm_state(arm: int, q: np.ndarray) -> ArmState:
    return ArmState(
        q=q, dq=np.zeros(7), tau=np.zeros(7), ee_pose=BASES[arm] @ KIN.fk(q), gripper_width=0.04
    )


def robot_state(q0=Q_START, q1=Q_START, seq=0, time=0.0) -> RobotState:
    return RobotState(seq=seq, time=time, arms=(arm_state(0, q0), arm_state(1, q1)))


def arc_path(state: RobotState, n: int = 200, radius: float = 0.12) -> np.ndarray:
    """A half circle sideways and up in each arm's base frame, starting 2 cm from the arm.

    Shape (2, n, 3), world frame.
    """
    phi = np.linspace(0.0, np.pi, n)
    out = []
    for arm in (0, 1):
        rot = BASES[arm][:3, :3]
        side, up = rot[:, 1], rot[:, 2]
        start = state.arms[arm].ee_position + 0.02 * side
        centre = start + radius * side
        out.append(
            centre - radius * np.cos(phi)[:, None] * side + 0.5 * radius * np.sin(phi)[:, None] * up
        )
    return np.stack(out)


def test_timing_shares_one_time_base_under_the_speed_limit():
    rng = np.random.default_rng(3)
    # Arm 1 takes steps twice as long as arm 0's: it sets the pace, arm 0 follows its samples.
    steps0 = rng.uniform(0.001, 0.004, size=(150, 3))
    paths = np.stack([np.cumsum(steps0, axis=0), np.cumsum(2 * steps0, axis=0)])
    sigma = timing.progress(paths)
    times = timing.parametrise(sigma, velocity=0.08, acceleration=0.25, jerk=1.0)
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    speed = timing.speeds(times, paths)
    assert speed.max() <= 0.08 * (1 + 1e-3)
    assert speed[1].max() > 0.95 * 0.08  # the leading arm reaches the cap ...
    np.testing.assert_allclose(speed[0], speed[1] / 2, rtol=1e-9)  # ... the other keeps pace
    # Rest to rest with bounded, continuous acceleration.
    assert speed[:, 0].max() < 0.3 * 0.08 and speed[:, -1].max() < 0.3 * 0.08
    mid = 0.5 * (times[1:] + times[:-1])
    accel = np.diff(speed[1]) / np.diff(mid)
    assert np.abs(accel).max() <= 0.25 * 1.1


def test_timing_rejects_non_increasing_progress():
    with pytest.raises(SafetyError, match="increase strictly"):
        timing.parametrise(np.array([0.0, 0.1, 0.1]), velocity=0.1, acceleration=1, jerk=1)


def test_limits_refuse_speeds_above_the_hard_maximum():
    assert SafetyLimits().speed_cap == 0.1
    SafetyLimits(speed_cap=HARD_MAX_SPEED)
    with pytest.raises(SafetyError, match="hard maximum"):
        SafetyLimits(speed_cap=0.3)
    with pytest.raises(SafetyError, match="positive"):
        SafetyLimits(speed_cap=float("nan"))
    with pytest.raises(SafetyError, match="below the upper"):
        Workspace(lower=np.zeros(3), upper=np.array([1.0, 0.0, 1.0]))


def test_plan_is_timed_checked_and_reaches_every_sample():
    state = robot_state()
    path = arc_path(state)
    limits = SafetyLimits(speed_cap=0.1, workspace=Workspace.around(path.reshape(-1, 3), 0.1))
    plan = plan_replay(path, state, INFOS, limits, kinematics=KIN)
    timed = plan.path
    # The approach starts where the arms are and ends at the generated path's first sample.
    np.testing.assert_allclose(timed.positions[:, 0], [state.arms[a].ee_position for a in (0, 1)])
    np.testing.assert_allclose(timed.positions[:, plan.path_start], path[:, 0], atol=1e-12)
    np.testing.assert_allclose(timed.positions[:, -1], path[:, -1])
    peak = timing.speeds(timed.times, timed.positions).max()
    assert peak <= limits.planning_speed * (1 + 1e-3)
    preview = plan.preview
    assert preview.duration == pytest.approx(timed.duration)
    assert preview.limited_by == "speed cap"
    assert all(0 < a.peak_speed <= limits.planning_speed * 1.001 for a in preview.arms)
    assert all(a.joint_clearance >= limits.joint_margin for a in preview.arms)
    assert all(
        a.workspace_clearance is not None and a.workspace_clearance > 0 for a in preview.arms
    )
    assert any("planned duration" in line for line in preview.lines())
    # Every IK solution puts the end effector on its sample, orientation kept, inside the limits.
    for row, arm in enumerate(timed.arms):
        base_inv = np.linalg.inv(BASES[arm])
        start_rot = (base_inv @ state.arms[arm].ee_pose)[:3, :3]
        for k in range(0, timed.times.size, 17):
            pose = KIN.fk(plan.joints[row, k])
            target = (base_inv @ np.append(timed.positions[row, k], 1))[:3]
            assert np.linalg.norm(pose[:3, 3] - target) < 2e-5
            np.testing.assert_allclose(pose[:3, :3], start_rot, atol=1e-3)
            assert KIN.within_limits(plan.joints[row, k], margin=limits.joint_margin)


def test_single_arm_plan_moves_only_arm_0():
    state = robot_state()
    plan = plan_replay(arc_path(state)[:1], state, INFOS, SafetyLimits(), arms=(0,), kinematics=KIN)
    assert plan.path.arms == (0,) and plan.joints.shape[0] == 1


def test_plan_refuses_unreachable_outside_and_near_limit_paths():
    state = robot_state()
    path = arc_path(state)
    far = path.copy()
    far[0, 100] += np.array([0.0, 0.0, 1.5])  # 1.5 m above the arc: out of reach
    with pytest.raises(SafetyError, match="cannot reach planned sample"):
        plan_replay(far, state, INFOS, SafetyLimits(), kinematics=KIN)
    box = Workspace.around(path.reshape(-1, 3), 0.1)
    tight = Workspace(lower=box.lower, upper=box.upper - np.array([0.0, 0.0, 0.15]))
    with pytest.raises(SafetyError, match="outside the workspace box"):
        plan_replay(path, state, INFOS, SafetyLimits(workspace=tight), kinematics=KIN)
    near = Q_START.copy()
    near[3] = KIN.upper[3] - 0.06  # joint 4 six centimetres-of-radian from its limit
    with pytest.raises(SafetyError, match="joint 4's limit"):
        plan_replay(
            arc_path(robot_state(near, near)),
            robot_state(near, near),
            INFOS,
            SafetyLimits(joint_margin=0.1),
            kinematics=KIN,
        )
    bad = path.copy()
    bad[1, 3, 2] = np.nan
    with pytest.raises(SafetyError, match="NaN"):
        plan_replay(bad, state, INFOS, SafetyLimits(), kinematics=KIN)


def test_joint_velocity_limit_slows_the_plan():
    state = robot_state()
    path = arc_path(state)
    fast = plan_replay(path, state, INFOS, SafetyLimits(speed_cap=0.25), kinematics=KIN)
    strict = SafetyLimits(speed_cap=0.25, joint_velocity_fraction=0.02)
    slow = plan_replay(path, state, INFOS, strict, kinematics=KIN)
    assert slow.preview.limited_by.startswith("joint")
    assert slow.preview.duration > fast.preview.duration
    assert max(a.peak_joint_velocity_fraction for a in slow.preview.arms) <= 0.02 * 1.01


def _states_along(plan, offsets, speed_scale=1.0, delay=0.0):
    """States that follow the plan in time, drifting by ``offsets`` (A, 3) from half-way on.

    The drift ramps in over 2 s, slowly enough not to trip the speed check.
    """
    out = []
    times = plan.path.times
    for i, t in enumerate(np.arange(0.0, times[-1] * speed_scale, 0.001)):
        arms = []
        for arm in (0, 1):
            pos = np.array(
                [
                    np.interp(t / speed_scale - delay, times, plan.path.positions[arm, :, d])
                    for d in range(3)
                ]
            )
            ramp = np.clip((t - times[-1] * speed_scale / 2) / 2.0, 0.0, 1.0)
            pos = pos + ramp * offsets[arm]
            pose = np.eye(4)
            pose[:3, 3] = pos
            arms.append(ArmState(np.zeros(7), np.zeros(7), np.zeros(7), pose, 0.04))
        out.append(RobotState(seq=i, time=t, arms=tuple(arms)))
    return out


def _first_verdict(watch, states):
    for state in states:
        verdict = watch.check(state)
        if verdict is not None:
            return verdict
    return None


def test_guard_stops_outside_the_band_and_tolerates_inside():
    state = robot_state()
    path = arc_path(state, n=60)
    limits = SafetyLimits(guard_sigmas=2.0, guard_margin=0.02)
    offset = np.array([[0.05, 0.0, 0.0], [0.0, 0.0, 0.0]])  # arm 0 pushed 5 cm off its plane
    narrow = plan_replay(path, state, INFOS, limits, kinematics=KIN)
    watch = Watch(narrow)
    verdict = _first_verdict(watch, _states_along(narrow, offset))
    assert verdict is not None and verdict[0] is EndReason.GUARD and "arm 1" in verdict[1]
    # With a 2 cm standard deviation along the push it stays within 2 sigma + 2 cm.
    cov = np.zeros((2, 60, 3, 3))
    cov[:, :, 0, 0] = 0.02**2
    wide = plan_replay(path, state, INFOS, limits, covariances=cov, kinematics=KIN)
    watch = Watch(wide)
    assert _first_verdict(watch, _states_along(wide, offset)) is None
    assert watch.max_deviation[0] == pytest.approx(0.05, abs=1e-6)
    # The windowed speed measures the plan's peak on arm 1 and plan + drift on arm 0.
    assert watch.peak_speed[1] == pytest.approx(limits.planning_speed, rel=0.02)
    assert watch.peak_speed[0] <= np.hypot(limits.planning_speed, 0.05 / 2.0) * 1.01


def test_watch_stops_on_overspeed_and_workspace_exit():
    state = robot_state()
    path = arc_path(state, n=60)
    plan = plan_replay(path, state, INFOS, SafetyLimits(speed_cap=0.05), kinematics=KIN)
    # Played back twice as fast as planned: 0.08 m/s measured against a 0.05 m/s cap.
    verdict = _first_verdict(Watch(plan), _states_along(plan, np.zeros((2, 3)), speed_scale=0.5))
    assert verdict is not None and verdict[0] is EndReason.SPEED
    box = Workspace.around(path.reshape(-1, 3), 0.03)
    out = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.06]])
    # A loose guard and a high cap, so only the box can end it.
    limits_guardless = SafetyLimits(
        workspace=box, guard_margin=1.0, speed_cap=0.25, planning_fraction=0.32
    )
    boxed = plan_replay(path, state, INFOS, limits_guardless, kinematics=KIN)
    verdict = _first_verdict(Watch(boxed), _states_along(boxed, out))
    assert verdict is not None and verdict[0] is EndReason.WORKSPACE and "arm 2" in verdict[1]


def test_guard_tolerates_lagging_behind_the_schedule_on_the_path():
    state = robot_state()
    plan = plan_replay(arc_path(state, n=60), state, INFOS, SafetyLimits(), kinematics=KIN)
    # 0.3 s behind schedule (~2 cm at this speed) but on the path: not a guard stop.
    watch = Watch(plan)
    assert _first_verdict(watch, _states_along(plan, np.zeros((2, 3)), delay=0.3)) is None
    assert watch.max_deviation.max() < 0.002


def _generated_states(plan, lost, *, tracking=0.02, frozen_from=None):
    """States of arms driven by a trajectory generator that loses time as franky's does after
    cycles a busy computer missed, and never makes it up: after each whole second of the robot
    clock it slows to a crawl for a quarter of a second and falls ``lost`` s further behind the
    schedule. Each state carries the commanded
    position (on the path, where the generator is); the measured one trails it by ``tracking``
    s of path time. From ``frozen_from`` s on, arm 0's measured position stays where it is (the
    arm is blocked) while its generator carries on."""
    times, positions = plan.path.times, plan.path.positions

    def at(arm, when):
        return np.array([np.interp(when, times, positions[arm, :, d]) for d in range(3)])

    out, held = [], None
    for i, t in enumerate(np.arange(0.0, times[-1] + 3.0, 0.001)):
        crawl = min(t - np.floor(t), 0.25) / 0.25
        generator = t - lost * (np.floor(t) + crawl)
        arms = []
        for arm in (0, 1):
            pose = np.eye(4)
            pose[:3, 3] = at(arm, max(generator - tracking, 0.0))
            if arm == 0 and frozen_from is not None and t >= frozen_from:
                held = pose[:3, 3].copy() if held is None else held
                pose[:3, 3] = held
            commanded = at(arm, generator)
            arms.append(
                ArmState(np.zeros(7), np.zeros(7), np.zeros(7), pose, 0.04, None, commanded)
            )
        out.append(RobotState(seq=i, time=t, arms=tuple(arms)))
    return out


def _without_commanded(states):
    return [
        RobotState(
            seq=s.seq,
            time=s.time,
            arms=tuple(ArmState(a.q, a.dq, a.tau, a.ee_pose, a.gripper_width) for a in s.arms),
        )
        for s in states
    ]


def _judge_in_batches(watch, states, size=37):
    for k in range(0, len(states), size):
        verdict = watch.check_many(states[k : k + size])
        if verdict is not None:
            return verdict, states[k].time
    return None, None


def test_guard_judges_an_arm_where_its_generator_is_however_far_it_trails_the_schedule():
    """The real arms: franky's generator loses time it never makes up (here 0.2 s a second),
    so the arms trail their schedule by more than the lag window while on their path. Judged
    where the commanded position is, that is no guard stop, and the lag is reported; judged on
    the schedule (no commanded position), the same states would be."""
    state = robot_state()
    plan = plan_replay(arc_path(state, n=60), state, INFOS, SafetyLimits(), kinematics=KIN)
    assert plan.path.duration > 4.0
    states = _generated_states(plan, lost=0.2)
    watch = Watch(plan)
    assert _judge_in_batches(watch, states) == (None, None)
    assert watch.max_deviation.max() < 0.004
    end = plan.path.duration  # the lag is largest when the schedule ends
    expected = 0.2 * (np.floor(end) + min(end - np.floor(end), 0.25) / 0.25)
    np.testing.assert_allclose(watch.max_lag, expected, atol=0.01)
    assert watch.max_lag.min() > 0.5  # beyond the lag window
    verdict, _ = _judge_in_batches(Watch(plan), _without_commanded(states))
    assert verdict is not None and verdict[0] is EndReason.GUARD


def test_guard_stops_a_blocked_arm_whose_generator_carries_on():
    """An arm held still (something blocks it) while its generator moves on leaves the path
    near its commanded position: a guard stop within the lag window and the margin's travel."""
    state = robot_state()
    limits = SafetyLimits()
    plan = plan_replay(arc_path(state, n=60), state, INFOS, limits, kinematics=KIN)
    states = _generated_states(plan, lost=0.2, frozen_from=2.0)
    verdict, when = _judge_in_batches(Watch(plan), states)
    assert verdict is not None and verdict[0] is EndReason.GUARD and "arm 1" in verdict[1]
    travel = (0.5 + limits.guard_margin / limits.planning_speed) * 1.5  # lag window + margin
    assert 2.0 < when < 2.0 + travel


def test_a_batch_is_judged_as_its_states_one_by_one():
    """check_many (the replay loop's batches) equals check on each state: verdict, peak speed,
    deviation and what was taken as executed, including a gap of repeated states."""
    state = robot_state()
    path = arc_path(state, n=60)
    limits = SafetyLimits(guard_sigmas=2.0, guard_margin=0.02)
    plan = plan_replay(path, state, INFOS, limits, kinematics=KIN)
    states = _states_along(plan, np.array([[0.05, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    # Arm 1's reader misses 30 cycles: the backend repeats its last state.
    for i in range(1000, 1030):
        arms = (states[i].arms[0], states[999].arms[1])
        states[i] = RobotState(seq=states[i].seq, time=states[i].time, arms=arms)
    one, many = Watch(plan), Watch(plan)
    single = _first_verdict(one, states)
    batched = None
    for k in range(0, len(states), 37):
        batched = many.check_many(states[k : k + 37])
        if batched is not None:
            break
    assert single is not None and single[0] is EndReason.GUARD
    assert batched == single
    assert many.times == one.times and many.seq == one.seq
    np.testing.assert_allclose(many.positions, one.positions, rtol=0, atol=0)
    np.testing.assert_allclose(many.peak_speed, one.peak_speed, rtol=1e-12)
    np.testing.assert_allclose(many.max_deviation, one.max_deviation, rtol=1e-12)


def test_an_arms_speed_is_taken_on_its_own_clock_through_a_pairing_offset_jump():
    """The real pair's arm 2 is paired to arm 1's clock by an estimated offset; when a busy
    machine shifts that estimate by tens of cycles, arm 2's samples bunch up on arm 1's clock. On
    arm 2's own clock (ArmState.clock) its speed stays the plan's; on arm 1's it would spike."""
    state = robot_state()
    plan = plan_replay(arc_path(state, n=60), state, INFOS, SafetyLimits(), kinematics=KIN)
    states = _states_along(plan, np.zeros((2, 3)))
    cap = plan.limits.speed_cap
    # A jump that bunches a 50-cycle speed window's samples to 1.2 times the cap on arm 1's clock.
    jump = int(np.ceil(50 * (1.2 * cap / plan.limits.planning_speed - 1.0)))
    own, shared = [], []
    for i, s in enumerate(states):
        j = i if i < 1500 else min(i + jump, len(states) - 1)  # the offset estimate jumps
        other = states[j].arms[1]
        clocked = ArmState(other.q, other.dq, other.tau, other.ee_pose, 0.04, clock=j / 1000.0)
        own.append(RobotState(seq=s.seq, time=s.time, arms=(s.arms[0], clocked)))
        shared.append(RobotState(seq=s.seq, time=s.time, arms=(s.arms[0], other)))
    watch = Watch(plan)
    assert watch.check_many(own) is None
    assert watch.peak_speed[1] == pytest.approx(plan.limits.planning_speed, rel=0.02)
    assert watch.peak_speed[1] < cap
    verdict = Watch(plan).check_many(shared)  # the same pairs judged on arm 1's clock
    assert verdict is not None and verdict[0] is EndReason.SPEED and "arm 2" in verdict[1]


def _synthetic_plan(backend):
    """A 5 cm rise of both arms of ``backend`` from where they stand, planned."""
    from dresscapture.replay import plan_replay

    state = backend.read_state()
    start = np.array([arm.ee_position for arm in state.arms])
    steps = np.linspace(0.0, 1.0, 40)[None, :, None]
    path = start[:, None] + steps * np.array([0.0, 0.0, 0.05])
    return plan_replay(path, state, backend.info.arms, SafetyLimits())


def _still_after(backend, seconds=0.3):
    """How far each arm moved over ``seconds`` after the replay returned, m."""
    import time

    before = np.array([arm.ee_position for arm in backend.read_state().arms])
    time.sleep(seconds)
    after = np.array([arm.ee_position for arm in backend.read_state().arms])
    return np.linalg.norm(after - before, axis=1)


def test_a_stop_before_the_replay_starts_means_the_arms_never_move():
    from dresscapture.replay import EndReason, Replay
    from dresscapture.robots.base import Mode
    from dresscapture.robots.synthetic import SyntheticBackend

    with SyntheticBackend() as backend:
        backend.set_mode(Mode.HOLD)
        replay = Replay(backend, _synthetic_plan(backend))
        replay.stop()  # the operator's STOP, just after the plan was handed over
        result = replay.run(timeout=10.0)
        assert result.reason is EndReason.STOPPED
        assert backend.mode is not Mode.FOLLOW
        assert np.all(_still_after(backend) == 0.0)


def test_a_stop_while_the_motions_start_halts_them_once_they_run():
    import threading

    from dresscapture.replay import EndReason, Replay
    from dresscapture.robots.base import Mode
    from dresscapture.robots.synthetic import SyntheticBackend

    class SlowStart(SyntheticBackend):
        """Starting the motions takes a while, and the STOP comes meanwhile."""

        replay: Replay | None = None
        stopper: threading.Thread | None = None

        def follow(self, path):
            assert self.replay is not None
            self.stopper = threading.Thread(target=self.replay.stop)
            self.stopper.start()
            self.stopper.join(timeout=0.2)  # the stop waits for the motions to start
            super().follow(path)

    with SlowStart() as backend:
        backend.set_mode(Mode.HOLD)
        backend.replay = replay = Replay(backend, _synthetic_plan(backend))
        result = replay.run(timeout=10.0)
        backend.stopper.join(timeout=5.0)
        assert result.reason is EndReason.STOPPED
        assert backend.mode is Mode.HOLD
        assert np.all(_still_after(backend) == 0.0)


def test_a_stop_that_ends_the_motion_is_a_stop_not_a_completed_path():
    """The STOP lands between the loop's last look at the stop and its question whether the
    motion finished: the motion finished because it was stopped."""
    import threading

    from dresscapture.replay import EndReason, Replay
    from dresscapture.robots.base import Mode
    from dresscapture.robots.synthetic import SyntheticBackend

    class StopLandsThere(SyntheticBackend):
        replay: Replay | None = None

        def motion_finished(self):
            if self.replay is not None:
                replay, self.replay = self.replay, None
                stopper = threading.Thread(target=replay.stop)
                stopper.start()
                stopper.join()
            return super().motion_finished()

    with StopLandsThere() as backend:
        backend.set_mode(Mode.HOLD)
        replay = Replay(backend, _synthetic_plan(backend))
        backend.replay = replay
        result = replay.run(timeout=10.0)
        assert result.reason is EndReason.STOPPED
        assert backend.mode is Mode.HOLD
