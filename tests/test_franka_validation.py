"""``robot validate``'s decisions from constructed state sequences, its report file, and the
reference every real-pair session makes to the newest report (no robot, no simulated server;
``tests/test_franka_cli.py`` runs the command on the simulated pair)."""

from __future__ import annotations

import datetime as dt
import json
import logging
import math
import time

import numpy as np
import pytest

from dresscapture.cli import build_parser
from dresscapture.cli.robot import VALIDATION_CHECKS
from dresscapture.errors import BackendError
from dresscapture.robots.franka import FrankaArmConfig, FrankaBackend, FrankaConfig
from dresscapture.robots.franka.collision import CollisionBehavior
from dresscapture.robots.franka.stop_law import cartesian_stop, stop_law
from dresscapture.robots.franka.validation import (
    MAX_DRIFT,
    MAX_MISSED_RUN,
    STOP_MARGIN,
    ReflexWatch,
    is_reflex,
    judge_communication,
    judge_drift,
    judge_grasp,
    judge_reflex,
    judge_stop,
    window_speeds,
)
from dresscapture.robots.franka.validation_records import CHECKS, CheckResult, Criterion
from dresscapture.robots.franka.validation_report import (
    PairArm,
    Skipped,
    ValidationReport,
    newest_report,
    read_report,
    reference_facts,
    reports_folder,
    write_report,
)
from dresscapture.session.metadata import ClockOrigin, backend_warnings
from dresscapture.session.records import EndReason, RecordingStats
from dresscapture.session.summary import read_summary
from dresscapture.session.writer import SessionWriter
from tests.session_files import make_states, trial

#: The robot file's default Cartesian limits (FrankaConfig): m/s^2, m/s^3.
ACCELERATION, JERK = 2.0, 100.0
PAIR = (PairArm("left", "172.16.0.2"), PairArm("right", "172.16.1.2"))


# -- the stop law -----------------------------------------------------------------------------


def integrated_stop(speed: float, acceleration: float, jerk: float) -> tuple[float, float]:
    """The jerk-limited stop integrated in 1 us steps: the braking ramps up at ``jerk`` to at
    most ``acceleration``, and ramps out again so that it ends exactly at rest."""
    step = 1e-6
    v, a, x, t = speed, 0.0, 0.0, 0.0
    ramping_out = False
    while v > 0 and not (ramping_out and a >= 0):
        ramping_out = ramping_out or (a < 0 and v <= a * a / (2 * jerk))
        if ramping_out:
            j = jerk  # the braking ramps out, reaching zero with the speed
        elif a <= -acceleration:
            j, a = 0.0, -acceleration
        else:
            j = -jerk
        x += v * step + a * step**2 / 2 + j * step**3 / 6
        v += a * step + j * step**2 / 2
        a += j * step
        t += step
    return t, x


@pytest.mark.parametrize("speed", [0.01, 0.035, 0.1, 0.25])
def test_the_stop_law_matches_the_integrated_jerk_limited_stop(speed):
    a, j = ACCELERATION / math.sqrt(3), JERK / math.sqrt(3)
    duration, distance = stop_law(speed, a, j)
    t, x = integrated_stop(speed, a, j)
    # In 1 us steps the ramp-out starts up to a step late, and the speed's tail is flat (it
    # falls with the square of the time left): the integrated speed reaches zero up to about
    # 0.15 ms early, while the distance, which that tail hardly adds to, agrees to nanometres.
    assert duration == pytest.approx(t, abs=3e-4)
    assert distance == pytest.approx(x, abs=2e-8)


def test_the_cartesian_stop_gives_the_documented_distances_and_is_longest_along_an_axis():
    # docs/real-arms.md: along the diagonal, 18.1 mm in 0.145 s from 0.25 m/s, 3.5 mm in
    # 0.070 s from 0.1 m/s.
    for speed, distance, duration in ((0.25, 0.0181, 0.145), (0.1, 0.0035, 0.070)):
        diagonal = np.full(3, speed / math.sqrt(3))
        t, d = cartesian_stop(diagonal, max_acceleration=ACCELERATION, max_jerk=JERK)
        assert d == pytest.approx(distance, abs=5e-5) and t == pytest.approx(duration, abs=5e-4)
        _, along_x = cartesian_stop([speed, 0, 0], max_acceleration=ACCELERATION, max_jerk=JERK)
        assert along_x > d
    with pytest.raises(ValueError):
        cartesian_stop([0.1, 0.0], max_acceleration=ACCELERATION, max_jerk=JERK)


