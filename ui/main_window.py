"""The main window: one page per step of the lab's loop, the backend status bar, errors in view.

Pages: *Record* (twin view, live φ/r/θ, keypoints, record controls), *Sessions* (browse,
annotate, discard/restore), *Training* (one-click retrain and its results), *Replay* (generate,
preview, run, measure). The window owns the backend connection and the session store and hands
them to the pages; the pages call the core. Closing the window stops a running recording (the
file is completed), cancels training, stops a replay and closes the backend, in that order.
"""

from __future__ import annotations

import gc
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.errors import SessionError
from dresscapture.robots.base import Backend, release_garment
from dresscapture.session.live import CaptureStatus
from dresscapture.session.live_server import DEFAULT_PORT, LiveServer, LiveServerError
from dresscapture.session.store import SessionStore
from ui import backends, policy_files
from ui.backends import BackendChoice
from ui.pages.record.record_page import RecordPage
from ui.pages.replay.replay_panel import ReplayPanel
from ui.pages.sessions.session_browser import SessionBrowser
from ui.pages.training.training_panel import TrainingOutcome, TrainingPanel
from ui.widgets.error_banner import ErrorBanner
from ui.widgets.status_bar import BackendStatusBar
from ui.workers.replay_runner import Keypoints, ReplayRunner
from ui.workers.tasks import Report, Task
from ui.workers.training_process import TrainingProcess

_log = logging.getLogger(__name__)


def freeze_long_lived() -> None:
    """Move the objects alive now (modules, the window's widgets, the backend) out of the
    garbage collector's reach (``gc.freeze``): a full collection stops every thread, and with
    them in it took 35-60 ms here — long enough to stall the window and the recorder."""
    gc.collect()
    gc.freeze()


@dataclass(frozen=True)
class AppConfig:
    """How the app was started (``dresscapture gui`` flags)."""

    backend: BackendChoice = field(default_factory=BackendChoice)
    store: Path = Path("sessions")
    operator: str = ""
    warm_up_training: bool = True
    """Start the training worker processes at once, so the first retrain does not wait."""
    live_port: int = DEFAULT_PORT
    """Port of the Foxglove live view when it is switched on (localhost)."""
    live: bool = False
    """Serve recordings live from the start (``dresscapture gui --live``)."""


