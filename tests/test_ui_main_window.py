"""The main window: the backend is chosen in the window, not while something records; closing
it mid-recording loses nothing."""

from __future__ import annotations

import dataclasses
import json
import sys

import pytest

from dresscapture.session.reader import read_session
from ui.app import make_application
from ui.backends import BackendChoice
from ui.main_window import AppConfig, MainWindow


@pytest.fixture
def window(qtbot, tmp_path):
    """The window on the synthetic backend (``ui.backends.make_backend`` builds it), connected."""
    before = sys.getswitchinterval()
    make_application()
    config = AppConfig(
        backend=BackendChoice(kind="synthetic"), store=tmp_path, warm_up_training=False
    )
    widget = MainWindow(config)
    qtbot.addWidget(widget)
    widget.show()
    widget.start()
    qtbot.waitUntil(lambda: widget.backend is not None, timeout=30_000)
    yield widget
    widget.close()
    sys.setswitchinterval(before)


@pytest.fixture
def reflex_at_once(monkeypatch):
    """The window's synthetic pair stops with a simulated reflex 0.2 s after connecting."""
    from dresscapture.robots.synthetic import SyntheticBackend, SyntheticConfig
    from ui import backends

    monkeypatch.setattr(
        backends, "make_backend", lambda choice: SyntheticBackend(SyntheticConfig(fail_after=0.2))
    )


def _choose(window, kind):
    choice = window.status.choice
    index = choice.findData(kind)
    choice.setCurrentIndex(index)
    choice.activated.emit(index)  # as a click on the item does


def test_the_backend_chooser_connects_the_twin(qtbot, window):
    assert window.status.choice.currentData() == "synthetic"
    assert window.status.connection.text() == "● synthetic connected"
    assert window.record.scene.frames_shown == 0  # the synthetic backend has no 3-D view
    _choose(window, "sim")
    qtbot.waitUntil(
        lambda: window.backend is not None and window.backend.info.kind == "sim", timeout=60_000
    )
    assert window.status.connection.text() == "● MuJoCo twin connected"
    assert window.config.backend.kind == "sim"
    qtbot.waitUntil(lambda: window.record.scene.frames_shown >= 1, timeout=60_000)


def test_the_backend_stays_while_recording(qtbot, window):
    window.record.panel.teleop.setChecked(True)
    with qtbot.waitSignal(window.record.link.started, timeout=30_000):
        window.record.panel.start_button.click()
    backend = window.backend
    _choose(window, "sim")
    assert window.backend is backend and window.record.link.recording
    assert window.status.choice.currentData() == "synthetic"  # the choice went back
    assert window.errors.isVisible()
    assert "Stop the recording" in window.errors.message


def test_closing_mid_recording_keeps_every_sample(qtbot, window):
    window.record.panel.teleop.setChecked(True)
    with qtbot.waitSignal(window.record.link.started, timeout=30_000):
        window.record.panel.start_button.click()
    qtbot.waitUntil(
        lambda: (window.record.link.recorder.status().written or 0) > 500, timeout=30_000
    )
    path = window.record.link.recorder.path
    window.close()  # as the window manager's close button does
    session = read_session(path)
    assert session.summary.stats is not None  # closed properly, not left for recovery
    assert session.summary.stats.ended.value == "stopped"
    assert len(session.arms[0]) == session.summary.stats.samples > 500


def test_a_new_store_folder_is_created_not_reported_as_an_error(qtbot, tmp_path):
    before = sys.getswitchinterval()
    make_application()
    store = tmp_path / "new" / "store"
    config = AppConfig(backend=BackendChoice(kind="synthetic"), store=store, warm_up_training=False)
    widget = MainWindow(config)
    qtbot.addWidget(widget)
    try:
        widget.show()
        widget.start()
        qtbot.waitUntil(lambda: widget.backend is not None, timeout=30_000)
        qtbot.wait(500)  # the session list is read off the GUI thread
        assert store.is_dir()
        assert not widget.errors.isVisible(), widget.errors.message
    finally:
        widget.close()
        sys.setswitchinterval(before)


