"""The real-arm backend's parts that need no simulated robot: configuration, robot file,
state pairing, waypoint thinning, and connection errors through the real bindings."""

from __future__ import annotations

import json
import os
import re
import time

import numpy as np
import pytest

from dresscapture.calibration import (
    CalibrationError,
    save_calibration,
    three_point_calibration,
)
from dresscapture.errors import BackendError
from dresscapture.robots.base import ArmState
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.robots.franka.config import GUIDING_DAMPING, LIBFRANKA_EXAMPLE_DAMPING
from dresscapture.robots.franka.messages import ended_by_stop, is_preemption
from dresscapture.robots.franka.motions import waypoint_samples
from dresscapture.robots.franka.pairing import StatePairing
from dresscapture.robots.franka.robot_file import load_robot_file, write_template
from tests.franka_servers import IncompatibleServer, free_hosts


def pair_config(hosts, **shared) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=n, host=h) for n, h in zip(("left", "right"), hosts, strict=True)
    )
    return FrankaConfig(arms=arms, realtime=False, **shared)


def test_config_refuses_what_the_pair_cannot_be():
    with pytest.raises(BackendError, match="own host"):
        pair_config(("10.0.0.2", "10.0.0.2"))
    with pytest.raises(BackendError, match="max_speed"):
        pair_config(("a", "b"), max_speed=0.3)
    with pytest.raises(BackendError, match="2 arms"):
        FrankaConfig(arms=(FrankaArmConfig(name="left", host="a"),))
    with pytest.raises(BackendError, match="no proper rotation"):
        FrankaArmConfig(name="left", host="a", base_pose=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(BackendError, match="guiding"):
        FrankaArmConfig(name="left", host="a", guiding="push")  # type: ignore[arg-type]


def test_robot_file_with_and_without_its_calibration(tmp_path):
    path = write_template(tmp_path / "robots.json", ("10.0.0.2", "10.0.1.2"))
    with pytest.raises(BackendError, match="exists already"):
        write_template(path)
    with pytest.raises(CalibrationError, match="robot calibrate"):
        load_robot_file(path)
    loose = load_robot_file(path, require_calibration=False)
    assert not loose.calibrated and loose.config.realtime
    np.testing.assert_array_equal(loose.config.arms[1].base_pose, np.eye(4))
    # A calibration for these arms is picked up; one for other arms is refused.
    table = np.array([[0.3, -0.2, 0.0], [0.7, -0.15, 0.0], [0.5, 0.25, 0.0]])
    shifted = table - np.array([0.0, 1.0, 0.0])
    calibration = three_point_calibration([table, shifted], ["left", "right"])
    save_calibration(tmp_path / "calibration.json", calibration)
    loaded = load_robot_file(path)
    assert loaded.calibrated
    np.testing.assert_allclose(loaded.config.arms[1].base_pose, calibration.base_poses[1])
    doc = json.loads(path.read_text())
    doc["arms"][1]["name"] = "other"
    path.write_text(json.dumps(doc))
    with pytest.raises(BackendError, match="calibrates arms"):
        load_robot_file(path)
    path.write_text('{"format": "dresscapture.robots", "format_version": 1, "arms": [{"name": 1}]}')
    with pytest.raises((BackendError, CalibrationError)):
        load_robot_file(path)
    path.write_text("{ not json")
    with pytest.raises(BackendError, match="unreadable"):
        load_robot_file(path)


def test_robot_file_tool_offset_is_the_configs_and_checked_once(tmp_path):
    path = write_template(tmp_path / "robots.json", ("10.0.0.2", "10.0.1.2"))
    doc = json.loads(path.read_text())
    doc["tool_offset"] = [0.0, 0.0, 0.12]
    path.write_text(json.dumps(doc))
    loaded = load_robot_file(path, require_calibration=False)
    assert loaded.config.tool_offset == (0.0, 0.0, 0.12)
    np.testing.assert_array_equal(loaded.tool_offset, [0.0, 0.0, 0.12])
    for bad in ([0.0, 0.12], [0.0, 0.0, float("inf")]):
        doc["tool_offset"] = bad
        path.write_text(json.dumps(doc))
        with pytest.raises(BackendError, match=r"robots\.json: tool_offset must be three"):
            load_robot_file(path, require_calibration=False)
    doc["tool_offset"] = "12 cm"
    path.write_text(json.dumps(doc))
    with pytest.raises(BackendError, match="malformed"):
        load_robot_file(path, require_calibration=False)


def arm_state(x: float) -> ArmState:
    pose = np.eye(4)
    pose[0, 3] = x
    return ArmState(np.zeros(7), np.zeros(7), np.zeros(7), pose, 0.04)


def test_pairing_matches_the_other_arms_clock_through_jitter_and_gaps():
    pairing = StatePairing(2, max_wait=20)
    # Arm 1's clock runs 11 ms behind arm 0's; its reader delivers in bursts, up to 3 cycles
    # late (in order, as a reader sees them), and it misses five cycles. Positions encode each
    # arm's own clock reading.
    out = []
    arrivals = []
    for ms in range(100, 500):
        arrivals.append((0, ms, ms))
        arrivals.append((1, ms - 11, ms + 3 - ms % 3))
    arrivals.sort(key=lambda a: (a[2], a[0]))
    for arm, ms, arrived in arrivals:
        if arm == 1 and 329 <= ms <= 333:
            continue
        out += pairing.add(arm, ms, arm_state(float(ms)), arrived / 1000.0)
    refs = [ms for ms, _ in out]
    assert refs == sorted(refs) and len(refs) >= 390
    picked = {ms: int(states[1].ee_position[0]) for ms, states in out}
    # Once the offset estimate has settled (about 100 cycles): one constant offset whatever the
    # arrival jitter. It is estimated from arrivals, so arm 1 arriving up to 3 cycles later than
    # arm 0 biases it by at most that much from the true -11 ms.
    offsets = np.array([picked[ms] - ms for ms in refs if ms >= 250 and ms not in range(330, 360)])
    values, counts = np.unique(offsets, return_counts=True)
    main = values[np.argmax(counts)]
    assert counts.max() == offsets.size, dict(zip(values, counts, strict=True))
    assert -11 - 3 <= main <= -11
    # In the gap, the last state before it is repeated (a recognisable repeat, not a new one).
    in_gap = [ms for ms in refs if 329 <= ms + main <= 333]
    assert len(in_gap) == 5 and all(picked[ms] == 328 for ms in in_gap)


def test_waypoints_are_thinned_to_the_period_and_keep_the_end():
    ms = np.arange(0, 1001, 7)
    keep = waypoint_samples(ms, 50)
    assert not keep[0] and keep[-1]
    gaps = np.diff(ms[keep])
    assert gaps[:-1].min() >= 50 and gaps.max() < 57


def test_only_our_own_stop_counts_as_a_preemption():
    assert is_preemption(RuntimeError("libfranka: Move command preempted!"))
    assert not is_preemption(
        RuntimeError("libfranka: Move command preempted due to activated safety function!")
    )


def test_a_stop_motion_the_planner_could_not_ramp_still_ended_the_motion_as_asked():
    assert ended_by_stop(RuntimeError("libfranka: Move command preempted!"))
    assert ended_by_stop(RuntimeError("Motion planner failed with error code -111"))
    assert not ended_by_stop(RuntimeError("libfranka: Move command aborted: motion aborted by "
                                          "reflex! [\"cartesian_reflex\"]"))  # fmt: skip
    assert not ended_by_stop(
        RuntimeError("libfranka: Move command preempted due to activated safety function!")
    )


def test_version_mismatch_and_unreachable_host_are_clear_errors():
    server = IncompatibleServer(server_version=3)
    nobody = free_hosts(2, skip=3500)  # nothing listens there
    try:
        with pytest.raises(BackendError) as caught:
            FrankaBackend(pair_config((server.host, nobody[0]))).connect()
        text = str(caught.value)
        assert f"arm 'left' at {server.host}" in text and "protocol versions" in text
        assert "Incompatible library version" in text  # the robot's own words
        assert server.requests, "the client never sent its version"
    finally:
        server.close()
    with pytest.raises(BackendError, match=f"cannot reach arm 'left' at {re.escape(nobody[0])}"):
        FrankaBackend(pair_config(nobody)).connect()


def test_a_robot_that_never_answers_the_connect_is_a_clear_error_not_a_hang(monkeypatch):
    """libfranka waits for the connect's answer without end; a robot whose one client slot is
    taken accepts the connection and never answers. The connect gives up after
    ``CONNECT_TIMEOUT`` and says what to do."""
    from dresscapture.robots.franka import arm

    monkeypatch.setattr(arm, "CONNECT_TIMEOUT", 1.5)
    server = IncompatibleServer(answer=False)
    other = free_hosts(1, skip=3600)
    try:
        start = time.monotonic()
        with pytest.raises(BackendError) as caught:
            FrankaBackend(pair_config((server.host, other[0]))).connect()
        waited = time.monotonic() - start
        assert server.requests, "the client never sent its connect request"
    finally:
        server.close()
    text = str(caught.value)
    assert text.startswith(f"arm 'left' at {server.host}: the robot accepted the connection")
    assert "within 1.5 s" in text and "serving another client" in text
    assert waited >= 1.5


def test_pairing_keeps_its_offset_through_a_reader_late_for_a_tenth_of_a_second():
    """Arm 1's reader stops for 100 ms (a busy machine) and then delivers the backlog at once:
    the offset stays where it was, so no stretch of arm 1's motion is paired under the wrong
    cycles (which the replay's speed check would read as a spike)."""
    pairing = StatePairing(2, max_wait=200)
    arrivals = []
    for ms in range(0, 3000):
        arrivals.append((0, ms, ms))
        late = 1500 <= ms < 1600
        arrivals.append((1, ms - 7, 1600 if late else ms))  # the backlog arrives at 1600
    arrivals.sort(key=lambda a: (a[2], a[0]))
    out = []
    for arm, ms, arrived in arrivals:
        out += pairing.add(arm, ms, arm_state(float(ms)), arrived / 1000.0)
    picked = {ms: int(states[1].ee_position[0]) for ms, states in out}
    offsets = {ms - picked[ms] for ms in picked if ms >= 600 and not 1500 <= ms < 1700}
    # One offset throughout: the true 7 cycles, biased by one cycle by the arrival order.
    assert len(offsets) == 1 and offsets <= {7, 8}, offsets


def test_guiding_damping_is_written_by_init_and_checked_against_libfranka(tmp_path):
    path = write_template(tmp_path / "robots.json", ("10.0.0.2", "10.0.1.2"))
    doc = json.loads(path.read_text())
    assert doc["guiding_damping"] == list(GUIDING_DAMPING)
    loaded = load_robot_file(path, require_calibration=False)
    assert loaded.config.guiding_damping == GUIDING_DAMPING
    assert not any("guiding_damping" in note for note in loaded.notes)
    # Edited: what the file says is what guides; all zeros float the arm.
    doc["guiding_damping"] = [0.0] * 7
    path.write_text(json.dumps(doc))
    assert load_robot_file(path, require_calibration=False).config.guiding_damping == (0.0,) * 7
    # A file from before the setting guides with the default, and says so.
    del doc["guiding_damping"]
    path.write_text(json.dumps(doc))
    older = load_robot_file(path, require_calibration=False)
    assert older.config.guiding_damping == GUIDING_DAMPING
    assert any("guiding_damping" in note for note in older.notes)
    above = list(LIBFRANKA_EXAMPLE_DAMPING)
    above[6] += 1.0
    for bad, match in (
        ([-1.0] + [0.0] * 6, "between 0 and"),
        (above, "between 0 and"),
        ([1.0] * 6, "seven numbers"),
        ([float("nan")] * 7, "seven numbers"),
    ):
        doc["guiding_damping"] = bad
        path.write_text(json.dumps(doc))
        with pytest.raises(BackendError, match=match):
            load_robot_file(path, require_calibration=False)


def test_an_arm_another_process_holds_is_named_and_free_once_it_is_killed(tmp_path, monkeypatch):
    import signal
    import subprocess
    import sys

    from dresscapture.robots.franka.hostlock import ArmInUse, HostLock

    monkeypatch.setenv("DRESSCAPTURE_LOCK_DIR", str(tmp_path / "locks"))
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from dresscapture.robots.franka.hostlock import HostLock\n"
            "HostLock('172.16.0.2').acquire('arm 1')\n"
            "print('held', flush=True)\n"
            "time.sleep(600)\n",
        ],
        stdout=subprocess.PIPE,
        env={**os.environ, "DRESSCAPTURE_LOCK_DIR": str(tmp_path / "locks")},
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline() == b"held\n"
        lock = HostLock("172.16.0.2")
        with pytest.raises(ArmInUse, match=rf"arm 1 is held .*\(process {holder.pid}, `-c`"):
            lock.acquire("arm 1")
        HostLock("172.16.1.2").acquire("arm 2")  # the other arm is free
        holder.send_signal(signal.SIGKILL)  # however the holder ends, the kernel lets go
        holder.wait(timeout=30)
        lock.acquire("arm 1")
        with pytest.raises(ArmInUse, match=rf"process {os.getpid()}"):
            HostLock("172.16.0.2").acquire("arm 1")  # a second connection in this process
        lock.release()
        HostLock("172.16.0.2").acquire("arm 1")
    finally:
        holder.kill()
        holder.wait(timeout=30)
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("DRESSCAPTURE_LOCK_DIR", str(tmp_path / "file" / "locks"))
    with pytest.raises(BackendError, match="DRESSCAPTURE_LOCK_DIR to a writable directory"):
        HostLock("172.16.0.2").acquire("arm 1")
