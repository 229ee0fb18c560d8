"""The training panel: a real retrain off the GUI thread, then what its plots show."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from PySide6 import QtCore

from dresscapture.errors import LearningError
from dresscapture.policy import BimanualPolicy
from dresscapture.synthetic import synthetic_demonstrations
from ui import style
from ui.pages.training.training_panel import TrainingOutcome, TrainingPanel
from ui.widgets.plot_data import mean_band_panels

DEMOS = synthetic_demonstrations((121.0, 130.0, 139.0, 148.0), seed=3)


def _train(progress, cancel, held_out, garment="tight"):
    policy = BimanualPolicy.train(
        DEMOS,
        k_range=range(1, 5),
        n_resample=60,
        workers=1,
        held_out=held_out,
        progress=progress,
        cancel=cancel,
        seed=0,
    )
    return TrainingOutcome(policy, DEMOS)


@pytest.fixture
def panel(qtbot):
    style.configure_pyqtgraph()
    widget = TrainingPanel(_train)
    qtbot.addWidget(widget)
    widget.resize(1400, 900)
    widget.show()
    yield widget
    widget.cancel()
    widget.wait()


def test_retrain_shows_bic_per_k_chosen_k_and_gmr_results(qtbot, panel):
    progress = []
    panel.progress.valueChanged.connect(progress.append)
    with qtbot.waitSignal(panel.policy_changed, timeout=120_000) as changed:
        qtbot.mouseClick(panel.train_button, QtCore.Qt.MouseButton.LeftButton)
        assert not panel.train_button.isEnabled() and panel.cancel_button.isEnabled()
    policy = changed.args[0].policy
    assert progress and progress[-1] == 1000
    assert panel.train_button.isEnabled() and not panel.cancel_button.isEnabled()

    models = policy.report.models
    assert len(panel.bic.bic_curves) == 3
    for model, curve, line, held in zip(
        models, panel.bic.bic_curves, panel.bic.chosen_lines, panel.bic.heldout_curves, strict=True
    ):
        ks, bic = curve.getData()
        assert list(ks) == sorted(model.bic)  # one point per K tried
        np.testing.assert_allclose(bic, [model.bic[k] for k in sorted(model.bic)])
        assert line.value() == model.chosen_k
        hk, err = held.getData()
        np.testing.assert_allclose(err, [1e3 * model.held_out[int(k)] for k in hk])

    # Mean ±2σ: five panels (r1, θ1, φ2, r2, θ2), each with every demonstration behind it.
    assert len(panel.bands.mean_curves) == 5
    assert panel.bands.demo_counts == [len(DEMOS)] * 5
    psi = np.deg2rad(panel.psi_slider.value() / 10)
    shown = mean_band_panels(policy, DEMOS, psi)
    for curve, expected in zip(panel.bands.demo_curves, shown, strict=True):
        x, _ = curve.getData()
        assert len(x) == sum(len(dx) for dx, _ in expected.demos)  # every demo point drawn
    psi = np.deg2rad(panel.psi_slider.value() / 10)
    x, r1 = panel.bands.mean_curves[0].getData()
    mean, _ = policy.gmrs["gmm1"].predict(np.column_stack([np.full(x.size, psi), np.deg2rad(x)]))
    np.testing.assert_allclose(r1, 100 * mean[:, 0])  # centimetres
    assert len(panel.maps.images) == 4
    assert panel.maps.images[0].image.shape == (91, 41)  # φ x ψ grid
    assert "4 demonstrations" in panel.summary.text()

    panel.psi_slider.setValue(panel.psi_slider.maximum())
    _, r1_high = panel.bands.mean_curves[0].getData()
    assert not np.allclose(r1_high, r1)

    # A cancelled retrain keeps the policy shown and active.
    started = threading.Event()

    def watched(progress, cancel, held_out, garment):
        started.set()
        return _train(progress, cancel, held_out, garment)

    panel.set_train_function(watched)
    panel.start_training()
    assert started.wait(30)
    panel.cancel()
    qtbot.waitUntil(lambda: not panel.training, timeout=60_000)
    assert panel.outcome is changed.args[0]
    assert "cancelled" in panel.progress.format()
    assert panel.train_button.isEnabled()


def test_a_training_error_is_reported(qtbot, panel):
    def bad(progress, cancel, held_out, garment):
        return TrainingOutcome(BimanualPolicy.train(DEMOS[:1]), DEMOS[:1])

    panel.set_train_function(bad)
    with qtbot.waitSignal(panel.failed, timeout=30_000) as failed:
        panel.start_training()
    assert failed.args[0].startswith("Training failed: ")
    with pytest.raises(LearningError) as error:
        BimanualPolicy.train(DEMOS[:1])
    assert str(error.value) in failed.args[0]


def test_the_garment_chosen_on_the_page_is_the_one_trained_for(qtbot, panel):
    """Tight by default (the paper's case); the choice goes to the training function, which in
    the app is ``dresscapture train --garment``'s (``ui.policy_files.trainer``)."""
    asked: list[str] = []

    def train(progress, cancel, held_out, garment):
        asked.append(garment)
        return _train(progress, cancel, held_out, garment)

    panel.set_train_function(train)
    assert panel.garment.currentText() == "tight"
    for garment in ("tight", "loose"):
        panel.garment.setCurrentText(garment)
        with qtbot.waitSignal(panel.policy_changed, timeout=120_000):
            panel.start_training()
        qtbot.waitUntil(lambda: not panel.training, timeout=60_000)
    assert asked == ["tight", "loose"]
