"""The replay page: posture, preview of the generated bimanual path over the demonstrations,
dual or single arm, run with a large Stop button (Space / Esc), and the measured effectiveness.

The panel asks a :class:`~ui.workers.replay_runner.ReplayRunner` (the core's generation,
planning, execution and measurement) for a preview and a run; the run goes off the GUI thread,
the Stop button reaches the arms at once through :meth:`ReplayRunner.stop`.
"""

from __future__ import annotations

import threading

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.metrics import as_percent
from ui.pages.sessions.session_table import EFFECTIVENESS_HELP
from ui.widgets.band_plots import MeanBandPlots
from ui.widgets.plot_data import DEG, preview_panels
from ui.widgets.scene_view import SceneView
from ui.workers.replay_runner import ReplayPreview, ReplayRunner, ReplayTrial
from ui.workers.tasks import Report, Task, describe_error


class ReplayPanel(QtWidgets.QWidget):
    """Posture and arm choice, preview, run / stop, and the result of the last trial."""

    failed = QtCore.Signal(str)
    posture_requested = QtCore.Signal(float)  # elbow angle of the twin, degrees
    finished = QtCore.Signal(object)  # ReplayTrial

    def __init__(
        self, runner: ReplayRunner | None = None, parent: QtWidgets.QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.runner = runner
        self.preview: ReplayPreview | None = None
        self.trial: ReplayTrial | None = None
        self._task: Task | None = None

        self.from_keypoints = QtWidgets.QRadioButton("the current keypoints")
        self.from_slider = QtWidgets.QRadioButton("the twin's subject, elbow angle ψ:")
        self.from_keypoints.setChecked(True)
        self.psi = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.psi.setRange(1100, 1600)  # tenths of a degree: the twin's 110°–160°
        self.psi.setValue(1350)
        self.psi_label = QtWidgets.QLabel("135.0°")
        self.psi.valueChanged.connect(lambda v: self.psi_label.setText(f"{v / 10:.1f}°"))
        self.apply_psi = QtWidgets.QPushButton("Set posture")
        self.apply_psi.clicked.connect(lambda: self.posture_requested.emit(self.psi.value() / 10))
        self.dual = QtWidgets.QRadioButton("both arms (bimanual)")
        self.single = QtWidgets.QRadioButton("arm 1 only (single-arm baseline)")
        self.dual.setChecked(True)
        self.replan = QtWidgets.QCheckBox("re-plan online from the tracked arm (twin)")
        self.replan.setToolTip(
            "While the arms dress, re-estimate the dressing frame and ψ from the subject's "
            "tracked keypoints each time the twin's states are read and re-query the GMRs, as "
            "`dresscapture replay --backend sim --replan` does. The arms then follow targets one "
            "by one: the replay's planned-path checks (guard band, workspace) do not apply. "
            "The real arms have no keypoint tracker yet."
        )
        self.speed = QtWidgets.QDoubleSpinBox()
        self.speed.setRange(0.01, 0.25)
        self.speed.setSingleStep(0.01)
        self.speed.setDecimals(2)
        self.speed.setValue(0.10)
        self.speed.setSuffix(" m/s")
        self.preview_button = QtWidgets.QPushButton("Preview path")
        self.preview_button.clicked.connect(self.make_preview)
        self.run_button = QtWidgets.QPushButton("▶ Run replay")
        self.run_button.setObjectName("primaryButton")
        self.run_button.clicked.connect(self.run)
        self.stop_button = QtWidgets.QPushButton("STOP  [Space / Esc]")
        self.stop_button.setObjectName("stopButton")
        self.stop_button.clicked.connect(self.stop)
        self.posture = QtWidgets.QLabel("posture —")
        self.plan_text = QtWidgets.QLabel("")
        self.plan_text.setWordWrap(True)
        self.plan_text.setObjectName("hint")
        self.state = QtWidgets.QLabel("idle")
        self.effectiveness = QtWidgets.QLabel("—")
        self.effectiveness.setObjectName("bigValue")
        self.effectiveness.setToolTip(EFFECTIVENESS_HELP)
        self.result_text = QtWidgets.QLabel("")
        self.result_text.setWordWrap(True)

        self.plots = MeanBandPlots()
        self.scene = SceneView()
        self.scene.failed.connect(self.failed)

        controls = QtWidgets.QGroupBox("Replay")
        form = QtWidgets.QFormLayout(controls)
        slider_row = QtWidgets.QHBoxLayout()
        slider_row.addSpacing(22)
        slider_row.addWidget(self.psi, 1)
        slider_row.addWidget(self.psi_label)
        slider_row.addWidget(self.apply_psi)
        posture_box = QtWidgets.QVBoxLayout()
        posture_box.addWidget(self.from_keypoints)
        posture_box.addWidget(self.from_slider)
        posture_box.addLayout(slider_row)
        posture_box.addWidget(self.posture)
        form.addRow("posture from", posture_box)
        arms_box = QtWidgets.QVBoxLayout()
        arms_box.addWidget(self.dual)
        arms_box.addWidget(self.single)
        form.addRow("arms", arms_box)
        form.addRow("strategy", self.replan)
        form.addRow("speed cap", self.speed)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.preview_button)
        buttons.addWidget(self.run_button)
        form.addRow(buttons)
        form.addRow(self.plan_text)
        result = QtWidgets.QGroupBox("Result")
        result_layout = QtWidgets.QFormLayout(result)
        result_layout.addRow("state", self.state)
        result_layout.addRow("dressing effectiveness", self.effectiveness)
        result_layout.addRow(self.result_text)
        side = QtWidgets.QVBoxLayout()
        side.addWidget(controls)
        side.addWidget(self.stop_button)
        side.addWidget(result)
        side.addStretch(1)
        side_widget = QtWidgets.QWidget()
        side_widget.setLayout(side)
        side_widget.setMaximumWidth(520)
        right = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        right.addWidget(self.plots)
        right.addWidget(self.scene)
        right.setStretchFactor(0, 3)
        right.setStretchFactor(1, 2)
        layout = QtWidgets.QHBoxLayout(self)
        layout.addWidget(side_widget)
        layout.addWidget(right, 1)
        self._update()

    @property
    def running(self) -> bool:
        return self._task is not None

    def set_runner(self, runner: ReplayRunner | None) -> None:
        self.runner = runner
        self.preview = None
        self.plots.clear_panels()
        self.from_slider.setEnabled(runner is not None and runner.can_set_posture)
        if runner is None or not runner.is_twin:
            self.replan.setChecked(False)
        self.apply_psi.setEnabled(self.from_slider.isEnabled())
        self.psi.setEnabled(self.from_slider.isEnabled())
        self._update()

    def show_twin_psi(self, psi_deg: float) -> None:
        """Put the ψ slider where the twin's subject is now (e.g. ``dresscapture gui --psi``)."""
        self.psi.setValue(round(10 * psi_deg))

    def _update(self) -> None:
        ready = self.runner is not None and self.runner.ready
        self.preview_button.setEnabled(ready and not self.running)
        self.run_button.setEnabled(ready and not self.running)
        self.stop_button.setEnabled(self.running)
        for widget in (self.dual, self.single, self.speed):
            widget.setEnabled(not self.running)
        self.replan.setEnabled(self.runner is not None and self.runner.is_twin and not self.running)
        if self.runner is not None:
            has_keypoints = self.runner.has_keypoints
            self.from_keypoints.setEnabled(has_keypoints and not self.running)
            if not has_keypoints and self.from_slider.isEnabled():
                self.from_slider.setChecked(True)
            if self.preview is None:
                self.posture.setText(self.runner.posture_text())
            reason = self.runner.not_ready_reason()
            if reason or self.preview is None:
                self.plan_text.setText(reason or "Preview the path to check its plan.")

    def refresh(self) -> None:
        """Re-read what the runner knows (after new keypoints, policy or backend)."""
        self._update()

    @QtCore.Slot()
    def make_preview(self) -> ReplayPreview | None:
        """Generate the path for the posture and check its plan (nothing moves)."""
        if self.runner is None:
            return None
        try:
            preview = self.runner.preview(
                single_arm=self.single.isChecked(),
                speed_cap=self.speed.value(),
                use_twin_subject=self.from_slider.isChecked(),
            )
        except Exception as error:
            self.failed.emit(f"No preview: {describe_error(error)}")
            return None
        self.show_preview(preview)
        return preview

    def show_preview(self, preview: ReplayPreview, measured: np.ndarray | None = None) -> None:
        self.preview = preview
        self.plots.show_panels(preview_panels(preview.path, preview.demonstrations, measured))
        lines = [*preview.path.warnings, *preview.plan_lines]
        self.plan_text.setText("\n".join(lines))
        self.posture.setText(f"previewed for ψ = {preview.path.psi * DEG:.1f}° ({preview.source})")

    @QtCore.Slot()
    def run(self) -> None:
        """Run the replay (preview first if needed) off the GUI thread."""
        if self.runner is None or self.running:
            return
        preview = self.make_preview()
        if preview is None:
            return
        runner = self.runner
        replan = self.replan.isChecked() and self.replan.isEnabled()

        def work(report: Report, cancel: threading.Event) -> ReplayTrial:
            return runner.run(preview, report, replan=replan)

        task = Task("replay", work, self)
        task.progress.connect(lambda _, message: self.state.setText(message))
        task.done.connect(self._on_done)
        task.failed.connect(self._on_failed)
        self._task = task
        self.state.setText("starting…")
        self.effectiveness.setText("—")
        self.result_text.setText("")
        self._update()
        self.stop_button.setFocus()
        task.start()

    @QtCore.Slot()
    def stop(self) -> None:
        """Halt the arms now (the Stop button, Space, Esc)."""
        if self.runner is not None:
            try:
                self.runner.stop()
            except Exception as error:
                self.failed.emit(f"STOP failed: {describe_error(error)} — use the robot's e-stop")
        self.state.setText("stopping…")

    def _on_done(self, trial: ReplayTrial) -> None:
        self._task = None
        self.trial = trial
        self.state.setText(trial.state_text)
        self.effectiveness.setText(
            "not measured" if trial.effectiveness is None else as_percent(trial.effectiveness)
        )
        if trial.replay is not None:
            speeds = ", ".join(
                f"arm {a + 1} {s:.3f} m/s"
                for a, s in zip(trial.replay.arms, trial.replay.peak_speed, strict=True)
            )
            lines = [f"measured peak speed: {speeds}"]
        else:
            assert trial.replanned is not None
            lines = [
                "largest distance from the re-planned path: "
                f"{1e3 * trial.replanned.max_tracking_error:.1f} mm"
            ]
        if trial.fell_off:
            lines.append("the garment fell off the arm")
        if trial.session_id:
            lines.append(f"written into session {trial.session_id}")
        else:
            lines.append(
                "not recorded as a session (the recording loop cannot yet run beside a replay)"
            )
        self.result_text.setText("\n".join(lines))
        if self.preview is not None and trial.measured_spherical is not None:
            self.show_preview(self.preview, trial.measured_spherical)
        self._update()
        self.finished.emit(trial)

    def _on_failed(self, message: str) -> None:
        self._task = None
        self.state.setText("failed")
        self._update()
        self.failed.emit(f"Replay failed: {message}")

    def handle_key(self, event: QtGui.QKeyEvent) -> bool:
        """Space and Esc stop a running replay."""
        if event.type() != QtCore.QEvent.Type.KeyPress:
            return False
        if event.key() in (QtCore.Qt.Key.Key_Space, QtCore.Qt.Key.Key_Escape) and self.running:
            self.stop()
            return True
        return False

    def wait(self, timeout_s: float = 60.0) -> bool:
        return self._task is None or self._task.wait(timeout_s)