# -- the stop check ---------------------------------------------------------------------------


def stopped_move(speed: float, braking: float, *, overshoot: float = 0.0, settle: float = 0.4):
    """An end effector cruising along x at ``speed`` for 0.5 s, asked to stop at its last
    cruising state, then braking at a constant ``braking`` (m/s^2) to rest — ``overshoot`` m
    further it comes back to where braking ended — and resting for ``settle`` s; 1 kHz."""
    t_cruise = np.arange(0, 501) / 1000.0
    x = list(speed * t_cruise)
    brake = speed / braking
    t_brake = np.arange(1, math.ceil(brake * 1000) + 1) / 1000.0
    x += list(x[-1] + speed * t_brake - 0.5 * braking * np.minimum(t_brake, brake) ** 2)
    end = x[-1]
    x += [end + overshoot] * 3 + [end] * int(settle * 1000)  # an overshoot spike, then rest
    times = np.arange(len(x)) / 1000.0
    positions = np.zeros((len(x), 3))
    positions[:, 0] = x
    return times, positions, 500


def test_a_stop_within_the_law_passes_and_one_that_runs_on_fails():
    speed = 0.035
    law = cartesian_stop([speed, 0, 0], max_acceleration=ACCELERATION, max_jerk=JERK)[1]
    kwargs = {"planned_speed": speed, "max_acceleration": ACCELERATION, "max_jerk": JERK}
    times, positions, request = stopped_move(speed, braking=1.0)  # 0.6 mm
    good = judge_stop(0, times, positions, request, **kwargs)
    assert good.passed, good.lines()
    ran_on = next(c for c in good.criteria if c.quantity == "stop distance")
    assert ran_on.measured == pytest.approx(speed**2 / 2.0, abs=1e-4)
    assert ran_on.limit == pytest.approx(law + STOP_MARGIN)
    # Braking as hard, but running 3 mm past before coming back: over the allowed distance.
    times, positions, request = stopped_move(speed, braking=1.0, overshoot=0.003)
    over = judge_stop(0, times, positions, request, **kwargs)
    assert not over.passed and "do not replay at this speed cap" in over.message
    # A soft stop (0.1 m/s^2: 6 mm) fails too.
    times, positions, request = stopped_move(speed, braking=0.1)
    assert not judge_stop(0, times, positions, request, **kwargs).passed


def test_a_stop_from_too_low_a_speed_or_without_rest_fails():
    kwargs = {"max_acceleration": ACCELERATION, "max_jerk": JERK}
    times, positions, request = stopped_move(0.01, braking=1.0)
    slow = judge_stop(0, times, positions, request, planned_speed=0.035, **kwargs)
    assert not slow.passed and "the check is void" in slow.message
    # Still creeping at 10 mm/s after the stop: never at rest.
    times, positions, request = stopped_move(0.035, braking=1.0)
    positions[request:, 0] += 0.01 * (times[request:] - times[request])
    creeping = judge_stop(0, times, positions, request, planned_speed=0.035, **kwargs)
    assert not creeping.passed and "did not come to rest" in creeping.message


def test_the_stop_law_is_taken_in_the_base_frame():
    # Along world x at 35 mm/s; the base turned 45 deg about z splits it over two axes, whose
    # stop is shorter than one axis' (the per-axis limits).
    times, positions, request = stopped_move(0.035, braking=1.0)
    kwargs = {"planned_speed": 0.035, "max_acceleration": ACCELERATION, "max_jerk": JERK}
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    turned = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    straight = judge_stop(0, times, positions, request, **kwargs)
    rotated = judge_stop(0, times, positions, request, base_rotation=turned, **kwargs)
    law = {r: next(q.value for q in r.measured if q.name == "the stop law's distance")
           for r in (straight, rotated)}  # fmt: skip
    assert law[rotated] < law[straight]


# -- communication ----------------------------------------------------------------------------


