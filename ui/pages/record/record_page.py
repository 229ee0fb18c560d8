"""The record page: the twin's view, live φ/r/θ, the keypoint wizard and the record controls.

It wires the widgets to a :class:`~ui.workers.recording.RecordingLink` and handles the page's
keys (record keys, K for a keypoint, teleoperation). What a backend needs before a demonstration
and which scripted expert drives it come from :mod:`ui.backends`, i.e. from the core.
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.capture import RecordingResult
from dresscapture.robots.base import Backend, Driver, Mode, arm_label
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.live import CaptureStatus
from dresscapture.session.records import EndReason, EventKind, Garment, TrialInfo
from dresscapture.session.store import SessionStore
from ui import backends
from ui.pages.record import teleop as teleop_keys
from ui.pages.record.keypoint_wizard import KeypointWizard
from ui.pages.record.record_panel import GARMENTS, KEYS, RecordPanel
from ui.pages.record.teleop import Grippers, Teleop
from ui.widgets.live_plot import LivePlot
from ui.widgets.scene_view import SceneView
from ui.workers.recording import Procedure, RecordingLink
from ui.workers.tasks import Report, Task, describe_error

_TEXT_INPUTS = (QtWidgets.QLineEdit, QtWidgets.QPlainTextEdit, QtWidgets.QTextEdit,
                QtWidgets.QAbstractSpinBox)  # fmt: skip


class RecordPage(QtWidgets.QWidget):
    """Everything for recording one demonstration after another."""

    failed = QtCore.Signal(str)
    capture_status = QtCore.Signal(object)  # CaptureStatus
    recorded = QtCore.Signal(object)  # RecordingResult
    keypoints_ready = QtCore.Signal(object)  # KeypointSet
    garment_changed = QtCore.Signal(str)  # "tight" / "loose", chosen by the operator

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.backend: Backend | None = None
        self.store: SessionStore | None = None
        self.keypoints: KeypointSet | None = None
        self.teleop: Teleop | None = None
        self._rerecord = False
        self._capturing = False
        self._trial_seed = 0

        self.scene = SceneView()
        self.live = LivePlot()
        self.wizard = KeypointWizard()
        self.wizard.set_source(None)
        self.panel = RecordPanel()
        self.link = RecordingLink(self.live.buffer, self)
        self.grippers = Grippers(self)

        self.panel.start_requested.connect(self.start)
        self.panel.stop_requested.connect(self.stop)
        self.panel.discard_requested.connect(self.discard)
        self.panel.rerecord_requested.connect(self.rerecord)
        self.panel.hold_toggled.connect(self.set_arm_held)
        self._arm_mode_task: Task | None = None
        self.panel.teleop.toggled.connect(
            lambda on: self.scene.set_hint(teleop_keys.HELP if on else "")
        )
        self.panel.garment.currentIndexChanged.connect(
            lambda _: self.garment_changed.emit(self.panel.garment_kind)
        )
        self.link.started.connect(self._on_started)
        self.link.status.connect(self._on_status)
        self.link.keypoints_changed.connect(self._on_keypoints)
        self.link.ended.connect(self._on_ended)
        self.link.failed.connect(self.failed)
        self.link.phase.connect(self.panel.show_phase)
        self.grippers.changed.connect(self._on_grippers)
        self.grippers.failed.connect(self.failed)
        self.scene.failed.connect(self.failed)
        self.scene.view_drag.connect(self._on_view_drag)

        side = QtWidgets.QWidget()
        side_layout = QtWidgets.QVBoxLayout(side)
        side_layout.setContentsMargins(0, 0, 0, 0)
        side_layout.addWidget(self.panel)
        side_layout.addWidget(self.wizard, 1)
        side.setMinimumWidth(360)
        side.setMaximumWidth(460)
        left = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        left.addWidget(self.scene)
        left.addWidget(self.live)
        left.setStretchFactor(0, 1)
        left.setStretchFactor(1, 1)
        layout = QtWidgets.QHBoxLayout(self)
        layout.addWidget(left, 1)
        layout.addWidget(side)
        self._update_controls()

    # -- context ------------------------------------------------------------------------------

    def set_context(self, backend: Backend | None, store: SessionStore | None) -> None:
        """The backend (connected) and session store to record with; ``None`` disables."""
        self.backend = backend
        self.store = store
        if backend is not None:
            rate = backend.info.control_rate_hz
            self.live.set_window(self.live.buffer.capacity / rate)
            self.panel.set_available(
                expert=backends.has_expert(backend),
                teleop_ok=backend.info.can_guide_by_targets,
                by_hand=not backend.info.can_guide_by_targets,
            )
        self.scene.set_renderer(
            None if backend is None else backends.renderer_for(backend),
            backends.no_view_reason(backend),
        )
        self._update_controls()

    def show_garment(self, kind: str) -> None:
        """Select ``kind`` in the garment choice without asking for a change."""
        combo = self.panel.garment
        combo.blockSignals(True)
        combo.setCurrentIndex(max(0, combo.findData(kind)))
        combo.blockSignals(False)

    def forget_keypoints(self) -> None:
        """The posture changed (the twin was rebuilt): earlier keypoints no longer apply."""
        if not self.link.recording:
            self.keypoints = None
            self.panel.reuse_keypoints.setChecked(False)
            self.wizard.restart()
            self._update_controls()

    def _update_controls(self) -> None:
        recording = self.link.recording
        ready = self.backend is not None and self.store is not None and not self.link.starting
        self.panel.set_recording(recording, can_start=ready)
        self.panel.reuse_keypoints.setEnabled(self.keypoints is not None and not recording)
        self.wizard.set_source(self._capture_keypoint if recording else None)
        if not recording and self.keypoints is None:
            self.wizard.message.setText("Start a recording, then capture the keypoints.")

    # -- actions ------------------------------------------------------------------------------

    def trial(self, kind: str = "demonstration") -> TrialInfo:
        """The trial's metadata: the panel's garment and operator; on the twin its own garment
        and subject, as ``dresscapture record --backend sim`` stores them."""
        operator = self.panel.operator.text().strip()
        backend = self.backend
        if backend is not None and backend.info.kind == "sim":
            from dresscapture.sim.trial import twin_trial

            info = twin_trial(backend.config, operator=operator)  # type: ignore[attr-defined]
            return replace(info, kind=kind)  # type: ignore[arg-type]
        garment = self.panel.garment_kind
        return TrialInfo(
            garment=Garment(kind=garment, armscye_circumference=GARMENTS[garment]),  # type: ignore[arg-type]
            operator=operator,
            kind=kind,  # type: ignore[arg-type]
        )

    def _demonstrator(
        self, backend: Backend, reuse: bool
    ) -> tuple[Driver | None, Procedure | None]:
        """What drives the arms: teleoperation (a driver), the scripted expert (a procedure,
        the one ``dresscapture record`` runs), or the operator's hands (neither)."""
        kind = self.panel.driver_kind
        self.teleop = None
        if kind == "expert":
            procedure = backends.expert_procedure(
                backend, seed=self._trial_seed, touch=not reuse, on_phase=self.link.report_phase
            )
            return None, procedure
        if kind == "teleop":
            self.teleop = Teleop()
            return self.teleop, None
        return None, None

    @QtCore.Slot()
    def start(self) -> None:
        """Start recording a trial with the panel's settings."""
        backend, store = self.backend, self.store
        if backend is None or store is None or self.link.recording or self.link.starting:
            return
        reuse = self.panel.reuse_keypoints.isChecked() and self.keypoints is not None
        keypoints = self.keypoints if reuse else None
        if not reuse:
            self.keypoints = None
            self.wizard.restart()
        try:
            driver, procedure = self._demonstrator(backend, reuse)
            grasped = backend.info.kind != "sim"  # what prepare_demonstration does
            self.grippers.reset({arm: grasped for arm in range(len(backend.info.arms))})
            self.panel.show_phase("")
            self.link.start(
                backend,
                store,
                self.trial(),
                driver,
                keypoints,
                prepare=backends.prepare_demonstration,
                procedure=procedure,
            )
        except Exception as error:
            self.failed.emit(f"Could not start recording: {describe_error(error)}")
        self._update_controls()

    @QtCore.Slot(int, bool)
    def set_arm_held(self, arm: int, held: bool) -> None:
        """While demonstrating by hand: ``arm`` holds its pose (``held``) or is guided again,
        the other arm as it is (``set_mode(mode, arms=[arm])``, off the GUI thread); the
        session gets a note of it."""
        backend = self.backend
        button = self.panel.hold_buttons[arm]
        if backend is None or not self.link.recording or self._arm_mode_task is not None:
            button.setChecked(not held)
            return
        mode = Mode.HOLD if held else Mode.GUIDING
        note = f"{arm_label(arm)} " + ("holds its pose" if held else "is guided again")

        def work(report: Report, cancel: threading.Event) -> None:
            report(0.0, note)
            backend.set_mode(mode, arms=[arm])

        def done(_: object) -> None:
            self._arm_mode_task = None
            if self.link.recording:
                self._guard(lambda: self.link.mark(EventKind.NOTE, note))

        def failed(message: str) -> None:
            self._arm_mode_task = None
            button.setChecked(not held)
            self.failed.emit(f"{arm_label(arm)} did not change mode: {message}")

        task = Task("arm mode", work, self)
        task.done.connect(done)
        task.failed.connect(failed)
        self._arm_mode_task = task
        task.start()

    @QtCore.Slot()
    def stop(self) -> None:
        if self.link.recording:
            self._guard(lambda: self.link.mark(EventKind.STOP_BUTTON, "stop key / button"))
            self.link.stop(EndReason.STOPPED, "stopped by the operator")

    @QtCore.Slot()
    def discard(self) -> None:
        """Discard the running trial (reversible in the session browser) and stop."""
        if self.link.recording:
            self._guard(self.link.discard)
            self.link.stop(EndReason.STOPPED, "discarded by the operator")

    @QtCore.Slot()
    def rerecord(self) -> None:
        """Discard the running trial and start a new one with the same settings."""
        if self.link.recording:
            self._rerecord = True
            self.panel.reuse_keypoints.setChecked(self.keypoints is not None)
            self.discard()

    def _guard(self, fn: object) -> None:
        try:
            fn()  # type: ignore[operator]
        except Exception as error:
            self.failed.emit(describe_error(error))

    def _capture_keypoint(self, name: str, arm: int) -> np.ndarray:
        self._capturing = True  # the wizard draws the set it is completing itself
        try:
            return self.link.capture_keypoint(name, arm)
        finally:
            self._capturing = False

    # -- link signals -------------------------------------------------------------------------

    def _on_started(self, session_id: str) -> None:
        self.panel.session.setText(session_id)
        self._update_controls()
        self.setFocus()

    def _on_status(self, status: CaptureStatus) -> None:
        self.panel.show_status(status)
        self.capture_status.emit(status)
        self.link.poll_keypoints()
        self.link.note_status(status)

    def _on_keypoints(self, keypoints: KeypointSet | None) -> None:
        self.keypoints = keypoints
        if keypoints is None:
            return
        if not self._capturing:
            self.wizard.set_keypoints(
                keypoints.wrist.position, keypoints.elbow.position, keypoints.shoulder.position
            )
        self.keypoints_ready.emit(keypoints)

    def _on_ended(self, result: RecordingResult) -> None:
        self.teleop = None
        self.panel.session.setText(f"{result.session_id} ({result.stats.ended.value})")
        self._update_controls()
        self.recorded.emit(result)
        if self._rerecord:
            self._rerecord = False
            self.start()
        else:
            self._trial_seed += 1

    # -- keys and mouse -----------------------------------------------------------------------

    def _on_view_drag(self, right: float, up: float) -> None:
        """Shift-drag in the 3-D view: move the teleoperated arm(s) in the view plane."""
        if self.teleop is None:
            return
        camera = self.scene.camera
        az, el = np.deg2rad(camera.azimuth), np.deg2rad(camera.elevation)
        right_dir = np.array([np.sin(az), -np.cos(az), 0.0])
        up_dir = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
        scale = 0.0015 * camera.distance  # metres per pixel, roughly the view's scale
        self.teleop.nudge(scale * (right * right_dir + up * up_dir))

    def handle_key(self, event: QtGui.QKeyEvent) -> bool:
        """Keys of the record page (called by the window for key presses and releases)."""
        focus = QtWidgets.QApplication.focusWidget()
        if isinstance(focus, _TEXT_INPUTS):
            return False
        key = event.key()
        shift = bool(event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier)
        if event.type() == QtCore.QEvent.Type.KeyRelease:
            return (
                self.teleop is not None
                and not event.isAutoRepeat()
                and (self.teleop.key_released(key, shift))
            )
        if self.teleop is not None and self.teleop.key_pressed(key, shift):
            return True
        if event.isAutoRepeat():
            return False
        if key == KEYS["gripper"] and self.teleop is not None:
            self.toggle_grippers()
            return True
        if key == KEYS["keypoint"] and self.wizard.capture_button.isEnabled():
            self.wizard.capture()
            return True
        return self.panel.handle_key(event)

    def toggle_grippers(self) -> None:
        """G while teleoperating: grasp with the selected arm(s), or release if they all hold."""
        if self.backend is not None and self.teleop is not None:
            self.grippers.toggle(self.backend, self.teleop.arms)

    def _on_grippers(self, text: str) -> None:
        self.panel.show_phase(text)
        if self.link.recording:
            self._guard(lambda: self.link.mark(EventKind.NOTE, text))

    def shutdown(self) -> RecordingResult | None:
        """Stop a running recording and wait for the file to be complete; stop rendering."""
        result = self.link.stop_now()
        self.scene.stop()
        return result
