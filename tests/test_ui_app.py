"""The whole app on the MuJoCo twin: keypoints, an expert demonstration, annotation, retraining,
replay — asserting on what the widgets show."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from dresscapture.capture import Recorder
from dresscapture.capture.twin import Phase, record_twin_demonstration
from dresscapture.metrics import as_percent
from dresscapture.robots.base import Mode
from dresscapture.session.annotations import load_annotation
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.reader import read_session
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.sim.backend import SimBackend, SimConfig
from ui.app import make_application
from ui.backends import BackendChoice
from ui.main_window import AppConfig, MainWindow

TIGHT = Garment(kind="tight", armscye_circumference=0.45)


@pytest.fixture(scope="module")
def twin_store(tmp_path_factory):
    """A store with two expert demonstrations recorded on the twin at other elbow angles (the
    subject's keypoints given, not touched, to keep the suite short)."""
    store = SessionStore(tmp_path_factory.mktemp("twin-store"))
    for seed, psi in ((1, 124.0), (2, 146.0)):
        with SimBackend(SimConfig.posture(psi, realtime=False, seed=seed)) as robot:
            robot.set_mode(Mode.GUIDING)
            keypoints = KeypointSet.from_points(*robot.subject_keypoints(), "scripted")
            recorder = Recorder(robot, store, trial=TrialInfo(garment=TIGHT), keypoints=keypoints)
            phases: list[Phase] = []
            with recorder:
                measured = record_twin_demonstration(
                    robot, recorder, seed=seed, touch=False, timeout=300, on_phase=phases.append
                )
            assert measured is not None and not measured.fell_off
            assert phases == [Phase.APPROACH, Phase.GRASP, Phase.DRESS, Phase.SETTLE, Phase.MEASURE]
    return store


@pytest.fixture(autouse=True)
def _restore_switch_interval():
    """The app shortens the interpreter's thread switch interval; later tests get theirs back."""
    before = sys.getswitchinterval()
    yield
    sys.setswitchinterval(before)


def _wait(qtbot, condition, timeout_s):
    qtbot.waitUntil(condition, timeout=int(timeout_s * 1000))


def test_the_whole_loop_on_the_twin(qtbot, twin_store):
    make_application()
    window = MainWindow(
        AppConfig(
            backend=BackendChoice(kind="sim", psi_deg=135.0, realtime=False), store=twin_store.root
        )
    )
    qtbot.addWidget(window)
    window.show()
    window.start()
    _wait(qtbot, lambda: window.backend is not None, 60)
    assert window.status.connection.text() == "● MuJoCo twin connected"
    record = window.record
    _wait(qtbot, lambda: record.scene.frames_shown >= 2, 60)  # the twin is drawn
    record.scene.hide()  # from here on the physics gets the CPU the renderer would take

    # Record: the expert touches the keypoints (the recorder confirms them), then dresses.
    record.panel.expert.setChecked(True)
    with qtbot.waitSignal(record.recorded, timeout=300_000) as recorded:
        record.panel.start_button.click()
    result = recorded.args[0]
    assert not window.errors.isVisible(), window.errors.message
    session = read_session(result.path)
    keypoints = session.summary.keypoints
    assert keypoints is not None and keypoints.wrist.method == "end_effector"
    assert record.wizard.psi_label.text() == f"ψ = {np.rad2deg(keypoints.psi):.1f}°"
    assert abs(np.rad2deg(keypoints.psi) - 135.0) < 3.0  # touched, not given: a few mm off
    # The same procedure as `dresscapture record --backend sim`: the twin measured the trial.
    measured = load_annotation(result.path)
    assert measured.effectiveness_source == "measured" and np.isfinite(measured.effectiveness)
    assert record.panel.phase.text().endswith(f"{as_percent(measured.effectiveness)} (measured)")
    assert result.stats.ended.value == "completed"
    counts = record.live.point_counts()
    assert len(set(counts)) == 1 and 1000 < counts[0] <= record.live.buffer.capacity
    assert counts[0] == min(record.live.buffer.total, record.live.buffer.capacity)

    # Sessions: the new trial's curves hold every recorded sample; annotate it.
    window.tabs.setCurrentWidget(window.sessions)
    browser = window.sessions
    _wait(qtbot, lambda: browser.model.row_of(result.session_id) is not None, 20)
    with qtbot.waitSignal(browser.opened, timeout=20_000):
        browser.select(result.session_id)
    assert browser.curves.point_counts() == [len(session.arms[0])] * 6
    form = browser.annotation
    form.outcome.setCurrentIndex(form.outcome.findData("success"))
    form.notes.setPlainText("expert demonstration, recorded in the app")
    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.save_button.click()
    entry = twin_store.entry(result.session_id)
    assert entry.outcome == "success" and entry.notes.startswith("expert demonstration")

    # Training: one click; one BIC point per K tried, the chosen K marked.
    window.tabs.setCurrentWidget(window.training)
    panel = window.training
    panel.held_out.setChecked(False)
    with qtbot.waitSignal(panel.policy_changed, timeout=300_000) as trained:
        panel.train_button.click()
    outcome = trained.args[0]
    assert outcome.path is not None and outcome.path.is_file()
    names = {d.name for d in outcome.policy.report.demonstrations}
    assert result.session_id in names and len(names) == 3
    for model, curve, line in zip(
        outcome.policy.report.models, panel.bic.bic_curves, panel.bic.chosen_lines, strict=True
    ):
        ks, _ = curve.getData()
        assert list(ks) == sorted(model.bic)
        assert line.value() == model.chosen_k

    # Replay: preview over the demonstrations, run both arms, see the measured effectiveness.
    window.tabs.setCurrentWidget(window.replay)
    replay = window.replay
    replay.scene.hide()
    _wait(qtbot, lambda: replay.run_button.isEnabled(), 10)
    replay.dual.setChecked(True)
    replay.speed.setValue(0.2)  # m/s, under the 0.25 m/s hard maximum: a shorter run
    preview = replay.make_preview()
    assert preview is not None and preview.path.n_arms == 2
    assert len(replay.plots.mean_curves) == 5
    with qtbot.waitSignal(replay.finished, timeout=300_000) as finished:
        replay.run_button.click()
        assert replay.stop_button.isEnabled()
    trial = finished.args[0]
    assert not window.errors.isVisible(), window.errors.message
    assert trial.effectiveness is not None and np.isfinite(trial.effectiveness)
    assert replay.effectiveness.text() == as_percent(trial.effectiveness)
    assert trial.replay.peak_speed.max() <= preview.speed_cap
    # ... and written into the trial's session, which the browser lists as a replay.
    entry = twin_store.entry(trial.session_id)
    assert entry.trial_kind == "replay" and entry.effectiveness == pytest.approx(
        trial.effectiveness
    )
    assert read_session(twin_store.path_of(trial.session_id)).summary.stats.samples > 0
    window.close()
    assert window.backend is None