def test_communication_passes_a_full_stream_and_fails_lost_cycles_or_a_low_success_rate():
    clocks = np.arange(10_000, 20_000)
    good = judge_communication(0, clocks, np.full(clocks.size, 0.99), 10.0)
    assert good.passed, good.lines()
    # Repeated states (the pairing waits for a newer one) count once.
    assert judge_communication(0, np.repeat(clocks, 2), None, 10.0).passed
    # A run of 25 missed states: longer than the robot itself tolerates.
    gap = np.concatenate([clocks[:5000], clocks[5025:]])
    lost = judge_communication(0, gap, None, 10.0)
    run = next(c for c in lost.criteria if c.quantity == "longest run of missed states")
    assert run.measured == 25 and run.limit == MAX_MISSED_RUN and not lost.passed
    assert "communication_test" in lost.message
    # libfranka's verdict: an average success rate under 0.95 fails.
    low = judge_communication(0, clocks, np.full(clocks.size, 0.93), 10.0)
    assert not low.passed
    # One state in ten lost, spread out (short runs): under the 95 % delivered.
    sparse = judge_communication(0, clocks[clocks % 10 != 0], None, 10.0)
    assert not sparse.passed
    # A stream that covered 2 of 10 s does not count.
    short = judge_communication(0, clocks[:2000], None, 10.0)
    assert not short.passed and "covered only 2.00 s" in short.message


def test_communication_without_a_success_rate_says_so():
    result = judge_communication(1, np.arange(5000), None, 5.0)
    assert result.passed and "reports no control command success rate" in result.message
    assert all("success rate" not in c.quantity for c in result.criteria)


# -- reflex -----------------------------------------------------------------------------------

HOLD = CollisionBehavior()
REFLEX = (
    "arm 'left' at 172.16.0.2 stopped: the robot said: libfranka: Move command aborted: motion "
    'aborted by reflex! ["cartesian_reflex"]. clear the area'
)


def push(peak: float, n: int = 2000) -> np.ndarray:
    """External wrenches rising to ``peak`` N along y."""
    wrench = np.zeros((n, 6))
    wrench[:, 1] = np.linspace(0.0, peak, n)
    return wrench


def test_a_reflex_seen_and_recovered_passes():
    watch = ReflexWatch(
        seconds=2.1, wrenches=push(21.0), fault=REFLEX, fault_arm=0, reflex_after=2.1
    )
    result = judge_reflex(0, watch, HOLD)
    assert result.passed, result.lines()
    # The same reflex judged for arm 2: it stopped arm 1, not the pushed one.
    wrong = judge_reflex(1, watch, HOLD)
    assert not wrong.passed and "stopped arm 1, not the pushed arm 2" in wrong.message
    force = next(q for q in result.measured if q.name == "peak external force")
    assert force.value == pytest.approx(21.0)


def test_no_reflex_fails_and_says_why():
    quiet = judge_reflex(0, ReflexWatch(seconds=10.0, wrenches=push(3.0)), HOLD)
    assert not quiet.passed and "no reflex seen within 10.0 s" in quiet.message
    assert "franky-sim" in quiet.message
    # Pushed over the hold threshold, and still no reflex: the thresholds are not in force.
    ignored = judge_reflex(0, ReflexWatch(seconds=10.0, wrenches=push(35.0)), HOLD)
    assert not ignored.passed and "may not be in force" in ignored.message
    # Stopped by something else.
    lost = "lost the connection to arm 'left' at 172.16.0.2 (no new state for 120 ms)"
    other = judge_reflex(
        0, ReflexWatch(seconds=1.0, fault=lost, fault_arm=0, reflex_after=1.0), HOLD
    )
    assert not other.passed and "not a reflex" in other.message
    # The reflex came, but the arm could not be recovered.
    stuck = ReflexWatch(
        seconds=1.0, fault=REFLEX, fault_arm=0, reflex_after=1.0, recovery_error="refused"
    )
    assert not judge_reflex(0, stuck, HOLD).passed
    assert is_reflex(REFLEX) and not is_reflex(lost)


# -- grasp ------------------------------------------------------------------------------------


