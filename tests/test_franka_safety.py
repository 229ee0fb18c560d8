"""The real pair's safety settings: collision thresholds per mode, the true speed cap, realtime
errors, the hands after a fault, empty grasps, the end effector and stroke checked at connect.

The robot-file and message tests need no robot. The ``franky_sim`` tests run the real bindings
against simulated FR3 servers (franky-sim), which acknowledge every threshold command without
simulating reflexes: they show what reaches the robot, not what the robot then does with it.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dresscapture.errors import BackendError
from dresscapture.kinematics import ArmKinematics
from dresscapture.robots.base import Mode
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.robots.franka.collision import CollisionBehavior, CollisionThresholds
from dresscapture.robots.franka.end_effector import (
    EndEffector,
    LoadTolerance,
    ReportedLoad,
    check_load,
    check_stroke,
    load_differences,
)
from dresscapture.robots.franka.messages import explain_connect, explain_motion
from dresscapture.robots.franka.motions import axis_speed
from dresscapture.robots.franka.robot_file import FORMAT_VERSION, load_robot_file, write_template
from tests.franka_recording import RecordingSim, generator_output
from tests.franka_servers import (
    HANG_GUARD,
    STALL_TIMEOUT,
    base_pose,
    move_arm,
    wait_arms_at_rest,
    wait_robot_time,
    wait_still,
    wall_timeout,
)

SCALED = [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]  # libfranka communication_test.cpp


def config(hosts, **shared) -> FrankaConfig:
    arms = tuple(
        FrankaArmConfig(name=name, host=host, base_pose=base_pose(i))
        for i, (name, host) in enumerate(zip(("left", "right"), hosts, strict=True))
    )
    shared.setdefault("stall_timeout", STALL_TIMEOUT)  # a simulated server, not a control box
    return FrankaConfig(arms=arms, realtime=False, **shared)


# -- the robot file -------------------------------------------------------------------------


def test_robot_init_writes_every_threshold_and_they_load_back_as_edited(tmp_path):
    path = write_template(tmp_path / "robots.json")
    document = json.loads(path.read_text())
    assert document["format_version"] == FORMAT_VERSION == 3
    section = document["collision"]
    assert section["hold"]["torque_upper"] == SCALED == section["replay"]["torque_lower"]
    assert section["hold"]["force_upper"] == [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]
    assert section["guiding"]["torque_upper"] == [100.0] * 7
    assert section["guiding"]["force_lower"] == [100.0] * 6
    assert '"torque_lower": [20.0, 20.0, 18.0' in path.read_text()  # one line per list
    loaded = load_robot_file(path, require_calibration=False)
    assert loaded.notes == () and loaded.config.collision == CollisionThresholds()
    # An edit is what gets loaded.
    section["replay"]["torque_upper"] = [30.0, 30.0, 25.0, 25.0, 18.0, 16.0, 14.0]
    path.write_text(json.dumps(document))
    replay = load_robot_file(path, require_calibration=False).config.collision.replay
    assert replay.torque_upper == (30.0, 30.0, 25.0, 25.0, 18.0, 16.0, 14.0)
    assert replay.torque_lower == tuple(SCALED)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda c: c.pop("guiding"), r"missing \['guiding'\]"),
        (lambda c: c["hold"].pop("force_upper"), r'"hold" needs exactly'),
        (lambda c: c["replay"].update(torque_upper=[20.0] * 6), "torque_upper needs 7 numbers"),
        (lambda c: c["hold"].update(force_lower=[20.0, -1, 20, 25, 25, 25]), "positive numbers"),
        (lambda c: c["hold"].update(force_lower=[20.0, "x", 20, 25, 25, 25]), '"hold"'),
        (lambda c: c["guiding"].update(torque_lower=[200.0] * 7), r"at entries \[1, 2, 3"),
        (lambda c: c.update(wave={}), r"unknown \['wave'\]"),
    ],
)
def test_a_bad_threshold_is_refused_saying_which_mode_and_value(tmp_path, edit, message):
    path = write_template(tmp_path / "robots.json")
    document = json.loads(path.read_text())
    edit(document["collision"])
    path.write_text(json.dumps(document))
    with pytest.raises(BackendError, match=message):
        load_robot_file(path, require_calibration=False)


def test_a_version_1_file_loads_with_the_defaults_and_a_note(tmp_path):
    path = write_template(tmp_path / "robots.json")
    document = json.loads(path.read_text())
    del document["collision"], document["end_effector"]
    document["format_version"] = 1
    path.write_text(json.dumps(document))
    loaded = load_robot_file(path, require_calibration=False)
    assert loaded.config.collision == CollisionThresholds()
    assert loaded.config.end_effector == EndEffector()
    note, hand_note = loaded.notes
    assert "version 1" in note and '"collision"' in note and "robot init" in note
    assert "Franka Hand" in hand_note and '"end_effector"' in hand_note
    # The flat thresholds of old files are refused, not silently replaced.
    document["torque_threshold"] = 25.0
    path.write_text(json.dumps(document))
    with pytest.raises(BackendError, match="torque_threshold no longer exist"):
        load_robot_file(path, require_calibration=False)
    # A version 2 file must carry the section.
    del document["torque_threshold"]
    document["format_version"] = 2
    path.write_text(json.dumps(document))
    with pytest.raises(BackendError, match='"collision" section is missing'):
        load_robot_file(path, require_calibration=False)
    # A section newer than the file's version is refused, not read under the old meaning.
    for version, section in ((1, "collision"), (2, "end_effector")):
        newer = json.loads(write_template(tmp_path / f"v{version}.json").read_text())
        newer["format_version"] = version
        if version == 1:
            del newer["end_effector"]
        (tmp_path / f"v{version}.json").write_text(json.dumps(newer))
        with pytest.raises(
            BackendError, match=f'"{section}" section needs "format_version" {version + 1}'
        ):
            load_robot_file(tmp_path / f"v{version}.json", require_calibration=False)


# -- the end effector and the hand's stroke ------------------------------------------------


def franka_hand_as_reported(**changes) -> ReportedLoad:
    """The Franka Hand as a robot configured for it reports it: libfranka's state carries
    these values as 32-bit floats (franky-sim's ``franka_robot_state.py`` packs them so)."""
    hand = EndEffector()
    values = {
        "mass": float(np.float32(hand.mass)),
        "center_of_mass": np.asarray(hand.center_of_mass, dtype=np.float32).astype(float),
        "inertia": np.asarray(hand.inertia, dtype=np.float32).astype(float),
        "F_T_EE": np.asarray(hand.F_T_EE, dtype=np.float32).astype(float),
    }
    values.update(changes)
    return ReportedLoad(**values)


def test_the_expected_hand_frame_is_the_project_models():
    import mujoco

    from dresscapture.resources import resource_path

    model = mujoco.MjModel.from_xml_path(str(resource_path("fr3.xml")))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)

    def site(name: str) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = data.site(name).xmat.reshape(3, 3)
        pose[:3, 3] = data.site(name).xpos
        return pose

    from_model = np.linalg.inv(site("flange")) @ site("ee")
    np.testing.assert_allclose(np.asarray(EndEffector().F_T_EE), from_model, atol=1e-9)


