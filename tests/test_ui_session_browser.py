"""The session browser on a real store: list with filters, open curves, annotate, discard."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dresscapture.capture import Recorder
from dresscapture.robots.base import Mode
from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
from dresscapture.robots.synthetic_driver import SyntheticDresser, synthetic_posture
from dresscapture.session.annotations import load_annotation
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.reader import read_session
from dresscapture.session.records import Garment, TrialInfo
from dresscapture.session.store import SessionStore
from ui import style
from ui.pages.sessions.session_browser import SessionBrowser


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A store with one short synthetic recording (tight; keypoints given, arms guided by the
    synthetic dresser's sweep) and one truncated copy of it."""
    store = SessionStore(tmp_path_factory.mktemp("store"))
    trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.45), operator="test")
    posture = synthetic_posture(1)
    keypoints = KeypointSet.from_points(*posture, "scripted")
    with SyntheticBackend(SyntheticConfig(seed=1)) as robot:
        robot.set_mode(Mode.GUIDING)
        with Recorder(robot, store, trial=trial, keypoints=keypoints) as recorder:
            dresser = SyntheticDresser(*posture)
            start = robot.read_state().time
            while robot.read_state().time - start < 1.5:
                s = min(1.0, (robot.read_state().time - start) / 1.5)
                path = dresser.path(s)[0]
                robot.guide({0: path[0], 1: path[1]})
                time.sleep(0.01)
    result = recorder.result
    broken = store.root / "20000101T000000Z-broken.mcap"
    data = result.path.read_bytes()
    broken.write_bytes(data[: len(data) // 3])
    return store, result


@pytest.fixture
def browser(qtbot, recorded):
    style.configure_pyqtgraph()
    store, _ = recorded
    widget = SessionBrowser(store, operator="tester")
    qtbot.addWidget(widget)
    widget.resize(1300, 800)
    widget.show()
    yield widget
    widget.wait()


def _listed(qtbot, browser):
    with qtbot.waitSignal(browser.listed, timeout=20_000) as listed:
        browser.refresh()
    return listed.args[0]


def test_lists_sessions_and_names_broken_files(qtbot, browser, recorded):
    _, result = recorded
    assert _listed(qtbot, browser) == 1
    assert browser.model.rowCount() == 2  # the session and the broken file
    texts = [browser.model.index(r, 0).data() for r in range(2)]
    assert result.session_id in texts and "20000101T000000Z-broken.mcap" in texts
    assert "1 broken" in browser.count.text()

    browser.garment.setCurrentIndex(browser.garment.findData("loose"))
    qtbot.waitUntil(lambda: browser.count.text().startswith("0 sessions"), timeout=20_000)
    browser.garment.setCurrentIndex(browser.garment.findData("tight"))
    qtbot.waitUntil(lambda: browser.count.text().startswith("1 sessions"), timeout=20_000)
    browser.psi_min.setValue(np.rad2deg(result.keypoints.psi) + 1.0)
    assert _listed(qtbot, browser) == 0


def test_open_shows_every_sample_and_the_cursor_reads_values(qtbot, browser, recorded):
    _, result = recorded
    _listed(qtbot, browser)
    with qtbot.waitSignal(browser.opened, timeout=20_000):
        assert browser.select(result.session_id)
    session = read_session(result.path)
    n = len(session.arms[0])
    assert browser.curves.point_counts() == [n] * 6
    t_end = session.arms[0].time[-1] - session.arms[0].time[0]
    browser.curves.set_cursor(t_end / 2)
    frame = result.keypoints.frame
    index = int(np.searchsorted(session.arms[0].time - session.arms[0].time[0], t_end / 2))
    expected = frame.to_spherical(session.arms[1].ee_position[index])
    np.testing.assert_allclose(browser.curves.values_at(t_end / 2)[1], expected)
    assert f"t = {t_end / 2:.2f} s" in browser.curves.readout.text()


def test_annotate_discard_and_restore_go_to_the_store(qtbot, browser, recorded):
    store, result = recorded
    _listed(qtbot, browser)
    with qtbot.waitSignal(browser.opened, timeout=20_000):
        browser.select(result.session_id)
    form = browser.annotation
    form.outcome.setCurrentIndex(form.outcome.findData("partial"))
    form.effectiveness.setValue(71.5)
    form.notes.setPlainText("sleeve caught at the elbow")
    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.save_button.click()
    entry = store.entry(result.session_id)
    assert entry.outcome == "partial" and entry.effectiveness == pytest.approx(0.715)
    assert entry.notes == "sleeve caught at the elbow"
    assert browser.selected_entry().effectiveness == pytest.approx(0.715)

    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.discard_button.click()
    assert not store.entry(result.session_id).kept
    assert form.restore_button.isEnabled() and not form.discard_button.isEnabled()
    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.restore_button.click()
    assert store.entry(result.session_id).kept


def test_a_measured_effectiveness_stays_measured_when_other_fields_are_saved(
    qtbot, browser, recorded
):
    store, result = recorded
    store.annotate(result.session_id, effectiveness=0.87654, effectiveness_source="measured")
    _listed(qtbot, browser)
    with qtbot.waitSignal(browser.opened, timeout=20_000):
        browser.select(result.session_id)
    form = browser.annotation
    assert form.effectiveness.text() == "87.7 %" and form.source.text() == "measured by the twin"
    form.notes.setPlainText("garment settled well")
    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.save_button.click()
    annotation = load_annotation(result.path)
    assert annotation.effectiveness == 0.87654 and annotation.effectiveness_source == "measured"
    assert annotation.notes == "garment settled well"
    assert form.source.text() == "measured by the twin"

    form.effectiveness.setValue(80.0)  # the operator corrects it: now typed
    with qtbot.waitSignal(browser.listed, timeout=20_000):
        form.save_button.click()
    annotation = load_annotation(result.path)
    assert annotation.effectiveness == pytest.approx(0.80)
    assert (
        annotation.effectiveness_source == "typed" and form.source.text() == "typed by an operator"
    )


def test_a_file_cut_by_a_crash_is_recovered_into_a_new_session(qtbot, browser, recorded):
    store, _ = recorded
    broken = "20000101T000000Z-broken.mcap"  # the first third of a real recording
    _listed(qtbot, browser)
    browser.select(broken)
    form = browser.annotation
    assert form.recover_button.isVisible() and not form.save_button.isEnabled()
    assert form.state.text().startswith("broken: ")
    with qtbot.waitSignal(browser.listed, timeout=30_000):
        form.recover_button.click()
    assert browser.notice.text().startswith(f"Recovered: {broken} -> ")
    recovered = store.root / "20000101T000000Z-broken-recovered.mcap"
    session = read_session(recovered)
    assert session.summary.recovery is not None and len(session.arms[0]) > 0
    entries = {e.file: e for e in store.entries()}
    assert entries[broken].discarded  # left out of training, still on disk
    assert entries[recovered.name].broken is None
    assert browser.selected_entry().file == recovered.name  # the new session is shown
    qtbot.waitUntil(
        lambda: browser.curves.point_counts()[0] == len(session.arms[0]), timeout=20_000
    )
    assert (
        browser.model.index(browser.model.row_of(recovered.name), 0).data().endswith("(recovered)")
    )
