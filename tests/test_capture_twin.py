"""Recording from the MuJoCo twin with its scripted expert, through `dresscapture record`."""

from __future__ import annotations

import numpy as np
import pytest

from dresscapture.cli import main
from dresscapture.session.annotations import load_annotation
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason


def _record(tmp_path, capsys, *extra):
    status = main(["record", "--backend", "sim", "--store", str(tmp_path), "--no-progress", *extra])
    out, err = capsys.readouterr()
    (path,) = tmp_path.glob("*.mcap")
    return status, out, err, path


def test_the_twin_records_garment_states_and_the_touched_keypoints(tmp_path, capsys):
    status, out, err, path = _record(tmp_path, capsys, "--duration", "6", "--garment", "loose")
    assert status == 0, err
    session = read_session(path)
    summary = session.summary
    assert summary.backend["kind"] == "sim" and summary.backend["control_rate_hz"] == "500.0"
    assert summary.trial.garment.kind == "loose"
    assert summary.trial.garment.armscye_circumference == pytest.approx(0.55)
    assert summary.stats is not None and summary.stats.dropped == 0
    assert summary.stats.max_gap == pytest.approx(0.002, abs=1e-9), "every 2 ms twin cycle"
    assert session.garment_times.size > 10 and session.garment_armscye[0].shape == (24, 3)
    assert np.all(np.diff(session.garment_times) > 0)
    assert session.garment_times[0] >= session.arms[0].time[0]
    assert "stopped by --duration" in out


@pytest.mark.full
def test_a_whole_twin_demonstration_is_recorded_and_measured(tmp_path, capsys):
    status, out, err, path = _record(tmp_path, capsys, "--seed", "3")
    assert status == 0, err
    session = read_session(path)
    summary = session.summary
    assert summary.ended is EndReason.COMPLETED and summary.keypoints is not None
    kinds = [e.kind for e in session.events]
    for kind in ("keypoints_set", "demonstration_start", "demonstration_end"):
        assert kind in kinds
    start, end = session.demonstration_span()
    times = session.arms[0].time
    phi = summary.keypoints.frame.to_spherical(
        session.arms[0].ee_position[(times >= start) & (times <= end)]
    )[:, 2]
    assert phi[0] > 0.5 and phi[-1] < -0.5, "arm 0 swept from the wrist side to the shoulder side"
    annotation = load_annotation(path)
    assert annotation.effectiveness_source == "measured"
    assert np.isfinite(annotation.effectiveness) and "effectiveness" in out


def _twin_recording(tmp_path, keypoints=None):
    from dresscapture.capture import Recorder
    from dresscapture.robots.base import Mode
    from dresscapture.session.records import Garment, TrialInfo
    from dresscapture.session.store import SessionStore
    from dresscapture.sim.backend import SimBackend, SimConfig

    robot = SimBackend(SimConfig.posture(135.0, realtime=False, seed=0))
    robot.connect()
    robot.set_mode(Mode.GUIDING)
    trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.45))
    return robot, Recorder(robot, SessionStore(tmp_path), trial=trial, keypoints=keypoints)


def test_reusing_keypoints_needs_keypoints(tmp_path):
    from dresscapture.capture.twin import record_twin_demonstration
    from dresscapture.errors import BackendError

    robot, recorder = _twin_recording(tmp_path)
    try:
        with recorder, pytest.raises(BackendError, match="no keypoints to reuse"):
            record_twin_demonstration(robot, recorder, seed=0, touch=False)
    finally:
        robot.close()


def test_stopping_the_recording_ends_the_procedure_and_keeps_the_samples(tmp_path):
    import threading

    from dresscapture.capture.twin import Phase, record_twin_demonstration

    robot, recorder = _twin_recording(tmp_path)
    phases: list[Phase] = []

    def operator_stops() -> None:
        while recorder.status().samples < 1000:
            threading.Event().wait(0.01)
        recorder.stop(EndReason.STOPPED, "stopped by the operator")

    try:
        recorder.start()
        stopper = threading.Thread(target=operator_stops)
        stopper.start()
        measured = record_twin_demonstration(robot, recorder, seed=0, on_phase=phases.append)
        stopper.join()
    finally:
        robot.close()
    assert measured is None and phases == [Phase.TOUCH]
    session = read_session(recorder.path)
    assert session.summary.ended is EndReason.STOPPED
    assert len(session.arms[0]) == session.summary.stats.samples >= 1000
    assert load_annotation(recorder.path).effectiveness is None
