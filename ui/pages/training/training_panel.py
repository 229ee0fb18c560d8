"""One-click retraining: runs off the GUI thread with progress and cancel, then shows the result.

The panel runs a training function (the same one ``dresscapture train`` calls) in a
:class:`~ui.workers.tasks.Task`; it never fits anything itself. When a policy arrives it draws
the BIC sweep of each GMM with the chosen K, the GMR mean ±2σ over the demonstrations at a chosen
elbow angle, and r / θ against (φ, ψ) as heat maps — all by querying the policy's own GMRs.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore, QtWidgets

from dresscapture.policy import BimanualPolicy, Demonstration
from ui.widgets.band_plots import MeanBandPlots
from ui.widgets.plot_data import (
    DEG,
    GMM_TITLES,
    HEAT_MAPS,
    MEAN_BAND_PANELS,
    bic_sweeps,
    heat_maps,
    mean_band_panels,
)
from ui.widgets.training_plots import BicPlots, HeatMaps
from ui.workers.tasks import Report, Task

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrainingOutcome:
    """What a training run hands back to the app."""

    policy: BimanualPolicy
    demonstrations: Sequence[Demonstration]
    path: Path | None = None
    """Where the policy was saved (it is the active one from now on)."""


TrainFunction = Callable[
    [Callable[[str, float], None], threading.Event, bool, str], TrainingOutcome
]
"""``train(progress, cancel, held_out, garment)``: ``progress(message, fraction)`` as the
policy reports it; ``held_out`` asks for the leave-one-demonstration-out error per K as well;
``garment`` (``"tight"`` or ``"loose"``) is the garment whose demonstrations it trains on, as
``dresscapture train --garment``."""

#: The garments a policy is trained for, the default first (the paper's tight-fitting case).
GARMENTS = ("tight", "loose")

#: Pause between drawing one result plot and the next, ms (lets the previous one paint).
_STEP_MS = 15


class TrainingPanel(QtWidgets.QWidget):
    """Retrain button, progress, cancel, and the plots of the active policy."""

    policy_changed = QtCore.Signal(object)  # TrainingOutcome
    failed = QtCore.Signal(str)

    def __init__(
        self, train: TrainFunction | None = None, parent: QtWidgets.QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self._train = train
        self._task: Task | None = None
        self._busy = False
        self.outcome: TrainingOutcome | None = None
        self._shown = 0  # results drawn so far (a newer one stops an older one being drawn)
        self._steps_left = 0  # plots of the newest result still to be drawn

        self.train_button = QtWidgets.QPushButton("Retrain from kept sessions")
        self.train_button.setObjectName("primaryButton")
        self.train_button.clicked.connect(self.start_training)
        self.cancel_button = QtWidgets.QPushButton("Cancel")
        self.cancel_button.clicked.connect(self.cancel)
        self.cancel_button.setEnabled(False)
        self.held_out = QtWidgets.QCheckBox("held-out error per K (slower)")
        self.held_out.setChecked(True)
        self.held_out.setToolTip(
            "Also compute the leave-one-demonstration-out error for every K, to see when a "
            "smaller model is as good as the one BIC picks"
        )
        self.garment = QtWidgets.QComboBox()
        self.garment.addItems(GARMENTS)
        self.garment.setToolTip(
            "Train on the kept demonstrations with this garment (a policy is for one garment, "
            "as in the paper)"
        )
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setTextVisible(True)
        self.progress.setFormat("idle")
        self.summary = QtWidgets.QLabel(
            "No policy yet: record and keep demonstrations, then retrain."
        )
        self.summary.setWordWrap(True)
        self.summary.setObjectName("hint")
        self.psi_slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.psi_slider.setEnabled(False)
        self.psi_slider.valueChanged.connect(self._psi_moved)
        self.psi_label = QtWidgets.QLabel("ψ —")

        # Built before any result, so that drawing one only updates data.
        self.bic = BicPlots(titles=tuple(GMM_TITLES.values()))
        self.bands = MeanBandPlots(n_panels=MEAN_BAND_PANELS, psi_plot=True)
        self.maps = HeatMaps(n_maps=HEAT_MAPS)
        results = QtWidgets.QTabWidget()
        bands_page = QtWidgets.QWidget()
        bands_layout = QtWidgets.QVBoxLayout(bands_page)
        slider_row = QtWidgets.QHBoxLayout()
        slider_row.addWidget(QtWidgets.QLabel("GMR at elbow angle"))
        slider_row.addWidget(self.psi_slider, 1)
        slider_row.addWidget(self.psi_label)
        bands_layout.addLayout(slider_row)
        bands_layout.addWidget(self.bands, 1)
        results.addTab(bands_page, "GMR mean ±2σ over the demonstrations")
        results.addTab(self.maps, "r and θ over (φ, ψ)")
        self.results = results

        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.train_button)
        top.addWidget(self.cancel_button)
        top.addWidget(QtWidgets.QLabel("garment"))
        top.addWidget(self.garment)
        top.addWidget(self.held_out)
        top.addWidget(self.progress, 1)
        splitter = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        splitter.addWidget(self.bic)
        splitter.addWidget(results)
        splitter.setStretchFactor(0, 2)
        splitter.setStretchFactor(1, 3)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.summary)
        layout.addWidget(splitter, 1)
        self.set_train_function(train)

    @property
    def training(self) -> bool:
        """True from the start of a run until its result (or error, or cancel) was shown."""
        return self._busy

    def set_train_function(self, train: TrainFunction | None) -> None:
        self._train = train
        self.train_button.setEnabled(train is not None and not self.training)

    @QtCore.Slot()
    def start_training(self) -> None:
        """Run the training function in the background (one run at a time)."""
        if self._train is None or self.training:
            return
        train, held_out = self._train, self.held_out.isChecked()
        garment = self.garment.currentText()

        def work(report: Report, cancel: threading.Event) -> TrainingOutcome:
            return train(
                lambda message, fraction: report(fraction, message), cancel, held_out, garment
            )

        task = Task("train", work, self)
        task.progress.connect(self._on_progress)
        task.done.connect(self._on_done)
        task.failed.connect(self._on_failed)
        task.cancelled.connect(self._on_cancelled)
        self._task = task
        self._busy = True
        self.train_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.progress.setValue(0)
        self.progress.setFormat("starting…")
        task.start()

    @QtCore.Slot()
    def cancel(self) -> None:
        if self._task is not None:
            self._task.cancel()
            self.progress.setFormat("cancelling…")

    def wait(self, timeout_s: float = 30.0) -> bool:
        """Wait for a running training to end (closing the window, tests)."""
        return self._task is None or self._task.wait(timeout_s)

    @QtCore.Slot(float, str)
    def _on_progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(round(1000 * min(max(fraction, 0.0), 1.0)))
        self.progress.setFormat(f"{message} — %p%")

    def _end_task(self, text: str) -> None:
        self._busy = False
        self.train_button.setEnabled(self._train is not None)
        self.cancel_button.setEnabled(False)
        self.progress.setFormat(text)

    @QtCore.Slot(object)
    def _on_done(self, outcome: TrainingOutcome) -> None:
        self.progress.setValue(1000)
        self._end_task("trained")
        self.show_outcome(outcome, then=lambda: self.policy_changed.emit(outcome))

    @QtCore.Slot(str)
    def _on_failed(self, message: str) -> None:
        self.progress.setValue(0)
        self._end_task("training failed")
        self.failed.emit(f"Training failed: {message}")

    @QtCore.Slot()
    def _on_cancelled(self) -> None:
        self.progress.setValue(0)
        self._end_task("cancelled — the previous policy is still active")

    def show_outcome(
        self, outcome: TrainingOutcome, then: Callable[[], None] | None = None
    ) -> None:
        """Draw a policy and the demonstrations it was trained on, then call ``then``.

        One plot per turn of the event loop (each GMM's BIC, each mean ±2σ panel, each heat
        map), each painted before the next is filled: drawn at once, a result held the GUI
        thread for 40-70 ms here; one plot at a time, about 10 ms."""
        self.outcome = outcome
        self._shown += 1
        shown = self._shown
        policy = outcome.policy
        report = policy.report
        lo, hi = (round(v * DEG * 10) for v in policy.psi_range)
        self.psi_slider.blockSignals(True)
        self.psi_slider.setRange(lo, hi)
        self.psi_slider.setValue((lo + hi) // 2)
        self.psi_slider.blockSignals(False)
        self.psi_slider.setEnabled(True)
        psi_deg = self.psi_slider.value() / 10.0
        self.psi_label.setText(f"ψ = {psi_deg:.1f}°")
        sweeps = bic_sweeps(policy)
        panels = mean_band_panels(policy, outcome.demonstrations, psi_deg / DEG)
        maps = heat_maps(policy)
        demo_psi = [d.psi * DEG for d in report.demonstrations]
        self.bic.prepare(len(sweeps))
        self.bands.prepare(len(panels), psi_plot=True)
        self.maps.prepare(len(maps))
        steps: list[Callable[[], None]] = [
            *(partial(self.bic.show_sweep, i, sweep) for i, sweep in enumerate(sweeps)),
            *(partial(self.bands.show_panel, i, panel) for i, panel in enumerate(panels)),
            partial(self.bands.show_psi, demo_psi, psi_deg),
            *(partial(self.maps.show_map, i, heat) for i, heat in enumerate(maps)),
        ]
        if then is not None:
            steps.append(then)

        def run(index: int) -> None:
            if shown != self._shown:  # a newer result is being drawn
                return
            steps[index]()
            self._steps_left = len(steps) - index - 1
            if self._steps_left:
                QtCore.QTimer.singleShot(_STEP_MS, lambda: run(index + 1))

        self._steps_left = len(steps)

        ks = ", ".join(f"{m.name.upper()} K = {m.chosen_k}" for m in report.models)
        where = f" · saved as {outcome.path}" if outcome.path else ""
        self.summary.setText(
            f"Active policy: {len(report.demonstrations)} demonstrations, ψ "
            f"{policy.psi_range[0] * DEG:.1f}–{policy.psi_range[1] * DEG:.1f}°, {ks} "
            f"(selection by {report.selection}, seed {report.seed}, {report.trained_at}){where}"
        )
        run(0)

    @property
    def drawing(self) -> bool:
        """True while the plots of the newest result are still being drawn (one per turn)."""
        return self._steps_left > 0

    @QtCore.Slot(int)
    def _psi_moved(self, tenths: int) -> None:
        psi_deg = tenths / 10.0
        self.psi_label.setText(f"ψ = {psi_deg:.1f}°")
        if self.outcome is not None:
            outcome = self.outcome
            self.bands.show_panels(
                mean_band_panels(outcome.policy, outcome.demonstrations, psi_deg / DEG),
                [d.psi * DEG for d in outcome.policy.report.demonstrations],
                psi_deg,
            )
