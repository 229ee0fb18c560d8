"""The main window: one page per step of the lab's loop, the backend status bar, errors in view.

Pages: *Record* (twin view, live φ/r/θ, keypoints, record controls), *Sessions* (browse,
annotate, discard/restore), *Training* (one-click retrain and its results), *Replay* (generate,
preview, run, measure). The window owns the backend connection and the session store and hands
them to the pages; the pages call the core. Closing the window stops a running recording (the
file is completed), cancels training, stops a replay and closes the backend, in that order.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.robots.base import Backend
from dresscapture.session.live import CaptureStatus
from dresscapture.session.store import SessionStore
from ui import backends
from ui.backends import BackendChoice
from ui.error_banner import ErrorBanner
from ui.record_page import RecordPage
from ui.session_browser import SessionBrowser
from ui.status_bar import BackendStatusBar
from ui.tasks import Report, Task
from ui.training_panel import TrainingPanel

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AppConfig:
    """How the app was started (``dresscapture gui`` flags)."""

    backend: BackendChoice = field(default_factory=BackendChoice)
    store: Path = Path("sessions")
    operator: str = ""


class MainWindow(QtWidgets.QMainWindow):
    """The app's window."""

    backend_ready = QtCore.Signal(object)  # Backend | None

    def __init__(self, config: AppConfig, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.config = config
        self.setWindowTitle("dresscapture")
        self.resize(1560, 960)
        self.backend: Backend | None = None
        self.store = SessionStore(config.store)
        self._connecting: Task | None = None

        self.errors = ErrorBanner()
        self.record = RecordPage()
        self.sessions = SessionBrowser(self.store, operator=config.operator)
        self.training = TrainingPanel()
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.addTab(self.record, "1  Record")
        self.tabs.addTab(self.sessions, "2  Sessions")
        self.tabs.addTab(self.training, "3  Training")
        self.tabs.currentChanged.connect(self._tab_changed)
        self.status = BackendStatusBar()
        self.setStatusBar(self.status)
        self.status.set_store(config.store)
        self.status.set_backend(None, connected=False)

        central = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(central)
        layout.setContentsMargins(6, 6, 6, 0)
        layout.addWidget(self.errors)
        layout.addWidget(self.tabs, 1)
        self.setCentralWidget(central)

        for page in (self.record, self.sessions, self.training):
            page.failed.connect(self.errors.show_error)
        self.record.capture_status.connect(self._on_capture_status)
        self.record.recorded.connect(lambda _: self.sessions.refresh())
        for number in range(1, 4):
            shortcut = QtGui.QShortcut(QtGui.QKeySequence(f"Ctrl+{number}"), self)
            shortcut.activated.connect(lambda n=number: self.tabs.setCurrentIndex(n - 1))
        QtWidgets.QApplication.instance().installEventFilter(self)  # type: ignore[union-attr]

    # -- backend ------------------------------------------------------------------------------

    def start(self) -> None:
        """Connect the configured backend off the GUI thread and list the store."""
        self.sessions.refresh()
        choice = self.config.backend

        def work(report: Report, cancel: threading.Event) -> Backend:
            report(0.0, f"connecting to the {choice.kind} backend")
            backend = backends.make_backend(choice)
            backend.connect()
            return backend

        task = Task("connect", work, self)
        task.done.connect(self._on_connected)
        task.failed.connect(self._on_connect_failed)
        self._connecting = task
        self.statusBar().showMessage(f"connecting to the {choice.kind} backend…")
        task.start()

    def _on_connected(self, backend: Backend) -> None:
        self._connecting = None
        self.backend = backend
        self.statusBar().clearMessage()
        self.status.set_backend(backend.info, connected=backend.connected)
        self.record.set_context(backend, self.store)
        self.backend_ready.emit(backend)

    def _on_connect_failed(self, message: str) -> None:
        self._connecting = None
        self.statusBar().clearMessage()
        self.errors.show_error(f"Could not connect the backend: {message}")
        self.backend_ready.emit(None)

    def _on_capture_status(self, status: CaptureStatus) -> None:
        self.status.set_capture(status.samples, status.dropped, status.max_gap, status.elapsed)
        if self.backend is not None:
            self.status.set_connected(self.backend.connected)

    def _tab_changed(self, index: int) -> None:
        if self.tabs.widget(index) is self.sessions:
            self.sessions.refresh()

    # -- keys ---------------------------------------------------------------------------------

    def eventFilter(self, watched: QtCore.QObject, event: QtCore.QEvent) -> bool:
        if event.type() in (QtCore.QEvent.Type.KeyPress, QtCore.QEvent.Type.KeyRelease):
            if not self.isActiveWindow() or not isinstance(event, QtGui.QKeyEvent):
                return False
            if self.tabs.currentWidget() is self.record and self.record.handle_key(event):
                return True
        elif event.type() == QtCore.QEvent.Type.ApplicationDeactivate and self.record.teleop:
            self.record.teleop.release_all()
        return False

    # -- closing ------------------------------------------------------------------------------

    def shutdown(self) -> None:
        """Stop everything that runs, keeping every recorded sample (idempotent)."""
        app = QtWidgets.QApplication.instance()
        if app is not None:
            app.removeEventFilter(self)
        result = self.record.shutdown()
        if result is not None:
            _log.info("recording stopped on close: %s", result.summary_line())
        self.training.cancel()
        self.training.wait(30.0)
        self.sessions.wait(10.0)
        if self._connecting is not None:
            self._connecting.wait(30.0)
            backend = self._connecting.result
            self._connecting = None
            if backend is not None and self.backend is None:
                self.backend = backend
        if self.backend is not None:
            backend, self.backend = self.backend, None
            try:
                backend.stop()
            except Exception:
                _log.exception("stopping the backend while closing failed")
            finally:
                backend.close()

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.shutdown()
        super().closeEvent(event)