def test_the_franka_hand_as_reported_matches_and_each_difference_is_named():
    hand = EndEffector()
    assert load_differences(franka_hand_as_reported(), hand) == []
    # Desk set to "no end effector": nothing mounted, the frame at the flange.
    bare = franka_hand_as_reported(
        mass=0.0, center_of_mass=np.zeros(3), inertia=np.zeros((3, 3)), F_T_EE=np.eye(4)
    )
    with pytest.raises(BackendError) as refused:
        check_load("arm 2 ('right' at 172.16.1.2)", bare, hand)
    text = str(refused.value)
    assert text.startswith("arm 2 ('right' at 172.16.1.2):")
    assert "mass 0.000 kg (expected 0.730 ± 0.050 kg)" in text
    assert "centre of mass (0.0, 0.0, 0.0) mm (expected (-10.0, 0.0, 30.0) mm" in text
    assert "inertia diag(0.0000, 0.0000, 0.0000)" in text
    assert "frame at (0.0, 0.0, 0.0) mm from the flange (expected (0.0, 0.0, 103.4) mm" in text
    assert "turned 45.0°" in text
    assert "Desk → Settings → End effector" in text
    # Each limit on its own, just inside and just outside.
    tol = LoadTolerance()
    assert load_differences(franka_hand_as_reported(mass=0.73 + 0.9 * tol.mass), hand) == []
    (only,) = load_differences(franka_hand_as_reported(mass=0.73 + 1.1 * tol.mass), hand)
    assert only.startswith("mass 0.785 kg")
    shifted = np.asarray(hand.F_T_EE, dtype=float).copy()
    shifted[2, 3] += 1.5 * tol.position
    (only,) = load_differences(franka_hand_as_reported(F_T_EE=shifted), hand)
    assert "104.9) mm from the flange" in only
    turned = np.asarray(hand.F_T_EE, dtype=float).copy()
    c, s = np.cos(np.radians(2.0)), np.sin(np.radians(2.0))
    turned[:3, :3] = turned[:3, :3] @ [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    (only,) = load_differences(franka_hand_as_reported(F_T_EE=turned), hand)
    assert "turned 2.0°" in only and "at -43.0°, expected -45.0°" in only


def test_a_hand_that_homed_short_is_refused_with_its_width():
    hand = EndEffector()
    check_stroke("arm 1 ('left' at h)", 0.0784, hand)  # franky-sim's hand after homing
    check_stroke("arm 1 ('left' at h)", 0.0801, hand)
    with pytest.raises(
        BackendError,
        match=r"arm 1 \('left' at h\) reports a maximum width of "
        r"62\.0 mm, expected 80\.0 ± 5\.0 mm",
    ):
        check_stroke("arm 1 ('left' at h)", 0.062, hand)
    with pytest.raises(BackendError, match="robot check --home"):
        check_stroke("arm 1 ('left' at h)", 0.0, hand)  # never homed


def test_the_end_effector_section_loads_as_edited_and_is_checked(tmp_path):
    path = write_template(tmp_path / "robots.json")
    document = json.loads(path.read_text())
    assert document["end_effector"]["mass"] == 0.73
    assert document["end_effector"]["F_T_EE"][2] == [0.0, 0.0, 1.0, 0.1034]
    assert load_robot_file(path, require_calibration=False).config.end_effector == EndEffector()
    document["end_effector"]["mass"] = 1.2  # another tool
    document["end_effector"]["tolerance"]["max_width"] = 0.003
    path.write_text(json.dumps(document))
    loaded = load_robot_file(path, require_calibration=False).config.end_effector
    assert loaded.mass == 1.2 and loaded.tolerance.max_width == 0.003
    for edit, message in (
        (lambda e: e.pop("inertia"), r"missing \['inertia'\]"),
        (lambda e: e.update(F_T_EE=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "F_T_EE"),
        (
            lambda e: e.update(F_T_EE=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
            "rigid transform",
        ),
        (lambda e: e["tolerance"].update(mass=0), 'tolerance "mass" must be a positive'),
        (lambda e: e.update(mass="heavy"), "malformed"),
    ):
        broken = json.loads(json.dumps(document))
        edit(broken["end_effector"])
        path.write_text(json.dumps(broken))
        with pytest.raises(BackendError, match=message):
            load_robot_file(path, require_calibration=False)
    # A version 2 file loads with the Franka Hand expected, and says so.
    del document["end_effector"]
    document["format_version"] = 2
    path.write_text(json.dumps(document))
    loaded_file = load_robot_file(path, require_calibration=False)
    assert loaded_file.config.end_effector == EndEffector()
    (note,) = loaded_file.notes
    assert "version 2" in note and "Franka Hand" in note


# -- against simulated robots ---------------------------------------------------------------


@pytest.fixture(scope="module")
def recording_pair():
    server = RecordingSim(count=2)
    server.start()
    try:
        yield server
    finally:
        server.kill()


def sent(server: RecordingSim, since: int) -> list[tuple[str, CollisionBehavior]]:
    """(host, thresholds) of each command after the first ``since``; each command's
    acceleration and nominal thresholds must agree (the backend sets them alike)."""
    out = []
    for command in server.collision_commands()[since:]:
        phases = {}
        for phase in ("acceleration", "nominal"):
            phases[phase] = CollisionBehavior(
                torque_lower=command[f"lower_torque_thresholds_{phase}"],
                torque_upper=command[f"upper_torque_thresholds_{phase}"],
                force_lower=command[f"lower_force_thresholds_{phase}"],
                force_upper=command[f"upper_force_thresholds_{phase}"],
            )
        assert phases["acceleration"] == phases["nominal"]
        out.append((command["host"], phases["nominal"]))
    return out


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_each_mode_sends_its_thresholds_to_each_robot_before_its_motion(recording_pair):
    replay = CollisionBehavior(
        torque_lower=(15.0, 15.0, 14.0, 14.0, 12.0, 10.0, 9.0),
        torque_upper=(25.0, 25.0, 22.0, 22.0, 18.0, 15.0, 12.0),
        force_lower=(15.0, 15.0, 15.0, 20.0, 20.0, 20.0),
        force_upper=(25.0, 25.0, 25.0, 30.0, 30.0, 30.0),
    )
    thresholds = CollisionThresholds(replay=replay)
    hosts = recording_pair.hosts
    with FrankaBackend(config(hosts, collision=thresholds)) as backend:
        # At connect: franky's flat defaults (its constructor), then the hold thresholds.
        at_connect = sent(recording_pair, 0)
        for host in hosts:
            mine = [b for h, b in at_connect if h == host]
            assert mine[-1] == thresholds.hold, mine
        count = len(recording_pair.collision_commands())
        backend.set_mode(Mode.GUIDING)
        assert sorted(sent(recording_pair, count)) == sorted(
            (host, thresholds.guiding) for host in hosts
        )
        count = len(recording_pair.collision_commands())
        backend.set_mode(Mode.HOLD)
        assert sorted(sent(recording_pair, count)) == sorted(
            (host, thresholds.hold) for host in hosts
        )
        # A replay of arm 0 (move_arm follows a planned path from a hold): its thresholds
        # differ from the hold's, so the hold is halted, the replay's set, the path run.
        count = len(recording_pair.collision_commands())
        start = backend.read_state().arms[0].ee_position
        move_arm(backend, 0, start + np.array([0.0, 0.0, 0.03]))
        # move_arm enters the hold (thresholds in force already: none sent), then follows.
        assert sent(recording_pair, count) == [(hosts[0], replay)]
        # Thresholds already in force are not sent again.
        count = len(recording_pair.collision_commands())
        backend.set_mode(Mode.HOLD)
        assert sent(recording_pair, count) == [(hosts[0], thresholds.hold)]


def diagonal_move(backend, length: float, cap: float):
    """Arm 1 at rest, then a straight move of ``length`` m as one far waypoint along the
    diagonal of its end effector's frame — where franky's per-axis generator reaches the true
    cap — at 0.96 of ``cap`` on average (what ``follow()`` accepts)."""
    from dresscapture.robots.base import TimedPath

    backend.set_mode(Mode.HOLD)
    wait_still(backend, 0)
    state = backend.read_state()
    start = state.arms[0].ee_position
    diagonal = state.arms[0].ee_pose[:3, :3] @ (np.ones(3) / np.sqrt(3.0))
    return TimedPath(
        times=np.array([0.0, length / (0.96 * cap)]),
        positions=np.stack([start, start + length * diagonal])[None],
        arms=(0,),
    )


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_true_speed_stays_under_the_cap_on_a_diagonal_the_generator_times(recording_pair):
    """A 0.1 m straight move given as one far waypoint, at an average speed just under the cap:
    franky's generator, not the plan, sets the speed profile, and it limits each axis on its own
    (in the end effector's frame, re-anchored at each waypoint). Along that frame's diagonal all
    three axes run at their limit together; at ``max_speed`` per axis the true speed would be
    sqrt(3) times the cap. Measured on the generator's commands, recovered from what the simulated
    robot receives (libfranka's low-pass filter inverted), against the robot clock of the state
    each answers; not on the simulated arm, whose following lags and catches up when a command
    comes late (see tests/franka_recording.py)."""
    cap = 0.25
    host = recording_pair.hosts[0]
    with FrankaBackend(config(recording_pair.hosts, max_speed=cap)) as backend:
        length = 0.1
        path = diagonal_move(backend, length, cap)
        start, duration = path.positions[0, 0], path.duration
        diagonal = (path.positions[0, -1] - start) / length
        before = len(recording_pair.commands(host))
        backend.follow(path)
        deadline = time.monotonic() + wall_timeout(backend, duration + 2.0)
        while not backend.motion_finished():
            assert time.monotonic() < deadline, "the move did not finish"
            backend.drain(timeout=0.05)
        wait_still(backend, 0, target=start + length * diagonal, tolerance=0.002)
    # This motion's commands and the hold's last one before them (the first one's filter input;
    # the server's clock starts again at each connection).
    commands = recording_pair.commands(host)[before - 1 :]
    assert commands[0, 0] < commands[1, 0], "the hold sent no command before the move"
    late = int(np.sum(commands[1:, 1] - commands[1:, 0] > 1))
    ms, positions = generator_output(commands)
    assert np.all(np.diff(ms) > 0), "commands out of robot-clock order"
    # The generator's commands end at the path's end.
    travelled = np.linalg.norm(positions[-1] - positions[0])
    assert travelled == pytest.approx(length, abs=0.002)
    # Speed over 10 ms windows of robot time (a cycle the client missed is a longer step:
    # franky's generator advances by the robot's own period).
    window = 10.0
    ends = np.searchsorted(ms, ms + window)
    ok = ends < ms.size
    steps = np.linalg.norm(positions[ends[ok]] - positions[ok], axis=-1)
    speeds = steps / ((ms[ends[ok]] - ms[ok]) / 1000.0)
    peak = float(speeds.max())
    print(
        f"true peak speed of the generator's commands {peak:.9f} m/s under a cap of {cap} m/s "
        f"(per axis {axis_speed(cap):.4f}); {ms.size} commands over {ms[-1] - ms[0]:.0f} robot ms, "
        f"{late} of them late"
    )
    at = int(np.argmax(speeds))
    near = np.abs(commands[1:, 0] - ms[ok][at]) <= 2 * window
    late_near = int(np.sum(commands[1:, 1][near] - commands[1:, 0][near] > 1))
    assert peak <= cap, (
        f"true peak speed {peak:.6f} m/s exceeds the cap {cap} m/s over the 10 ms from robot "
        f"ms {ms[ok][at]:.0f} ({ms[ok][at] - ms[0]:.0f} ms into the move); {late_near} late "
        f"commands within 20 ms of it, {late} in all"
    )
    # The generator really ran all three axes at their limit (one axis alone gives cap/sqrt(3)).
    assert peak > 0.9 * cap


def ruckig_stop(
    speed: float, acceleration: float, jerk: float, start_acceleration: float = 0.0
) -> tuple[float, float]:
    """Duration (s) and distance (m) of a jerk-limited stop from ``speed`` and
    ``start_acceleration`` along one axis: the time-optimal profile under ``acceleration`` and
    ``jerk`` (Ruckig's, which franky's stop motions run). The acceleration ramps down to its
    limit (or as far as the speed allows), holds, and ramps back to zero as the speed reaches
    zero; integrated in 10 us steps (from rest acceleration it is the closed form's
    ``speed / acceleration + acceleration / jerk`` to within a step)."""
    step = 1e-5
    v, a, x, t = speed, start_acceleration, 0.0, 0.0
    while v > 0.0 or a > 0.0:
        if a < 0.0 and v - a * a / (2.0 * jerk) <= 0.0:
            j = jerk  # ramping the braking back out stops exactly at zero speed
        elif a <= -acceleration:
            j, a = 0.0, -acceleration
        else:
            j = -jerk
        x += v * step + a * step**2 / 2.0 + j * step**3 / 6.0
        v += a * step + j * step**2 / 2.0
        a += j * step
        t += step
        if j > 0.0 and a >= 0.0:
            break
    return t, x


@pytest.mark.franky_sim
@pytest.mark.timeout(HANG_GUARD)
def test_the_stop_button_at_the_speed_cap_ramps_down_with_a_stop_motion(recording_pair):
    """``backend.stop()`` (the app's STOP, Ctrl+C in ``replay``) while an arm runs at the cap,
    along the diagonal where franky's per-axis generator reaches it: the arm ends with franky's
    ``CartesianStopMotion`` under the backend's limits, not ``robot.stop()``'s preemption. The
    stop distance is measured on the generator's commands (tests/franka_recording.py) from the
    first decelerating command to rest, and on the simulated arm from the stop request."""
    cap = 0.25
    host = recording_pair.hosts[0]
    with FrankaBackend(config(recording_pair.hosts, max_speed=cap)) as backend:
        length = 0.3
        path = diagonal_move(backend, length, cap)
        duration = path.duration
        before = len(recording_pair.commands(host))
        backend.follow(path)
        wait_robot_time(backend, 0.6 * duration)  # at the cap, well before the end
        requested = backend.read_state().arms[0]
        at_request = requested.ee_position
        backend.stop()
        report = backend.last_stop
        assert backend._arms[0].last_stop_motion == "CartesianStopMotion"
        assert backend.mode is Mode.HOLD
        rest = wait_still(backend, 0)
    commands = recording_pair.commands(host)[before - 1 :]
    ms, positions = generator_output(commands)
    speeds = np.linalg.norm(np.diff(positions, axis=0), axis=-1) / (np.diff(ms) / 1000.0)
    window = 10  # commands: speeds over 10 ms, as the cap is judged
    smooth = np.convolve(speeds, np.ones(window) / window, mode="valid")
    # The commands answering states up to the stop request: the move at cruise speed. On a
    # busy machine franky's generator slows down for a while after cycles this computer missed
    # (see Watch._generator_times), so the stop is looked for after the request only.
    before_stop = int(np.searchsorted(ms[: smooth.size], requested.clock * 1000.0))
    cruise = float(smooth[:before_stop].max())
    # The stop motion: from the last command at cruise speed to the first at rest. franky's
    # CartesianStopMotion is a waypoint motion to the pose it started at (a relative target of
    # zero, include/franky/motion/stop_motion.hpp): it brakes under the limits, overshooting
    # that pose, and comes back to it. How far it runs past it is the stop distance.
    tail = smooth[before_stop:] < 0.98 * smooth[before_stop - 1]
    slowing = before_stop + int(np.flatnonzero(tail)[0])
    # The generator's speed and acceleration as the stop motion took over: over the 10 ms
    # window that ends where the slowing one starts, and the 10 ms before it.
    last = max(slowing - window, window)
    taking = float(smooth[last])
    accelerating = float(smooth[last] - smooth[last - window]) / (window * 1e-3)
    resting = slowing + int(np.flatnonzero(smooth[slowing:] < 1e-3)[0])
    taken_over = positions[slowing]
    excursion = np.linalg.norm(positions[slowing : resting + window] - taken_over, axis=-1)
    ramp = float(excursion.max())
    back = float(np.linalg.norm(positions[resting + window] - taken_over))
    ramp_time = (ms[resting + window] - ms[slowing]) / 1000.0
    per_axis = 1.0 / np.sqrt(3.0)
    bound_time, bound = ruckig_stop(
        taking * per_axis, backend.config.max_acceleration * per_axis,
        backend.config.max_jerk * per_axis, accelerating * per_axis,
    )  # fmt: skip
    bound *= np.sqrt(3.0)
    arm_distance = float(np.linalg.norm(rest - at_request))
    print(
        f"stop at {taking:.3f} m/s, {accelerating:+.2f} m/s^2 (cruise {cruise:.3f}, cap {cap}): "
        f"the generator's commands ran {ramp * 1000:.1f} mm "
        f"past where the stop motion took over (jerk-limited bound {bound * 1000:.1f} mm in "
        f"{bound_time:.3f} s) and were back within {back * 1000:.1f} mm of it after "
        f"{ramp_time:.3f} s; "
        f"the simulated arm came to rest {arm_distance * 1000:.1f} mm from where it was when "
        f"stop() was called; commands out {report.send_spread * 1000:.2f} ms, at rest "
        f"{report.latency:.3f} s after the request (wall clock)"
    )
    assert cruise > 0.9 * cap
    travelled = float(np.linalg.norm(positions[-1] - positions[0]))  # base frame, as commanded
    assert travelled < 0.9 * length  # stopped, not finished
    assert ramp <= 1.05 * bound, f"stop ramp {ramp * 1000:.1f} mm > {bound * 1000:.1f} mm"
    assert ramp > 0.5 * bound  # a ramp, not a preempted (instant) stop


def recover_and_hold(backend) -> None:
    """Recover from the fault, and check that the pair holds again without one."""
    backend.recover()
    backend.set_mode(Mode.HOLD)
    wait_robot_time(backend, 0.1)
    assert backend.fault is None


def reachable_line(backend, start, cap: float, length: float, points: int):
    """A replay plan of arm 1 along a straight ``length`` m line from ``start`` under ``cap``,
    in the first of four horizontal directions the arm can reach from where the module's
    earlier tests left it; and that direction."""
    from dresscapture.errors import SafetyError
    from dresscapture.replay import SafetyLimits, plan_replay

    state = backend.read_state()
    limits = SafetyLimits(speed_cap=cap, planning_fraction=0.96, acceleration=1.0, jerk=10.0)
    for direction in np.array([[-1.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0]]):
        line = start + np.linspace(0.0, length, points)[:, None] * direction
        try:
            return plan_replay(line[None], state, backend.info.arms, limits, arms=(0,)), direction
        except SafetyError:
            continue
    pytest.fail(f"no {length} m line from {start.round(3).tolist()} is reachable")


@pytest.mark.franky_sim
@pytest.mark.timeout(HANG_GUARD)
def test_the_stop_button_during_a_joint_path_at_the_cap_ramps_down_with_a_joint_stop(
    recording_pair,
):
    """A replay runs as a joint motion, so ``backend.stop()`` ends it with franky's
    ``JointStopMotion``: braking each joint under the FR3's joint limits. Measured on the
    simulated arm, from where it was when ``stop()`` was called to where it came to rest, at
    about the 0.25 m/s cap, and held to the Cartesian stop law's distance at the same speed (the
    stop distance docs/real-arms.md states for holds)."""
    cap = 0.25
    with FrankaBackend(config(recording_pair.hosts, max_speed=cap)) as backend:
        backend.set_mode(Mode.HOLD)
        start = wait_still(backend, 0)
        plan, direction = reachable_line(backend, start, cap, 0.3, 200)
        backend.follow(plan.path)
        along = (plan.path.positions[0] - start) @ direction
        cruise_from = float(plan.path.times[np.argmax(along > 0.1)])
        wait_robot_time(backend, cruise_from)
        before = backend.read_state().arms[0]
        wait_robot_time(backend, 0.02)
        requested = backend.read_state().arms[0]
        speed = float(np.linalg.norm(requested.ee_position - before.ee_position)) / (
            requested.clock - before.clock
        )
        backend.stop()
        report = backend.last_stop
        assert backend._arms[0].last_stop_motion == "JointStopMotion"
        assert backend.mode is Mode.HOLD
        rest = wait_still(backend, 0)
        robot = backend._arms[0].robot
        acceleration = np.asarray(robot.joint_acceleration_limit.get())
        jerk = np.asarray(robot.joint_jerk_limit.get())
    distance = float(np.linalg.norm(rest - requested.ee_position))
    # The joint stop's reach from the request, bounded without simulation: each joint brakes
    # from its speed under the FR3's joint limits (franky's defaults), for at most the slowest
    # joint's stop time (Ruckig synchronises them), so joint i travels at most |dq_i| times it;
    # the end effector at most the sum of those times each joint's lever (its Jacobian column).
    omega = np.abs(requested.dq)
    slowest = max(
        ruckig_stop(w, a, j)[0] for w, a, j in zip(omega, acceleration, jerk, strict=True)
    )
    levers = np.linalg.norm(ArmKinematics.fr3().jacobian(requested.q)[:3], axis=0)
    reach = float(np.sum(levers * omega * slowest))
    per_axis = 1.0 / np.sqrt(3.0)
    _, cartesian = ruckig_stop(
        speed * per_axis, backend.config.max_acceleration * per_axis,
        backend.config.max_jerk * per_axis,
    )  # fmt: skip
    cartesian *= np.sqrt(3.0)
    print(
        f"joint stop at {speed:.3f} m/s (cap {cap}): the simulated arm came to rest "
        f"{distance * 1000:.1f} mm from where it was when stop() was called; the joint limits "
        f"bound the stop to {reach * 1000:.1f} mm in {slowest:.3f} s (the Cartesian stop law at "
        f"that speed: {cartesian * 1000:.1f} mm); at rest {report.latency:.3f} s after the "
        f"request (wall clock); joint limits {acceleration.round(1).tolist()} rad/s^2, "
        f"{jerk.round(0).tolist()} rad/s^3"
    )
    assert speed > 0.8 * cap, speed
    assert float(np.linalg.norm(rest - start)) < 0.25  # stopped, not finished
    assert distance <= cartesian, f"{distance * 1000:.1f} mm > {cartesian * 1000:.1f} mm"
    assert distance <= reach, f"{distance * 1000:.1f} mm > the bound {reach * 1000:.1f} mm"


# -- realtime ---------------------------------------------------------------------------------

#: libfranka's own words (0.21, src/robot_impl.cpp and src/control_tools.cpp).
NO_PRIORITY = "libfranka: unable to set realtime scheduling: Operation not permitted"
NO_KERNEL = "libfranka: Running kernel does not have realtime capabilities."


def test_realtime_failures_are_told_apart_at_connect_and_in_a_motion():
    franky = pytest.importorskip("franky")
    for explain in (explain_connect, explain_motion):
        permission = str(explain(franky.RealtimeException(NO_PRIORITY), "left", "10.0.0.2"))
        kernel = str(explain(franky.RealtimeException(NO_KERNEL), "left", "10.0.0.2"))
        assert "realtime priority" in permission and "rtprio 99" in permission
        assert "ulimit -r" in permission and "PREEMPT_RT kernel" not in permission
        assert "not a realtime (PREEMPT_RT) kernel" in kernel and "rtprio" not in kernel
        for text, original in ((permission, NO_PRIORITY), (kernel, NO_KERNEL)):
            assert "arm 'left' at 10.0.0.2" in text and original in text  # libfranka quoted
            assert '"realtime": false' in text


def _connect_realtime(hosts: tuple[str, str]) -> str:
    """What connecting to ``hosts`` with realtime enforced reports on this machine."""
    arms = tuple(
        FrankaArmConfig(name=n, host=h) for n, h in zip(("left", "right"), hosts, strict=True)
    )
    try:
        with FrankaBackend(FrankaConfig(arms=arms, realtime=True)):
            return "connected"
    except BackendError as error:
        return str(error)


def _may_raise_priority() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.mark.franky_sim
@pytest.mark.timeout(120)
def test_realtime_enforced_on_this_machine_reports_what_it_lacks(recording_pair):
    """libfranka 0.21 checks the priority and the kernel while it connects: the answer depends
    on this machine, so the expectation is read from the machine (a realtime workstation with
    the permission connects)."""
    text = _connect_realtime(recording_pair.hosts)
    kernel_rt = Path("/sys/kernel/realtime").is_file() and (
        Path("/sys/kernel/realtime").read_text().strip() == "1"
    )
    print(f"realtime enforced here: {text}")
    if not _may_raise_priority():
        assert "may not run at realtime priority" in text, text
    elif not kernel_rt:
        assert "not a realtime (PREEMPT_RT) kernel" in text, text
    else:
        assert text == "connected"


@pytest.mark.franky_sim
@pytest.mark.timeout(120)
def test_realtime_without_permission_says_to_grant_it(recording_pair):
    """The same connect in a process that may not raise its priority (rtprio limit 0; as root
    also without CAP_SYS_NICE, through util-linux's setpriv)."""
    command = [sys.executable, "-c", _CHILD]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("as root, dropping CAP_SYS_NICE needs util-linux's setpriv")
        command = [setpriv, "--bounding-set=-sys_nice", "--inh-caps=-sys_nice", *command]

    def no_rtprio() -> None:
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))

    done = subprocess.run(
        [*command, *recording_pair.hosts],
        capture_output=True,
        text=True,
        preexec_fn=no_rtprio,
        cwd=Path(__file__).resolve().parent.parent,
        timeout=60,
    )
    text = done.stdout.strip()
    print(f"realtime enforced without the permission: {text}")
    assert "may not run at realtime priority" in text, done.stdout + done.stderr
    assert "unable to set realtime scheduling" in text  # libfranka's words, quoted


_CHILD = """
import sys
from tests.test_franka_safety import _connect_realtime
print(_connect_realtime((sys.argv[1], sys.argv[2])))
"""


# -- the hands ---------------------------------------------------------------------------------


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_the_hand_still_opens_after_a_fault_and_never_grasps(recording_pair):
    """franky-sim simulates no reflex; a fault here is franky's own: a torque motion whose
    torque signal is not renewed in time raises in franky's control thread, and ends the motion
    the way a reflex does (the backend records it and refuses new commands)."""
    import franky

    from dresscapture.robots.base import Gripper

    with FrankaBackend(config(recording_pair.hosts)) as backend:
        backend.gripper(0, Gripper.GRASP)  # the fingers close (on nothing: no garment here)
        arm = backend._arms[0]  # the backend's own motion start and fault detection
        closed = float(arm.hand.width)
        deadline = time.monotonic() + wall_timeout(backend, 1.0)
        arm.start(franky.SimpleTorqueMotion(initial_torque=np.zeros(7), signal_timeout=0.01))
        with pytest.raises(BackendError, match="stopped: the robot said"):
            while time.monotonic() < deadline:
                backend.drain(timeout=0.05)
        with pytest.raises(BackendError, match="refuse new commands"):
            backend.gripper(0, Gripper.GRASP)
        with pytest.raises(BackendError, match="refuse new commands"):
            backend.set_mode(Mode.HOLD)
        # Opening still works, so the hands can let go of the person's arm.
        assert backend.gripper(0, Gripper.OPEN) is True
        opened = float(arm.hand.width)  # franky's own reading of the hand
        print(f"after the fault the hand opened from {closed * 1000:.1f} to {opened * 1000:.1f} mm")
        assert closed < 0.01 and opened > 0.9 * arm.max_width


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_an_empty_grasp_fails_and_a_demonstration_does_not_start(recording_pair):
    from dresscapture.robots.base import Gripper, grasp_garment

    with FrankaBackend(config(recording_pair.hosts)) as backend:
        # Nothing between the fingers: libfranka calls the grasp done, the width check not.
        assert backend.gripper(0, Gripper.GRASP) is False
        closed = backend.read_state().arms[0].gripper_width
        print(f"empty grasp: fingers at rest at {closed * 1000:.2f} mm")
        assert closed < backend.config.grasp_min_width
        # What the app and `record` do before a demonstration: refuse, naming the arms, and
        # open the hands again.
        with pytest.raises(BackendError, match="arm 1 and arm 2 closed on nothing"):
            grasp_garment(backend)
        assert float(backend._arms[0].hand.width) > 0.07  # franky's own reading of the hand


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_a_grasped_garment_is_the_robots_payload_until_the_hand_opens(recording_pair):
    from dresscapture.robots.base import Gripper

    # franky-sim's fingers close on nothing: grasps count as held here (grasp_min_width 0).
    shared = {"garment_load": 0.12, "grasp_min_width": 0.0}
    with FrankaBackend(config(recording_pair.hosts, **shared)) as backend:
        robot = backend._arms[0].robot  # the robot's own report of its payload

        def payload() -> tuple[float, list[float]]:
            # A state the robot sent after it took the last command: the newest one at hand
            # when a command returned may have left before the robot applied it.
            first = robot.state.time.to_msec()
            state = robot.state
            while state.time.to_msec() < first + 2:
                time.sleep(0.001)
                state = robot.state
            return float(state.m_load), [round(float(v), 4) for v in state.F_x_Cload]

        assert payload() == (0.0, [0.0, 0.0, 0.0])
        assert backend.gripper(0, Gripper.GRASP) is True  # idle: the load goes out at once
        assert payload() == (pytest.approx(0.12), [0.0, 0.0, 0.1034])  # at the fingertips
        assert backend._arms[1].robot.state.m_load == 0.0  # the other hand holds nothing
        backend.set_mode(Mode.HOLD)
        # Opened while the arm holds: libfranka takes no load command during a motion, so it
        # goes out before the next mode's motion starts.
        assert backend.gripper(0, Gripper.OPEN) is True
        assert payload()[0] == pytest.approx(0.12)
        backend.set_mode(Mode.GUIDING)
        assert payload() == (0.0, [0.0, 0.0, 0.0])
    with pytest.raises(BackendError, match=r"garment_load must be in 0\.\.2\.27 kg"):
        config(recording_pair.hosts, garment_load=2.5)


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_a_pair_another_program_holds_is_refused_and_connects_once_it_let_go(
    recording_pair, tmp_path
):
    """A robot takes one client at a time; franky-sim answers the next one's connect only once
    the first has closed, and libfranka waits for that answer without end. Another dresscapture
    program is refused at once, named by the arm's lock file; a program that takes no lock (here
    a backend with a lock directory of its own) after ``CONNECT_TIMEOUT``, with what to do. The
    first goes on working, and the connection given up is let go as soon as the robot answers
    it: the pair connects again."""
    from dresscapture.robots.franka import arm
    from dresscapture.robots.franka.hostlock import ArmInUse

    hosts = recording_pair.hosts
    with FrankaBackend(config(hosts)) as first:
        start = time.monotonic()
        with pytest.raises(ArmInUse) as in_use:
            FrankaBackend(config(hosts)).connect()
        named_after = time.monotonic() - start
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(arm, "CONNECT_TIMEOUT", 3.0)
            patch.setenv("DRESSCAPTURE_LOCK_DIR", str(tmp_path))
            start = time.monotonic()
            with pytest.raises(BackendError) as refused:
                FrankaBackend(config(hosts)).connect()
            waited = time.monotonic() - start
        wait_robot_time(first, 0.1)  # the first backend's arms still deliver states
    print(f"named after {named_after:.2f} s: {in_use.value}")
    assert named_after < arm.CONNECT_TIMEOUT  # refused at once, not left to the timeout
    assert str(in_use.value).startswith(
        f"arm 1 ('left' at {hosts[0]}) is held by another dresscapture program on this "
        f"computer (process {os.getpid()}, "
    )
    assert "Recover arms" in str(in_use.value)
    text = str(refused.value)
    print(f"refused after {waited:.1f} s: {text}")
    assert waited >= 3.0
    assert text.startswith(
        f"arm 'left' at {hosts[0]}: the robot accepted the connection but did not answer "
        "libfranka's connect within 3 s"
    )
    assert "serving another client" in text
    with FrankaBackend(config(hosts)) as again:
        wait_robot_time(again, 0.1)


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
@pytest.mark.parametrize("reader", ["stuck", "failing"])
def test_a_state_reader_that_stops_halts_both_arms_its_own_too(recording_pair, reader):
    """Arm 1's state reader stops handing on states while its robot keeps running the hold:
    stuck in this program (``program_stall`` later the consumer's check finds it) or failing
    with an exception (at once). Nothing would watch that arm's motion, so it is a fault of the
    program, not a lost robot, and both arms are halted — the stalled one too."""
    with FrankaBackend(config(recording_pair.hosts)) as backend:
        left, right = backend._arms
        backend.set_mode(Mode.HOLD)
        wait_still(backend, 0)
        release = threading.Event()

        def broken(ms, state) -> None:
            if reader == "failing":
                raise RuntimeError("a bug in the reader")
            release.wait()

        left._hand_on = broken  # the reader's hand-over, from its next fresh state on
        try:
            start = time.monotonic()
            with pytest.raises(BackendError) as caught:
                while time.monotonic() - start < 30.0:
                    backend.drain(timeout=0.05)
            took = time.monotonic() - start
            text = str(caught.value)
            print(f"{reader} reader: fault after {took:.2f} s: {text}")
            assert text.startswith(
                f"this computer stopped reading the state of arm 'left' at {left.host} ("
            )
            assert "the program stalled, not the robot; both arms were stopped" in text
            if reader == "failing":
                assert "its state reader failed: RuntimeError: a bug in the reader" in text
            else:
                assert took >= backend.program_stall
            # Both motions end: the stalled arm's robot holds no motion of ours any more. The
            # fault is recorded before the arms are halted (a failing reader halts them from its
            # own thread), each halt within its stop motion's and robot.stop()'s timeouts.
            wait_arms_at_rest(backend)
            assert [arm.last_stop_motion for arm in (left, right)] == ["CartesianStopMotion"] * 2
        finally:
            release.set()
            del left._hand_on
        # Recovery reconnects (the reader stopped), and the pair holds again.
        recover_and_hold(backend)
        assert all(arm.in_motion.is_set() for arm in (left, right))


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_a_stall_of_the_whole_program_during_a_replay_freezes_it_and_stops_both_arms(
    recording_pair,
):
    """Nothing in this process runs for 1.5 s in the middle of a replay (0.15 m at 5 cm/s) — a
    call that holds the interpreter lock (libc's usleep through ``ctypes.PyDLL``): no state
    reader, no consumer check, only franky's C++ loops running the replay on. The watchdog
    process freezes the program once the replay has gone ``watchdog_timeout`` unwatched (a real
    FR3 then stops the motion: its commands stop); once the program runs again, the fault says
    the program stalled — the watchdog's report, or the readers' check that finds the same
    stall, whichever is recorded first — and both arms are halted, long before the path's end."""
    import ctypes

    cap = 0.05
    with FrankaBackend(config(recording_pair.hosts, max_speed=cap)) as backend:
        backend.set_mode(Mode.HOLD)
        start = wait_still(backend, 0)
        plan, _ = reachable_line(backend, start, cap, 0.15, 100)
        backend.follow(plan.path)
        wait_robot_time(backend, 0.3)
        began = time.monotonic()
        ctypes.PyDLL(None).usleep(1_500_000)
        stalled = time.monotonic() - began
        with pytest.raises(BackendError) as caught:
            while time.monotonic() - began < 30.0:
                backend.drain(timeout=0.05)
        text = str(caught.value)
        left, right = backend._arms
        wait_arms_at_rest(backend)
        rest = left.latest.ee_position
        fired, report = backend._deadman.fired, backend._deadman.last_report
        stops = [arm.last_stop_motion for arm in (left, right)]
        recover_and_hold(backend)
    print(f"stalled {stalled:.2f} s, frozen {fired} times ({report}); the fault: {text}")
    assert fired >= 1
    assert report.startswith(f"the program driving the arms (process {os.getpid()}) did not ")
    assert "did not watch its running motion for 0.5" in report
    if text.startswith("the program driving the arms"):
        assert "the program stalled, not the robots; both arms were stopped" in text
    else:  # the readers' check ran before the watchdog's report arrived
        assert text.startswith("this computer stopped reading the state of arm ")
        assert "the program stalled, not the robot; both arms were stopped" in text
    assert stops == ["JointStopMotion", "CartesianStopMotion"]
    short = float(np.linalg.norm(plan.path.positions[0, -1] - rest))
    assert short > 0.03, f"the replay ran on to {short * 1000:.0f} mm from its end"


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_a_replay_whose_watch_stops_judging_is_halted_by_the_state_readers(recording_pair):
    """The replay's watch hangs in its hook for 3 s in the middle of a replay (0.15 m at
    5 cm/s) while the rest of the program runs on: the state readers, finding nothing drained
    for ``unwatched_limit``, record the fault and halt both arms while the watch still hangs;
    the replay then ends with that error, and the arms recover. The watchdog never fires: the
    program ran."""
    from dresscapture.replay import EndReason, Replay

    cap = 0.05
    hang = 3.0
    with FrankaBackend(config(recording_pair.hosts, max_speed=cap)) as backend:
        backend.set_mode(Mode.HOLD)
        start = wait_still(backend, 0)
        plan, _ = reachable_line(backend, start, cap, 0.15, 100)
        left, right = backend._arms
        seen: dict[str, float] = {}
        stops: list[str] = []  # how the readers halted the arms (the replay's stop follows)

        def watch_hangs(states) -> None:
            seen.setdefault("first", states[0].time)
            if "hung" in seen or states[-1].time - seen["first"] < 0.3:
                return
            began = seen["hung"] = time.monotonic()
            while time.monotonic() - began < hang:
                moving = left.in_motion.is_set() or right.in_motion.is_set()
                if "halted" not in seen and backend.fault is not None and not moving:
                    seen["halted"] = time.monotonic() - began
                    stops.extend(arm.last_stop_motion for arm in (left, right))
                time.sleep(0.01)

        result = Replay(backend, plan, on_states=watch_hangs).run(timeout=120.0)
        wait_arms_at_rest(backend)
        rest = left.latest.ee_position
        fired, limit = backend._deadman.fired, backend.unwatched_limit
        recover_and_hold(backend)
    print(f"halted {seen.get('halted')} s into the watch's {hang} s hang; {result.message}")
    assert result.reason is EndReason.ERROR
    assert result.message.startswith("nothing in this program judged the running replay's")
    assert "both arms were stopped" in result.message
    # The readers fault once more than the limit went unjudged; the message gives whole
    # milliseconds, so a fault just past the limit reads as the limit itself.
    unjudged = float(result.message.split("states for ")[1].split(" ms")[0]) / 1000.0
    assert limit <= unjudged < hang
    assert "halted" in seen and limit <= seen["halted"] < hang, seen
    assert fired == 0
    assert stops == ["JointStopMotion", "CartesianStopMotion"]
    short = float(np.linalg.norm(plan.path.positions[0, -1] - rest))
    assert short > 0.03, f"the replay ran on to {short * 1000:.0f} mm from its end"


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_mode_changes_end_the_motions_with_franky_stop_motions(recording_pair):
    with FrankaBackend(config(recording_pair.hosts)) as backend:
        backend.set_mode(Mode.GUIDING)
        wait_still(backend, 0)
        before = backend.read_state()
        backend.set_mode(Mode.HOLD)  # ends the zero-torque guiding
        after = backend.read_state()
        assert [arm.last_stop_motion for arm in backend._arms] == ["TorqueStopMotion"] * 2
        moved = [
            float(np.linalg.norm(a.ee_position - b.ee_position))
            for a, b in zip(after.arms, before.arms, strict=True)
        ]
        wait_still(backend, 0)
        backend.set_mode(Mode.GUIDING)  # ends the Cartesian hold
        assert [arm.last_stop_motion for arm in backend._arms] == ["CartesianStopMotion"] * 2
        backend.set_mode(Mode.HOLD)
    print(f"guiding -> hold: the arms moved {[round(m * 1000, 2) for m in moved]} mm")
    assert max(moved) < 0.005


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_one_arm_is_guided_while_the_other_holds_and_each_gets_its_modes_thresholds(
    recording_pair,
):
    hosts = recording_pair.hosts
    thresholds = CollisionThresholds()
    with FrankaBackend(config(hosts)) as backend:
        left, right = backend._arms
        backend.set_mode(Mode.HOLD)
        wait_still(backend, 1)
        since = len(recording_pair.collision_commands())
        backend.set_mode(Mode.GUIDING, arms=[0])  # the operator demonstrates with arm 1 alone
        assert backend.arm_modes == (Mode.GUIDING, Mode.HOLD) and backend.mode is Mode.MIXED
        assert left.last_stop_motion == "CartesianStopMotion" and left.torque_motion
        assert right.holding and right.in_motion.is_set() and right.last_stop_motion == ""
        assert sent(recording_pair, since) == [(hosts[0], thresholds.guiding)]
        held = wait_still(backend, 1)
        wait_robot_time(backend, 0.5)
        assert np.linalg.norm(backend.read_state().arms[1].ee_position - held) < 0.001
        since = len(recording_pair.collision_commands())
        backend.set_mode(Mode.HOLD, arms=[0])  # arm 1 is put down; arm 2 held throughout
        assert left.last_stop_motion == "TorqueStopMotion" and left.holding
        assert sent(recording_pair, since) == [(hosts[0], thresholds.hold)]
        assert backend.mode is Mode.HOLD


@pytest.mark.franky_sim
@pytest.mark.timeout(180)
def test_an_arm_reporting_another_end_effector_or_stroke_is_refused(recording_pair):
    """franky-sim reports the Franka Hand's published load and frame (its ``RobotParameters``)
    and an 80 mm stroke, 78.4 mm once homed: the default connects, a robot file expecting
    another tool or stroke is refused at connect."""
    hosts = recording_pair.hosts
    heavier = EndEffector(mass=1.0)
    with pytest.raises(BackendError) as refused:
        FrankaBackend(config(hosts, end_effector=heavier)).connect()
    text = str(refused.value)
    print(f"refused: {text}")
    assert text.startswith(f"arm 1 ('left' at {hosts[0]}): ")
    assert "mass 0.730 kg (expected 1.000 ± 0.050 kg)" in text
    assert "Desk → Settings → End effector" in text
    with pytest.raises(
        BackendError,
        match=r"arm 1 \('left'.*maximum width of 80\.0 mm, "
        r"expected 60\.0 ± 5\.0 mm",
    ):
        FrankaBackend(config(hosts, end_effector=EndEffector(max_width=0.06))).connect()
    # The default connects, after homing too: what franky reads is the Franka Hand.
    with FrankaBackend(config(hosts, home_hands=True)) as backend:
        for arm in backend._arms:
            reported = ReportedLoad.from_state(arm.robot.state)
            print(
                f"{arm.name}: m_ee {reported.mass:.4f} kg, F_x_Cee "
                f"{np.round(reported.center_of_mass, 4).tolist()} m, homed stroke "
                f"{arm.max_width * 1000:.1f} mm"
            )
            assert load_differences(reported, EndEffector()) == []
            assert abs(arm.max_width - 0.08) <= 0.005


@pytest.mark.franky_sim
@pytest.mark.timeout(HANG_GUARD)
def test_a_joint_path_that_would_not_run_as_checked_is_refused_before_anything_moves(
    recording_pair,
):
    """A replay's joint path runs only as it was checked: from the posture it was planned at,
    with waypoints close enough that the robot's joint-space interpolation between them stays
    on the planned line."""
    from dataclasses import replace

    from dresscapture.replay import SafetyLimits, plan_replay
    from dresscapture.robots.base import TimedPath

    with FrankaBackend(config(recording_pair.hosts)) as backend:
        backend.set_mode(Mode.HOLD)
        start = wait_still(backend, 0)
        state = backend.read_state()
        steps = np.linspace(0.0, 1.0, 60)[:, None]
        plan = plan_replay(
            (start + steps * np.array([0.0, 0.0, 0.05]))[None], state, backend.info.arms,
            SafetyLimits(), arms=(0,),
        )  # fmt: skip
        assert plan.path.joints is not None
        elsewhere = plan.path.joints.copy()
        elsewhere[0, :, 6] += np.deg2rad(3.0)  # as if planned at another posture of the wrist
        with pytest.raises(BackendError) as refused:
            backend.follow(replace(plan.path, joints=elsewhere))
        print(refused.value)
        assert "deg from the arm's joint 7 (at most 1.0 deg)" in str(refused.value)
        # What the message names: 3 deg off, to within how far the plan's own first posture
        # (its IK at the start) is from the arm's.
        offset = np.rad2deg(np.abs(plan.path.joints[0, 0] - backend.read_state().arms[0].q))
        assert offset.max() < 0.5, offset
        ends = [0, plan.path.times.size - 1]
        sparse = TimedPath(
            times=plan.path.times[ends], positions=plan.path.positions[:, ends], arms=(0,),
            joints=plan.path.joints[:, ends],
        )  # fmt: skip
        with pytest.raises(BackendError, match=r"waypoints are up to 5\.0 cm apart"):
            backend.follow(sparse)
        assert backend.arm_modes[0] is Mode.HOLD and backend._arms[0].holding
        assert np.linalg.norm(wait_still(backend, 0) - start) < 0.001
