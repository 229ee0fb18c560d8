"""The real-arm backend with the session store: kinesthetic recording, keypoints, replays.

Through the real bindings against simulated FR3 servers (franky-sim), into real MCAP files
read back with the session reader.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest

from dresscapture.capture import Recorder, raise_process_priority
from dresscapture.errors import BackendError
from dresscapture.replay import EndReason, Replay, SafetyLimits, plan_replay
from dresscapture.replay.recording import ReplayRecording
from dresscapture.replay.runner import robot_time_limit
from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason as SessionEnd
from dresscapture.session.records import EventKind, Garment, TrialInfo
from dresscapture.session.store import SessionStore
from tests.franka_servers import (
    HANG_GUARD,
    STALL_TIMEOUT,
    KillMidPath,
    SimProcess,
    base_pose,
    move_arm,
    realtime_readers,
    stream_bounds,
    wait_robot_time,
    wall_timeout,
)

pytestmark = [pytest.mark.franky_sim, pytest.mark.timeout(HANG_GUARD)]

TRIAL = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.30), operator="test")
#: A bent arm (world, m) that arm 0 of the simulated pair reaches.
PERSON = {"wrist": [0.33, 0.1, 0.80], "elbow": [0.45, 0.1, 0.86], "shoulder": [0.57, 0.1, 0.80]}
TOOL = np.array([0.0, 0.0, 0.02])  # a 2 cm pointer along the hand's axis


def config(hosts) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i))
        for i, (name, host) in enumerate(zip(("left", "right"), hosts, strict=True))
    )
    return FrankaConfig(arms=arms, realtime=False, stall_timeout=STALL_TIMEOUT)


@pytest.fixture(autouse=True)
def recording_priority():
    """Run this test's threads as ``dresscapture record`` runs its process (nice -10, where
    permitted): a recorder thread holding the interpreter lock at normal priority on a busy
    machine would hold up the backend's realtime state readers."""
    before = os.getpriority(os.PRIO_PROCESS, 0)
    raise_process_priority()
    yield
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, before)


@pytest.fixture(scope="module")
def sim_pair():
    server = SimProcess(count=2)
    server.start()
    try:
        yield server
    finally:
        server.kill()


def bring_tool_to(backend, arm: int, point: np.ndarray) -> None:
    """Put ``arm``'s tool tip at ``point`` (the hand keeps its orientation)."""
    rotation = backend.read_state().arms[arm].ee_pose[:3, :3]
    move_arm(backend, arm, point - rotation @ TOOL)


def test_ten_seconds_of_guiding_and_touched_keypoints_recorded_into_a_session(sim_pair, tmp_path):
    store = SessionStore(tmp_path / "sessions")
    with FrankaBackend(config(sim_pair.hosts)) as backend:
        backend.set_mode(Mode.GUIDING)
        recorder = Recorder(backend, store, trial=TRIAL)
        recorder.start()
        wait_robot_time(backend, 11.0)  # both arms in zero-torque mode, on the robot clock
        for name, point in PERSON.items():
            bring_tool_to(backend, 0, np.array(point))
            recorder.capture_keypoint(name, arm=0, tool_offset=TOOL)
        backend.set_mode(Mode.GUIDING)
        wait_robot_time(backend, 0.5)
        result = recorder.stop()
        coverage, largest = stream_bounds(backend, 0.97, 10)
        realtime = realtime_readers(backend)
    stats = result.stats
    assert stats.ended is SessionEnd.STOPPED
    assert stats.duration > 12.0
    session = read_session(result.path)
    assert session.summary.samples == stats.samples
    for arm in session.arms:
        assert len(arm) == stats.samples
    # 10 s in zero-torque mode, from half a second after the recorder started (its start-up
    # briefly competes with the state readers): every few cycles on disk, and with nobody
    # guiding them the gravity-compensated arms stayed where they were.
    seq, t = session.arms[0].seq, session.arms[0].time
    guided = (t >= t[0] + 0.5) & (t < t[0] + 10.5)
    gaps = np.diff(seq[guided])
    where = "realtime" if realtime else "no realtime priority"
    assert gaps.max() <= largest, f"largest gap {gaps.max()} cycles ({where})"
    share = guided.sum() / (seq[guided][-1] - seq[guided][0] + 1)
    assert share >= coverage, f"{share:.1%} of the control cycles ({where})"
    # The session says whether its readers had realtime priority: why cycles may be missing.
    recorded = session.summary.backend
    assert recorded["extra_arm0.reader_realtime"] == recorded["extra_arm1.reader_realtime"]
    assert recorded["extra_arm0.reader_realtime"] == ("yes" if realtime else "no")
    assert np.ptp(session.arms[1].ee_position[guided], axis=0).max() < 0.01
    # Switching modes to bring the tool to each keypoint pauses the stream only briefly.
    assert stats.max_gap < 0.5
    keypoints = session.summary.keypoints
    assert keypoints is not None
    for name, point in PERSON.items():
        touched = getattr(keypoints, name)
        assert touched.arm == 0
        np.testing.assert_allclose(touched.tool_offset, TOOL)
        assert np.linalg.norm(touched.position - np.array(point)) < 0.003
    assert abs(np.rad2deg(keypoints.psi) - 126.9) < 1.0


def test_replay_recorded_and_a_server_killed_mid_replay_leaves_a_valid_session(tmp_path):
    store = SessionStore(tmp_path / "sessions")
    servers = [SimProcess(count=1) for _ in range(2)]
    try:
        for server in servers:
            server.start()
        with FrankaBackend(config((servers[0].hosts[0], servers[1].hosts[0]))) as backend:
            state = backend.read_state()
            s = np.linspace(0.0, 1.0, 200)[:, None]
            positions = np.stack(
                [state.arms[a].ee_position + s * np.array([-0.25, 0.0, 0.05]) for a in (0, 1)]
            )
            limits = SafetyLimits(speed_cap=0.25, planning_fraction=0.4)  # two drifting sims
            plan = plan_replay(positions, state, backend.info.arms, limits)
            with ReplayRecording(store, backend, TRIAL) as recording:
                recording.start(plan.path)
                # The server dies 0.8 s into the path; every state goes to the file first.
                kill = KillMidPath(servers[1], plan.path, at=0.8, then=recording.write_states)
                timeout = wall_timeout(backend, robot_time_limit(plan.path.duration))
                result = Replay(backend, plan, on_states=kill).run(timeout=timeout)
                recording.finish(result.reason, result.message)
            assert kill.killed_at is not None, (
                f"the replay ended before the server was killed: {result.reason} {result.message}"
            )
            assert result.reason is EndReason.ERROR
            assert "lost the connection to arm 'right'" in result.message
            with pytest.raises(BackendError):
                backend.drain(timeout=0.0)
    finally:
        for server in servers:
            server.kill()
    session = read_session(recording.path)
    assert session.summary.trial.kind == "replay"
    assert session.summary.ended is SessionEnd.BACKEND_ERROR
    assert "lost the connection" in session.summary.stats.message
    assert session.event_times(EventKind.BACKEND_ERROR)
    # Every executed state is on disk, up to the kill 0.8 s into the path.
    assert len(session.arms[0]) == result.times.size
    assert result.times[-1] >= 0.75
    np.testing.assert_allclose(session.arms[0].ee_position, result.positions[0], atol=1e-9)
