"""The record page on a real backend (the synthetic one): teleoperate, capture keypoints with K,
watch the live curves, stop with Space; refused keypoints and discards reach the session."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore

from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
from dresscapture.session.reader import read_session
from dresscapture.session.store import SessionStore
from ui import style
from ui.pages.record.record_page import RecordPage


@pytest.fixture
def page(qtbot, tmp_path):
    style.configure_pyqtgraph()
    backend = SyntheticBackend(SyntheticConfig(seed=4))
    backend.connect()
    widget = RecordPage()
    qtbot.addWidget(widget)
    widget.resize(1400, 900)
    widget.show()
    widget.set_context(backend, SessionStore(tmp_path / "store"))
    yield widget
    widget.shutdown()
    backend.close()


def _key(qtbot, page, key, hold_s=0.0):
    qtbot.keyPress(page, key)
    if hold_s:
        qtbot.wait(int(hold_s * 1000))
    qtbot.keyRelease(page, key)


def _press(page, key, kind=QtCore.QEvent.Type.KeyPress):
    from PySide6 import QtGui

    event = QtGui.QKeyEvent(kind, key, QtCore.Qt.KeyboardModifier.NoModifier)
    return page.handle_key(event)


def test_teleoperate_capture_keypoints_and_stop(qtbot, page):
    page.panel.teleop.setChecked(True)
    with qtbot.waitSignal(page.link.started, timeout=20_000):
        assert _press(page, QtCore.Qt.Key.Key_R)  # the start key
    assert page.teleop is not None
    positions = []

    def move(key, seconds):
        _press(page, key)
        qtbot.wait(int(seconds * 1000))
        _press(page, key, QtCore.QEvent.Type.KeyRelease)
        qtbot.wait(300)

    # Touch three points that make a bent arm: forward, then left, then up-and-back.
    for key in (QtCore.Qt.Key.Key_Up, QtCore.Qt.Key.Key_Left, QtCore.Qt.Key.Key_PageUp):
        move(key, 0.8)
        assert _press(page, QtCore.Qt.Key.Key_K)
        positions.append(page.backend.read_state().arms[0].ee_position.copy())
    assert page.wizard.frame is not None, page.wizard.message.text()
    assert page.keypoints is not None
    np.testing.assert_allclose(page.keypoints.elbow.position, positions[1], atol=5e-3)
    assert np.linalg.norm(positions[1] - positions[0]) > 0.02  # the arm really moved

    qtbot.waitUntil(lambda: min(page.live.point_counts()) > 200, timeout=10_000)
    with qtbot.waitSignal(page.recorded, timeout=20_000) as recorded:
        assert _press(page, QtCore.Qt.Key.Key_Space)  # the stop key
    result = recorded.args[0]
    session = read_session(result.path)
    assert len(session.arms[0]) == result.stats.samples
    assert session.summary.keypoints is not None
    assert "stop_button" in {e.kind for e in session.events}
    assert page.panel.start_button.isEnabled()


def test_discard_marks_the_session_and_rerecord_starts_again(qtbot, page):
    page.panel.teleop.setChecked(True)
    with qtbot.waitSignal(page.link.started, timeout=20_000):
        page.panel.start_button.click()
    first = page.link.recorder.session_id
    with qtbot.waitSignal(page.link.started, timeout=30_000) as again:
        page.panel.rerecord_button.click()
    assert again.args[0] != first
    assert not page.store.entry(first).kept  # the re-recorded trial was discarded
    with qtbot.waitSignal(page.recorded, timeout=20_000):
        page.panel.discard_button.click()
    assert not page.store.entry(again.args[0]).kept


def test_g_works_the_teleoperated_grippers_and_the_recording_notes_it(qtbot, page):
    page.panel.teleop.setChecked(True)
    with qtbot.waitSignal(page.link.started, timeout=20_000):
        page.panel.start_button.click()
    assert page.grippers.holding == {0: True, 1: True}  # grasped before the recording
    with qtbot.waitSignal(
        page.grippers.changed, timeout=10_000, check_params_cb=lambda t: "…" not in t
    ):
        assert _press(page, QtCore.Qt.Key.Key_G)
    assert page.panel.phase.text() == "arm 1 released; arm 2 released"
    assert page.grippers.holding == {0: False, 1: False}
    assert _press(page, QtCore.Qt.Key.Key_2)  # arm 2 only
    with qtbot.waitSignal(
        page.grippers.changed, timeout=10_000, check_params_cb=lambda t: "…" not in t
    ):
        assert _press(page, QtCore.Qt.Key.Key_G)
    assert page.panel.phase.text() == "arm 2 holds the garment"
    qtbot.waitUntil(
        lambda: (
            page.backend.read_state().arms[0].gripper_width
            > page.backend.read_state().arms[1].gripper_width + 0.01
        ),
        timeout=10_000,
    )  # arm 1 stays open, arm 2 closed on the cloth
    with qtbot.waitSignal(page.recorded, timeout=20_000) as recorded:
        page.panel.stop_button.click()
    notes = [e.message for e in read_session(recorded.args[0].path).events if e.kind == "note"]
    assert "arm 1 released; arm 2 released" in notes and "arm 2 holds the garment" in notes
