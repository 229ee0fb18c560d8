"""The live φ/r/θ plot: six curves showing exactly the buffered samples, in display units."""

from __future__ import annotations

import numpy as np
import pytest

from ui import style
from ui.widgets.live_plot import LivePlot


@pytest.fixture
def plot(qtbot):
    style.configure_pyqtgraph()
    widget = LivePlot(capacity=1000, window_s=1.0)
    qtbot.addWidget(widget)
    widget.resize(800, 500)
    widget.show()
    return widget


def _samples(n: int, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t = (start + np.arange(n)) / 1000.0
    phi = np.pi / 2 - np.pi * t / 4
    values = np.column_stack([0.1 + 0 * t, 1.0 + 0 * t, phi, 0.2 + 0 * t, 2.0 + 0 * t, phi - 0.1])
    return t, values


def test_curves_hold_the_pushed_samples_in_display_units(qtbot, plot):
    t, values = _samples(300)
    plot.buffer.extend(t, values)
    plot.refresh()
    assert plot.point_counts() == [300] * 6
    x, y = plot.curves[0].getOriginalDataset()  # arm 1 φ
    assert x[-1] == 0.0 and x[0] == pytest.approx(-0.299)
    np.testing.assert_allclose(y, np.rad2deg(values[:, 2]))
    _, r2 = plot.curves[3].getOriginalDataset()  # arm 2 r, in cm
    np.testing.assert_allclose(r2, 20.0)
    _, theta1 = plot.curves[4].getOriginalDataset()  # arm 1 θ, in degrees
    np.testing.assert_allclose(theta1, np.rad2deg(1.0))


def test_only_the_newest_capacity_samples_are_drawn(qtbot, plot):
    for block in range(5):
        plot.buffer.extend(*_samples(400, start=400 * block))
    plot.refresh()
    assert plot.point_counts() == [1000] * 6
    plot.clear()
    assert plot.point_counts() == [0] * 6


def test_redraws_on_its_own_timer_only_when_data_arrives(qtbot, plot):
    qtbot.wait(100)
    before = plot.redraws
    qtbot.wait(150)
    assert plot.redraws - before <= 1  # nothing new: no redraw
    start = plot.redraws
    for i in range(10):
        plot.buffer.extend(*_samples(20, start=20 * i))
        qtbot.wait(25)
    assert plot.redraws - start >= 5
    assert plot.point_counts() == [200] * 6


def test_value_range_grows_when_samples_leave_it(qtbot, plot):
    t, values = _samples(10)
    values[:, 0] = 0.73  # r of 73 cm is outside the initial 0..40 cm
    plot.buffer.extend(t, values)
    plot.refresh()
    low, high = plot.plots[1].viewRange()[1]
    assert low <= 0.0 and high >= 73.0


def test_an_azimuth_crossing_180_degrees_is_a_break_not_a_line(qtbot, plot):
    t = np.arange(200) / 1000.0
    phi = np.where(t < 0.1, np.pi - 0.01, -np.pi + 0.01)  # wraps once, as φ does behind the arm
    values = np.column_stack([0.1 + 0 * t, 1.0 + 0 * t, phi, 0.2 + 0 * t, 2.0 + 0 * t, phi / 2])
    plot.buffer.extend(t, values)
    plot.refresh()
    assert plot.point_counts() == [200] * 6  # every sample is still drawn
    wrapped = plot.curves[0].opts["connect"]  # arm 1 φ: jumps by ~360°
    assert isinstance(wrapped, np.ndarray) and wrapped.sum() == 198 and not wrapped[99]
    assert plot.curves[1].opts["connect"] == "auto"  # arm 2 φ jumps by 180°: no wrap
    assert plot.curves[2].opts["connect"] == "auto"  # r never wraps