def test_the_live_toggle_serves_the_next_recording_to_foxglove(qtbot, window):
    from websockets.sync.client import connect

    from dresscapture.session.live_server import LiveServer

    window.config = dataclasses.replace(window.config, live_port=0)  # any free port
    assert window.status.live.text() == "Foxglove live: off"
    window.status.live.click()
    server = window.live_server
    assert server is not None and window.record.link.live is server
    assert window.status.live.isChecked()
    assert window.status.live.text() == f"Foxglove live: ws://localhost:{server.port}"
    window.record.panel.teleop.setChecked(True)
    with qtbot.waitSignal(window.record.link.started, timeout=30_000):
        window.record.panel.start_button.click()
    subprotocols = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
    with connect(f"ws://127.0.0.1:{server.port}", subprotocols=subprotocols) as ws:
        topics: set[str] = set()
        while "/robot/state" not in topics:
            message = json.loads(ws.recv(timeout=10))
            if message["op"] == "advertise":
                topics |= {channel["topic"] for channel in message["channels"]}
    with LiveServer(port=0) as taken:  # switching it on again on a port in use says why
        window.status.live.click()
        assert window.live_server is None and window.record.link.live is None
        window.config = dataclasses.replace(window.config, live_port=taken.port)
        window.status.live.click()
        assert window.live_server is None and not window.status.live.isChecked()
        assert "--live" in window.errors.message


def test_a_robot_error_offers_the_arms_recovery_and_it_clears_the_error(
    qtbot, reflex_at_once, window
):
    from dresscapture.errors import BackendError
    from dresscapture.robots.base import Gripper, Mode

    backend = window.backend
    assert not window.status.recover.isVisible()  # no error, nothing to recover
    assert not window.status.release.isVisible()
    for arm in (0, 1):
        backend.gripper(arm, Gripper.GRASP)  # the hands hold the garment
    qtbot.waitUntil(
        lambda: max(arm.gripper_width for arm in backend.read_state().arms) < 0.02,
        timeout=10_000,
    )
    backend.set_mode(Mode.GUIDING)
    with pytest.raises(BackendError, match="reflex"):
        for _ in range(100):
            backend.drain(timeout=0.05)
    qtbot.waitUntil(window.status.recover.isVisible, timeout=10_000)
    assert window.status.recover.isEnabled()
    assert "simulated reflex" in window.status.recover.toolTip()
    assert "A robot error stopped the arms" in window.errors.message
    with pytest.raises(BackendError, match="refuse new commands until recovered"):
        backend.set_mode(Mode.GUIDING)
    # Freeing the person: the hands open while the arms are faulted.
    assert window.status.release.isVisible()
    window.status.release.click()
    qtbot.waitUntil(
        lambda: min(arm.gripper_width for arm in backend.read_state().arms) > 0.075,
        timeout=10_000,
    )
    assert backend.fault is not None  # opening the hands recovers nothing
    window.status.recover.click()
    qtbot.waitUntil(lambda: not window.status.recover.isVisible(), timeout=10_000)
    assert backend.fault is None
    backend.set_mode(Mode.GUIDING)  # the arms take commands again
    assert backend.mode is Mode.GUIDING


def test_demonstrating_by_hand_one_arm_holds_while_the_other_is_guided(qtbot, window):
    from dresscapture.robots.base import Mode

    panel = window.record.panel
    panel.set_available(expert=False, teleop_ok=False, by_hand=True)  # as for the real pair
    panel.by_hand.setChecked(True)
    assert not any(button.isEnabled() for button in panel.hold_buttons)  # only while recording
    with qtbot.waitSignal(window.record.link.started, timeout=30_000):
        panel.start_button.click()
    backend = window.backend
    assert backend.arm_modes == (Mode.GUIDING, Mode.GUIDING)
    assert all(button.isEnabled() for button in panel.hold_buttons)
    panel.hold_buttons[1].click()  # arm 2 holds; the operator demonstrates with arm 1
    qtbot.waitUntil(lambda: backend.arm_modes == (Mode.GUIDING, Mode.HOLD), timeout=10_000)
    qtbot.waitUntil(lambda: window.record._arm_mode_task is None, timeout=10_000)
    panel.hold_buttons[1].click()  # guided again
    qtbot.waitUntil(lambda: backend.arm_modes == (Mode.GUIDING, Mode.GUIDING), timeout=10_000)
    qtbot.waitUntil(lambda: window.record._arm_mode_task is None, timeout=10_000)
    with qtbot.waitSignal(window.record.link.ended, timeout=30_000) as ended:
        panel.stop_button.click()
    assert not any(button.isChecked() for button in panel.hold_buttons)
    notes = [e.message for e in read_session(ended.args[0].path).events if e.kind == "note"]
    assert notes == ["arm 2 holds its pose", "arm 2 is guided again"]