def test_the_grasp_check_wants_an_empty_grasp_refused_a_garment_held_and_the_hand_open():
    normal = {"empty_accepted": False, "empty_width": 0.0002, "held": True,
              "held_width": 0.003, "opened": True, "min_width": 0.001}  # fmt: skip
    assert judge_grasp(0, **normal).passed
    accepted = judge_grasp(0, **{**normal, "empty_accepted": True})
    assert not accepted.passed and "a grasp on nothing was accepted" in accepted.message
    # franky-sim: nothing between the fingers, so the "garment" grasp closes on nothing too.
    empty = judge_grasp(0, **{**normal, "held": False, "held_width": 0.00024})
    assert not empty.passed and "did not hold" in empty.message
    assert not judge_grasp(0, **{**normal, "opened": False}).passed


# -- drift ------------------------------------------------------------------------------------


def test_a_still_arm_passes_the_drift_check_and_a_drifting_one_fails():
    rng = np.random.default_rng(0)
    times = np.arange(5000) / 1000.0
    still = 0.5 + rng.normal(scale=1e-5, size=(5000, 3))  # encoder noise, 10 um
    assert judge_drift(0, times, still, 5.0).passed
    # 2 mm/s for 5 s: slow enough for a keypoint, but 10 mm away.
    sinking = still.copy()
    sinking[:, 2] -= 0.002 * times
    sunk = judge_drift(0, times, sinking, 5.0)
    drift = next(c for c in sunk.criteria if c.quantity == "drift")
    assert drift.measured == pytest.approx(0.010, abs=1e-4) and drift.limit == MAX_DRIFT
    assert not sunk.passed and "drifted 10.0 mm" in sunk.message
    # A jolt: 1 mm in 50 ms (20 mm/s), within the distance but too fast.
    jolt = still.copy()
    jolt[2000:, 0] += np.clip((times[2000:] - 2.0) / 0.05, 0.0, 1.0) * 0.001
    jolted = judge_drift(0, times, jolt, 5.0)
    assert not jolted.passed
    assert not next(c for c in jolted.criteria if c.quantity == "peak drift speed").passed
    # Watched for 1 of 5 s: void.
    assert not judge_drift(0, times[:1000], still[:1000], 5.0).passed


def test_window_speeds_measure_over_the_window():
    times = np.arange(100) / 1000.0
    positions = np.zeros((100, 3))
    positions[:, 1] = 0.01 * times  # 10 mm/s
    speeds = window_speeds(times, positions, 0.02)
    assert speeds.size == 80 and np.allclose(speeds, 0.01)


# -- records and the report -------------------------------------------------------------------


def a_report(created: dt.datetime, *, passed: bool = True, arms=PAIR) -> ValidationReport:
    drift = 0.001 if passed else 0.02
    result = CheckResult(
        "drift", 1,
        (Criterion("drift", drift, "m", MAX_DRIFT, "max", "a choice"),),
        "measured",
    )  # fmt: skip
    return ValidationReport(
        created_at=created,
        robot_file="/lab/robots.json",
        arms=arms,
        library="franky-control 2.0.0",
        libfranka="0.21.2",
        results=(result,),
        skipped=(Skipped("grasp", 1, "no hand"), Skipped("reflex", None, "not asked for")),
        settings={"seconds": 10.0},
    )


def test_the_report_round_trips_through_its_json_file(tmp_path):
    now = dt.datetime(2025, 5, 1, 8, 12, 3, tzinfo=dt.UTC)
    report = a_report(now, passed=False)
    path = write_report(report, tmp_path)
    assert path.name == "validation-20250501T081203Z.json"
    data = json.loads(path.read_text())
    assert data["version"] == 1 and data["passed"] is False
    assert data["arms"][0] == {"name": "left", "host": "172.16.0.2"}
    assert data["results"][0]["criteria"][0]["source"] == "a choice"
    assert read_report(path) == report
    # Never over another report: one in the same second gets a suffix.
    assert write_report(report, tmp_path).name == "validation-20250501T081203Z-2.json"
    # A file whose verdict does not follow from its values is refused.
    data["passed"] = True
    path.write_text(json.dumps(data))
    with pytest.raises(BackendError, match="passed"):
        read_report(path)


