"""franky's trajectory planner failing inside a motion, on the real bindings against simulated
FR3 servers that make it fail at a known moment
(:class:`tests.franka_planner_failure.PlannerFailureSim`).

libfranka ends such a motion as ``robot.stop()`` does: the robot stands where it is. A hold is
started again from there, a replay's joint motion goes on along the rest of its path from the
waypoint the arm was heading for; a planner that keeps failing is the arm's error.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from dresscapture.errors import BackendError
from dresscapture.replay import SafetyLimits, plan_replay
from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.robots.franka.arm import HOLD_RESTARTS, REPLAY_RESTARTS
from tests.franka_planner_failure import PlannerFailureSim
from tests.franka_servers import (
    HANG_GUARD,
    STALL_TIMEOUT,
    base_pose,
    wait_arms_at_rest,
    wait_still,
    wall_timeout,
)

pytestmark = [pytest.mark.franky_sim, pytest.mark.timeout(HANG_GUARD)]


def config(hosts) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i))
        for i, (name, host) in enumerate(zip(("left", "right"), hosts, strict=True))
    )
    return FrankaConfig(arms=arms, realtime=False, stall_timeout=STALL_TIMEOUT)


@pytest.fixture(scope="module")
def failing_pair():
    server = PlannerFailureSim(count=2)
    server.start()
    try:
        yield server
    finally:
        server.kill()


@pytest.fixture
def backend(failing_pair):
    failing_pair.fail_next_motions(0)
    with FrankaBackend(config(failing_pair.hosts)) as backend:
        yield backend
    failing_pair.fail_next_motions(0)


def wait_for_fault(backend, robot_seconds: float, limit: float) -> BackendError | None:
    """Drain states for ``robot_seconds`` of robot time, at most ``limit`` s of wall clock (a
    :func:`wall_timeout` measured before the motion began); the fault that ended it, if any."""
    deadline = time.monotonic() + limit
    try:
        until = backend.read_state().time + robot_seconds
        while time.monotonic() < deadline:
            states = backend.drain(timeout=0.05)
            if states and states[-1].time >= until:
                return None
    except BackendError as error:
        return error
    raise AssertionError(f"{robot_seconds} s of robot time did not pass in {limit:.1f} s")


def fault_arm_1_hold(failing_pair, backend) -> tuple[BackendError, float]:
    """From guiding, arm 1's hold and each of its restarts fail: arm 1's fault, and the wall
    clock allowed for it (:func:`wall_timeout`, measured before, while the robot still runs)."""
    backend.set_mode(Mode.GUIDING)
    wait_still(backend, 0)
    limit = wall_timeout(backend, 2.0)
    failing_pair.fail_next_motions(HOLD_RESTARTS + 1)  # arm 1's hold and each of its restarts
    backend.set_mode(Mode.HOLD, arms=(0,))
    error = wait_for_fault(backend, 2.0, limit)
    assert error is not None and "arm 'left'" in str(error)
    return error, limit


def assert_both_hold_again(backend) -> None:
    """After recovery both arms take a hold, which runs."""
    limit = wall_timeout(backend, 0.5)
    backend.set_mode(Mode.HOLD)
    assert wait_for_fault(backend, 0.5, limit) is None
    assert all(arm.in_motion.is_set() and arm.holding for arm in backend._arms)


def test_a_hold_the_planner_fails_on_starts_again_where_the_arm_stands(
    failing_pair, backend, caplog
):
    backend.set_mode(Mode.GUIDING)
    wait_still(backend, 0)
    wait_still(backend, 1)
    before = backend.read_state()
    limit = wall_timeout(backend, 1.0)
    failing_pair.fail_next_motions(2)
    with caplog.at_level(logging.WARNING, logger="dresscapture.robots.franka.arm"):
        backend.set_mode(Mode.HOLD)  # both holds: the first two Cartesian starts fail
        assert wait_for_fault(backend, 1.0, limit) is None
    assert failing_pair.failures_left() == 0
    arms = backend._arms
    assert sum(arm.hold_restarts for arm in arms) == 2
    assert all(arm.in_motion.is_set() and arm.holding for arm in arms)
    warned = [r.getMessage() for r in caplog.records if "planner failed on the hold" in r.message]
    assert len(warned) == 2 and all("error code -100" in text for text in warned)
    after = backend.read_state()
    moved = [
        float(np.linalg.norm(a.ee_position - b.ee_position))
        for a, b in zip(after.arms, before.arms, strict=True)
    ]
    print(f"held again after the planner failed: the arms moved {np.round(moved, 5)} m")
    assert max(moved) < 0.002
    # The arms take the next command as usual.
    backend.set_mode(Mode.GUIDING)
    assert [arm.last_stop_motion for arm in arms] == ["CartesianStopMotion"] * 2


def test_a_hold_the_planner_keeps_failing_on_is_a_fault_naming_the_arm(failing_pair, backend):
    backend.set_mode(Mode.GUIDING)
    wait_still(backend, 0)
    limit = wall_timeout(backend, 2.0)
    # Every start of both holds fails: each arm's hold and its restarts.
    failing_pair.fail_next_motions(2 * (HOLD_RESTARTS + 1))
    backend.set_mode(Mode.HOLD)
    error = wait_for_fault(backend, 2.0, limit)
    assert error is not None
    assert "Motion planner failed with error code -100" in str(error)
    assert "arm 'left'" in str(error) or "arm 'right'" in str(error)
    failed = [arm for arm in backend._arms if arm.name in str(error)]
    assert failed[0].hold_restarts == HOLD_RESTARTS
    with pytest.raises(BackendError, match="refuse new commands"):
        backend.set_mode(Mode.HOLD)
    assert backend.fault == str(error)  # what the app's Recover arms shows, until recovered
    failing_pair.fail_next_motions(0)
    backend.recover()
    assert backend.fault is None
    limit = wall_timeout(backend, 0.5)
    backend.set_mode(Mode.HOLD)
    assert wait_for_fault(backend, 0.5, limit) is None


def small_replay(backend):
    """Arm 1 from guiding to a planned 5 cm rise."""
    backend.set_mode(Mode.GUIDING)
    start = wait_still(backend, 0)
    state = backend.read_state()
    steps = np.linspace(0.0, 1.0, 60)[:, None]
    return start, plan_replay(
        (start + steps * np.array([0.0, 0.0, 0.05]))[None], state, backend.info.arms,
        SafetyLimits(), arms=(0,),
    )  # fmt: skip


def test_a_replay_the_planner_fails_in_goes_on_along_its_path(failing_pair, backend, caplog):
    start, plan = small_replay(backend)
    limit = wall_timeout(backend, plan.path.duration + 1.0)
    failing_pair.fail_next_motions(2)
    with caplog.at_level(logging.WARNING, logger="dresscapture.robots.franka.arm"):
        backend.follow(plan.path)  # the replay's joint motion, and its first restart, fail
        assert wait_for_fault(backend, plan.path.duration + 1.0, limit) is None
    assert failing_pair.failures_left() == 0
    assert backend._arms[0].replay_restarts == 2
    assert sum("failed inside the replay" in r.getMessage() for r in caplog.records) == 2
    assert backend.motion_finished() and backend.arm_modes[0] is Mode.HOLD
    end = wait_still(backend, 0)
    assert np.linalg.norm(end - plan.path.positions[0, -1]) < 0.002
    assert np.linalg.norm(end - start) > 0.04


def test_a_replay_the_planner_keeps_failing_in_ends_with_the_arms_error(failing_pair, backend):
    _, plan = small_replay(backend)
    limit = wall_timeout(backend, plan.path.duration)
    failing_pair.fail_next_motions(REPLAY_RESTARTS + 1)
    backend.follow(plan.path)
    error = wait_for_fault(backend, plan.path.duration, limit)
    assert error is not None and "arm 'left'" in str(error)
    assert "Motion planner failed with error code -100" in str(error)
    assert backend._arms[0].replay_restarts == REPLAY_RESTARTS
    assert failing_pair.failures_left() == 0
    assert backend.motion_finished()  # ended by the fault, which the replay then reports


def test_recovery_ends_a_motion_the_faults_halt_left_running(failing_pair, backend):
    """A hold restarted while the other arm's fault halts it.

    Arm 1's hold keeps failing and becomes the fault, whose halt stops arm 2. When arm 2's reader
    restarts arm 2's hold (its own planner failure) just as that halt's stop goes out, the halt
    fails and the restarted hold runs on under the recorded fault. A busy computer found it
    (arm 2's restart and the halt within a control cycle); here the restart comes at a known
    moment, after the halt. Recovery must end that hold ramped down, else recovering under it
    leaves the robot refusing the next mode's motion ("Attempted to start multiple motions").
    """
    first, other = backend._arms
    error, _ = fault_arm_1_hold(failing_pair, backend)
    assert first.hold_restarts == HOLD_RESTARTS and failing_pair.failures_left() == 0
    wait_arms_at_rest(backend)  # the fault's halt ended arm 2's guiding
    assert other.last_stop_motion == "TorqueStopMotion"
    other.start_hold()  # the restart that raced the halt, as FrankaArm._restart_hold starts it
    assert other.commanded and backend.fault == str(error)
    backend.recover()
    assert backend.fault is None
    assert not other.commanded and other.last_stop_motion == "CartesianStopMotion"
    assert_both_hold_again(backend)


def test_recovery_waits_for_the_faults_halt_to_end(failing_pair, backend, monkeypatch):
    """The fault is recorded, and the caller told, before its halt of the other arm has ended
    (the halt runs in the faulting arm's reader thread). Recovering while it still runs would
    let its stop motion end the next mode's motion. Here the fault's halt of arm 2 is held back
    until recovery has been asked for."""
    other = backend._arms[1]
    release, held = threading.Event(), threading.Event()
    order: list[str] = []
    real_halt, real_recover = other.halt, other.recover

    def held_halt():
        if not held.is_set():  # the fault's halt
            held.set()
            release.wait(HANG_GUARD)
            real_halt()
            order.append("the fault's halt ended")
        else:
            real_halt()

    def recover():
        order.append("arm 2 recovered")
        return real_recover()

    monkeypatch.setattr(other, "halt", held_halt)
    monkeypatch.setattr(other, "recover", recover)
    _, limit = fault_arm_1_hold(failing_pair, backend)
    assert held.wait(limit)
    recovering = threading.Thread(target=backend.recover)
    recovering.start()
    recovering.join(timeout=1.0)  # how long recovery is given to run ahead of the halt
    release.set()
    recovering.join(timeout=HANG_GUARD)
    assert order == ["the fault's halt ended", "arm 2 recovered"]
    assert backend.fault is None and other.last_stop_motion == "TorqueStopMotion"
    assert_both_hold_again(backend)
