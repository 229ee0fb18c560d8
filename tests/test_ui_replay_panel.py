"""The replay page on the MuJoCo twin: preview over the demonstrations, then a replay the
operator stops with Esc — the arms halt, the page says so and the trial's session records it."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore, QtGui

from dresscapture.metrics import as_percent
from dresscapture.policy import BimanualPolicy
from dresscapture.robots.base import Mode
from dresscapture.session.reader import read_session
from dresscapture.session.records import EndReason, Garment, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.sim.backend import SimBackend, SimConfig
from dresscapture.synthetic import synthetic_demonstrations
from ui import style
from ui.pages.replay.replay_panel import ReplayPanel
from ui.workers.replay_runner import ReplayRunner

DEMOS = synthetic_demonstrations((125.0, 135.0, 145.0), seed=2)


@pytest.fixture(scope="module")
def policy():
    return BimanualPolicy.train(DEMOS, seed=0)


@pytest.fixture
def panel(qtbot, tmp_path, policy):
    style.configure_pyqtgraph()
    # Paced at real time, as the app runs the twin: the replay takes its planned seconds, so a
    # stop 0.3 s into it lands while it runs however fast or busy the machine is.
    robot = SimBackend(SimConfig.posture(135.0, realtime=True, seed=0))
    robot.connect()
    store = SessionStore(tmp_path)
    trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.45), kind="replay")
    widget = ReplayPanel(ReplayRunner(robot, policy, DEMOS, lambda: None, store, lambda: trial))
    qtbot.addWidget(widget)
    widget.resize(1400, 900)
    widget.show()
    yield widget
    widget.stop()
    widget.wait()
    robot.close()


def _key(panel, key):
    event = QtGui.QKeyEvent(QtCore.QEvent.Type.KeyPress, key, QtCore.Qt.KeyboardModifier.NoModifier)
    return panel.handle_key(event)


def test_preview_then_esc_stops_the_replay_and_the_session_says_so(qtbot, panel):
    assert not _key(panel, QtCore.Qt.Key.Key_Escape)  # nothing runs: the key is not taken
    preview = panel.make_preview()
    assert preview is not None and preview.path.n_arms == 2
    assert panel.plots.demo_counts == [len(DEMOS)] * 5  # the path drawn over every demo
    x, _ = panel.plots.mean_curves[0].getData()
    np.testing.assert_allclose(x, np.rad2deg(preview.path.spherical[0, :, 2]))
    assert panel.posture.text().startswith("previewed for ψ = 135.")

    robot = panel.runner.backend
    with qtbot.waitSignal(panel.finished, timeout=120_000) as finished:
        panel.run_button.click()
        assert panel.stop_button.isEnabled() and not panel.run_button.isEnabled()
        qtbot.waitUntil(lambda: panel.state.text().startswith("replaying"), timeout=60_000)
        # "replaying" comes with the plan, before the motions start; Esc lands once the arms
        # have followed the path for 0.3 s of the twin's clock (a stop before they start
        # means they never do, and the session would hold no motion).
        qtbot.waitUntil(lambda: robot.mode is Mode.FOLLOW, timeout=60_000)
        began = robot.read_state().time
        qtbot.waitUntil(lambda: robot.read_state().time >= began + 0.3, timeout=60_000)
        assert _key(panel, QtCore.Qt.Key.Key_Escape)
    trial = finished.args[0]
    assert trial.replay.reason.value == "stopped"  # the replay's own end reason
    assert panel.state.text() == f"stopped: {trial.replay.message}"
    assert panel.effectiveness.text() == as_percent(trial.effectiveness)  # measured anyway
    assert not panel.stop_button.isEnabled() and panel.run_button.isEnabled()
    session = read_session(panel.runner.store.path_of(trial.session_id))
    assert session.summary.ended is EndReason.STOPPED
    assert session.summary.trial.kind == "replay" and len(session.arms[0]) > 0


def test_re_planning_online_is_a_checkbox_and_esc_stops_it_with_its_session(qtbot, panel):
    assert panel.replan.isEnabled() and not panel.replan.isChecked()
    panel.replan.setChecked(True)
    robot = panel.runner.backend
    with qtbot.waitSignal(panel.finished, timeout=120_000) as finished:
        panel.run_button.click()
        assert not panel.replan.isEnabled()  # not while it runs
        qtbot.waitUntil(lambda: panel.state.text().startswith("dressing"), timeout=60_000)
        began = robot.read_state().time
        qtbot.waitUntil(lambda: robot.read_state().time >= began + 0.3, timeout=60_000)
        assert robot.mode is Mode.GUIDING  # the follower guides the arms target by target
        assert _key(panel, QtCore.Qt.Key.Key_Escape)
    trial = finished.args[0]
    assert trial.replay is None and trial.replanned.stopped
    assert panel.state.text() == "stopped: by the operator"
    assert panel.effectiveness.text() == as_percent(trial.effectiveness)  # measured anyway
    assert "largest distance from the re-planned path" in panel.result_text.text()
    assert robot.mode is Mode.HOLD  # halted where they were
    assert trial.measured_spherical.shape[0] == 2 and trial.measured_spherical.shape[1] > 50
    session = read_session(panel.runner.store.path_of(trial.session_id))
    assert session.summary.ended is EndReason.STOPPED and session.summary.trial.kind == "replay"
    entry = panel.runner.store.entry(trial.session_id)
    assert "re-planned on the twin" in entry.notes
    assert entry.effectiveness == pytest.approx(trial.effectiveness)
    panel.set_runner(None)  # no twin, nothing to track: the box goes off
    assert not panel.replan.isEnabled() and not panel.replan.isChecked()