def test_a_check_result_with_a_missing_value_fails():
    unmeasured = Criterion("peak drift speed", None, "m/s", 0.005, "max", "a choice")
    assert not unmeasured.passed and "not measured" in unmeasured.describe()
    assert not CheckResult("drift", 0, (), "no criteria").passed
    with pytest.raises(ValueError):
        CheckResult("teleport", 0, (), "unknown check")


def test_the_newest_report_of_the_pair_is_named_and_an_old_or_failed_one_warned(tmp_path):
    folder = tmp_path / "robot-reports"
    now = dt.datetime(2025, 5, 2, 9, 0, 0, tzinfo=dt.UTC)
    facts = reference_facts(folder, PAIR, now)
    assert facts["validation.report"] == ""
    assert "no validation report" in facts["validation.warning"]

    older = write_report(a_report(now - dt.timedelta(hours=30)), folder)
    newer = write_report(a_report(now - dt.timedelta(hours=2)), folder)
    other_pair = (PairArm("left", "10.0.0.2"), PairArm("right", "10.0.1.2"))
    write_report(a_report(now - dt.timedelta(hours=1), arms=other_pair), folder)
    (folder / "validation-20250502T085900Z.json").write_text("{not json")  # newest, unreadable
    reference = newest_report(folder, PAIR)
    assert reference is not None and reference.path == newer and reference.passed
    facts = reference_facts(folder, PAIR, now)
    assert facts["validation.report"] == str(newer) and facts["validation.passed"] == "true"
    assert facts["validation.age_h"] == "2.0" and "validation.warning" not in facts

    newer.unlink()  # the newest left is 30 h old
    facts = reference_facts(folder, PAIR, now)
    assert facts["validation.report"] == str(older)
    assert "30 h old" in facts["validation.warning"]  # MAX_AGE: 24 h

    failed = write_report(a_report(now - dt.timedelta(minutes=5), passed=False), folder)
    facts = reference_facts(folder, PAIR, now)
    assert facts["validation.report"] == str(failed) and facts["validation.passed"] == "false"
    assert "it failed (drift, arm 2)" in facts["validation.warning"]


def test_a_real_pair_session_records_the_newest_report_and_logs_its_warning(tmp_path, caplog):
    arms = tuple(FrankaArmConfig(name=a.name, host=a.host) for a in PAIR)
    backend = FrankaBackend(FrankaConfig(arms=arms))
    assert not any(k.startswith("validation.") for k in backend.info.extra)  # no robot file
    backend.reports = reports_folder(tmp_path / "robots.json")
    assert backend.reports == tmp_path / "robot-reports"
    stale = dt.datetime.now(dt.UTC) - dt.timedelta(hours=25)
    written = write_report(a_report(stale), backend.reports)

    path = tmp_path / "s.mcap"
    with caplog.at_level(logging.WARNING):
        writer = SessionWriter(
            path, session_id="s", trial=trial(), backend=backend.info,
            origin=ClockOrigin(backend_time=0.0, unix_ns=time.time_ns()),
        )  # fmt: skip
    states = make_states(50)
    for state in states:
        writer.write_state(state)
    writer.close(
        RecordingStats(ended=EndReason.COMPLETED, message="", samples=50, dropped_queue=0,
                       missing_cycles=0, max_gap=writer.max_gap, duration=0.049, writer_cpu=0.0)
    )  # fmt: skip
    recorded = read_summary(path).backend
    assert recorded["extra_validation.report"] == str(written)
    assert recorded["extra_validation.passed"] == "true"
    assert "25 h old" in recorded["extra_validation.warning"]
    assert backend_warnings(recorded) == [recorded["extra_validation.warning"]]
    assert any("25 h old" in r.getMessage() for r in caplog.records)


# -- the command line -------------------------------------------------------------------------


def test_the_command_names_the_checks_and_takes_only_or_skip():
    assert VALIDATION_CHECKS == CHECKS
    parser = build_parser()
    args = parser.parse_args(["robot", "validate", "--only", "stop", "grasp", "--seconds", "2"])
    assert args.only == ["stop", "grasp"] and args.seconds == 2.0 and args.out is None
    args = parser.parse_args(["robot", "validate", "--skip", "reflex"])
    assert args.skip == ["reflex"] and args.only is None
    for wrong in (["--only", "teleport"], ["--only", "stop", "--skip", "reflex"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["robot", "validate", *wrong])