#: How often the window asks the backend whether a robot error stopped the arms, ms.
FAULT_POLL_MS = 250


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
        self._policy_task: Task | None = None
        self._warm_task: Task | None = None

        self.errors = ErrorBanner()
        try:
            self.store.create()  # a new store starts empty: the first recording goes there
        except SessionError as error:
            self.errors.show_error(str(error))
        self.record = RecordPage()
        self.sessions = SessionBrowser(self.store, operator=config.operator)
        self.training_process = TrainingProcess()
        self.training = TrainingPanel(
            policy_files.trainer(self.store, self.training_process, config.backend.seed)
        )
        self.replay = ReplayPanel()
        self.policy: TrainingOutcome | None = None
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.addTab(self.record, "1  Record")
        self.tabs.addTab(self.sessions, "2  Sessions")
        self.tabs.addTab(self.training, "3  Training")
        self.tabs.addTab(self.replay, "4  Replay")
        self.tabs.currentChanged.connect(self._tab_changed)
        self.status = BackendStatusBar()
        self.setStatusBar(self.status)
        self.status.set_store(config.store)
        self.status.set_backend(None, connected=False)
        self.status.show_choice(config.backend.kind)
        self.status.backend_requested.connect(self.set_backend_kind)
        self.live_server: LiveServer | None = None
        self.status.live_toggled.connect(self.set_live)
        self._recovering: Task | None = None
        self._fault_shown: str | None = None
        self.status.recover_requested.connect(self.recover_arms)
        self._releasing: Task | None = None
        self.status.release_requested.connect(self.open_hands)
        self._fault_timer = QtCore.QTimer(self)
        self._fault_timer.setInterval(FAULT_POLL_MS)
        self._fault_timer.timeout.connect(self._show_fault)
        self._fault_timer.start()

        central = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(central)
        layout.setContentsMargins(6, 6, 6, 0)
        layout.addWidget(self.errors)
        layout.addWidget(self.tabs, 1)
        self.setCentralWidget(central)

        for page in (self.record, self.sessions, self.training, self.replay):
            page.failed.connect(self.errors.show_error)
        self.record.capture_status.connect(self._on_capture_status)
        self.record.recorded.connect(lambda _: self.sessions.refresh())
        self.record.keypoints_ready.connect(lambda _: self.replay.refresh())
        self.training.policy_changed.connect(self._on_policy)
        self.replay.posture_requested.connect(self.set_twin_posture)
        self.record.garment_changed.connect(self.set_twin_garment)
        self.record.show_garment(config.backend.garment)
        self.replay.finished.connect(lambda _: self.sessions.refresh())
        for number in range(1, 5):
            shortcut = QtGui.QShortcut(QtGui.QKeySequence(f"Ctrl+{number}"), self)
            shortcut.activated.connect(lambda n=number: self.tabs.setCurrentIndex(n - 1))
        QtWidgets.QApplication.instance().installEventFilter(self)  # type: ignore[union-attr]

    # -- live view ----------------------------------------------------------------------------

    def set_live(self, on: bool) -> None:
        """Start or stop serving recordings to Foxglove (``ws://localhost:PORT``)."""
        if on and self.live_server is None:
            try:
                self.live_server = LiveServer(self.config.live_port)
            except LiveServerError as error:
                self.errors.show_error(str(error))
        elif not on and self.live_server is not None:
            server, self.live_server = self.live_server, None
            server.stop()
        self.record.link.live = self.live_server
        self.status.show_live(self.live_server.url if self.live_server else None)

    # -- backend ------------------------------------------------------------------------------

    def start(self) -> None:
        """Connect the configured backend off the GUI thread, list the store, load the policy."""
        if self.config.live:
            self.set_live(True)
        self.sessions.refresh()
        self._load_policy()
        self._connect(self.config.backend)
        if self.config.warm_up_training:
            self._warm_up_training()

    def _warm_up_training(self) -> None:
        """Start the training process (and its fit workers) now, so the first retrain does
        not wait for them (:meth:`ui.workers.training_process.TrainingProcess.start`)."""
        process = self.training_process

        def work(report: Report, cancel: threading.Event) -> None:
            process.start()

        task = Task("warm up training", work, self)
        task.failed.connect(lambda m: _log.warning("training workers did not start early: %s", m))
        self._warm_task = task
        task.start()

    def _load_policy(self) -> None:
        store = self.store

        def work(report: Report, cancel: threading.Event) -> TrainingOutcome | None:
            return policy_files.load_active(store)

        task = Task("load policy", work, self)
        task.done.connect(self._show_loaded)
        task.failed.connect(lambda m: self.errors.show_error(f"The active policy: {m}"))
        self._policy_task = task
        task.start()

    def _show_loaded(self, outcome: TrainingOutcome | None) -> None:
        if outcome is not None and self.policy is None:  # a retrain meanwhile wins
            self.training.show_outcome(outcome)
            self._on_policy(outcome)

    def _on_policy(self, outcome: TrainingOutcome) -> None:
        self.policy = outcome
        self._update_runner()

    def _current_keypoints(self) -> Keypoints | None:
        kp = self.record.keypoints
        if kp is None:
            return None
        return (kp.wrist.position, kp.elbow.position, kp.shoulder.position)

    def _update_runner(self) -> None:
        policy = None if self.policy is None else self.policy.policy
        demos = [] if self.policy is None else list(self.policy.demonstrations)
        self.replay.set_runner(
            ReplayRunner(
                self.backend,
                policy,
                demos,
                self._current_keypoints,
                self.store,
                lambda: self.record.trial(kind="replay"),
            )
        )

    def set_twin_posture(self, psi_deg: float) -> None:
        """Rebuild the twin with its subject at elbow angle ``psi_deg`` (reconnects)."""
        self._reconnect("posture", psi_deg=psi_deg)

    def set_backend_kind(self, kind: str) -> None:
        """Connect another backend (``"sim"``, ``"real"``, ``"synthetic"``), closing this one."""
        if kind == self.config.backend.kind and (self.backend or self._connecting):
            return
        self._reconnect(
            "backend", undo=lambda: self.status.show_choice(self.config.backend.kind), kind=kind
        )

    def set_twin_garment(self, garment: str) -> None:
        """Dress the twin's subject in the ``garment`` chosen on the record page (reconnects the
        twin; on the real arms the choice only labels the trials)."""
        if self.config.backend.kind != "sim" or garment == self.config.backend.garment:
            return
        self._reconnect(
            "garment",
            undo=lambda: self.record.show_garment(self.config.backend.garment),
            garment=garment,
        )

    def _reconnect(
        self, what: str, undo: Callable[[], None] | None = None, **changes: object
    ) -> None:
        """Close the backend and connect it again with ``changes`` to its choice — refused, with
        ``undo`` called and a message, while a recording or replay runs."""
        if self.record.link.recording or self.replay.running:
            if undo is not None:
                undo()
            self.errors.show_error(f"Stop the recording or replay before changing the {what}.")
            return
        self._close_backend()
        if what != "garment":  # another subject, or another robot: earlier keypoints are void
            self.record.forget_keypoints()
        self.config = replace(self.config, backend=replace(self.config.backend, **changes))  # type: ignore[arg-type]
        self._connect(self.config.backend)

    def _connect(self, choice: BackendChoice) -> None:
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
        freeze_long_lived()
        self.backend = backend
        self.statusBar().clearMessage()
        self.status.set_backend(backend.info, connected=backend.connected)
        self.record.set_context(backend, self.store)
        self.replay.scene.set_renderer(
            backends.renderer_for(backend), backends.no_view_reason(backend)
        )
        if self.config.backend.kind == "sim":
            self.replay.show_twin_psi(self.config.backend.psi_deg)
        self._update_runner()
        self.backend_ready.emit(backend)

    def _on_connect_failed(self, message: str) -> None:
        self._connecting = None
        self.statusBar().clearMessage()
        self.errors.show_error(f"Could not connect the backend: {message}")
        self.backend_ready.emit(None)

    # -- recovery -----------------------------------------------------------------------------

    def _show_fault(self) -> None:
        """Offer the arms' recovery while the backend reports a robot error (polled); a new
        error is shown in the banner too, whatever the arms were doing."""
        backend = self.backend
        fault = backend.fault if backend is not None else None
        if fault is not None and fault != self._fault_shown:
            self.errors.show_error(f"A robot error stopped the arms: {fault}")
        self._fault_shown = fault
        self.status.show_fault(fault, recovering=self._recovering is not None)

    def recover_arms(self) -> None:
        """The backend's error recovery (the real pair: libfranka's automatic error recovery on
        both arms, reconnecting a lost one), off the GUI thread; as ``robot recover``."""
        backend = self.backend
        if backend is None or self._recovering is not None:
            return

        def work(report: Report, cancel: threading.Event) -> None:
            report(0.0, "recovering the arms")
            backend.recover()

        task = Task("recover arms", work, self)
        task.done.connect(self._on_recovered)
        task.failed.connect(self._on_recover_failed)
        self._recovering = task
        self._show_fault()
        self.statusBar().showMessage("recovering the arms…")
        task.start()

    def open_hands(self) -> None:
        """Open every hand off the GUI thread (``release_garment``), faulted arms or not."""
        backend = self.backend
        if backend is None or self._releasing is not None:
            return

        def work(report: Report, cancel: threading.Event) -> None:
            report(0.0, "opening the hands")
            release_garment(backend)

        task = Task("open hands", work, self)
        task.done.connect(lambda _: self._on_hands_opened(None))
        task.failed.connect(self._on_hands_opened)
        self._releasing = task
        self.status.release.setEnabled(False)
        self.statusBar().showMessage("opening the hands…")
        task.start()

    def _on_hands_opened(self, failure: str | None) -> None:
        self._releasing = None
        self.status.release.setEnabled(True)
        if failure is None:
            self.statusBar().showMessage("the hands are open", 10_000)
        else:
            self.statusBar().clearMessage()
            self.errors.show_error(f"Opening the hands: {failure}")

    def _on_recovered(self, _: object) -> None:
        self._recovering = None
        self._show_fault()
        self.statusBar().showMessage("the arms are recovered: they take commands again", 10_000)

    def _on_recover_failed(self, message: str) -> None:
        self._recovering = None
        self._show_fault()
        self.statusBar().clearMessage()
        self.errors.show_error(f"The arms' recovery failed: {message}")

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
            if self.replay.running and self.replay.handle_key(event):
                return True  # Space / Esc stop a moving replay from any page
            page = self.tabs.currentWidget()
            if page is self.record and self.record.handle_key(event):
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
        self.set_live(False)
        self.training.cancel()
        self.training.wait(30.0)
        self.training_process.close()
        self.sessions.wait(10.0)
        if self._connecting is not None:
            self._connecting.wait(30.0)
            backend = self._connecting.result
            self._connecting = None
            if backend is not None and self.backend is None:
                self.backend = backend
        self._close_backend()

    def _close_backend(self) -> None:
        self.replay.stop() if self.replay.running else None
        self.replay.wait(30.0)
        self.replay.scene.set_renderer(None, backends.no_view_reason(None))
        self.record.set_context(None, self.store)
        if self.backend is not None:
            backend, self.backend = self.backend, None
            self.status.set_backend(None, connected=False)
            try:
                backend.stop()
            except Exception:
                _log.exception("stopping the backend while closing failed")
            finally:
                backend.close()

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.shutdown()
        super().closeEvent(event)
