"""Live φ / r / θ curves of both arms: the newest samples, redrawn at the display's rate.

Any thread pushes spherical samples into :attr:`LivePlot.buffer` (a :class:`RingBuffer`); a GUI
timer redraws at most ``refresh_hz`` times a second, and only when new samples arrived. The six
curves are created once and updated with ``setData``. The time axis is "seconds before the newest
sample" and the value ranges only grow when the data leaves them, so the axes (the costliest part
of a pyqtgraph redraw) are not regenerated every frame.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6 import QtCore, QtGui, QtWidgets

from ui.widgets.ring_buffer import RingBuffer
from ui.widgets.spherical_plots import PANELS, add_panels, point_counts

FloatArray = NDArray[np.float64]

#: Columns of a pushed sample row: per arm ``r`` (m), ``theta``, ``phi`` (rad), arm 1 then arm 2,
#: the order of :meth:`dresscapture.geometry.DressingFrame.to_spherical`.
COLUMNS = ("r1", "theta1", "phi1", "r2", "theta2", "phi2")


class _CountingView(pg.GraphicsLayoutWidget):
    """A plot layout that counts its repaints (what the benchmark and tests read)."""

    def __init__(self) -> None:
        super().__init__()
        self.paints = 0

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        self.paints += 1
        super().paintEvent(event)


class LivePlot(QtWidgets.QWidget):
    """Three stacked plots (φ, r, θ against time), each with one curve per arm.

    Parameters
    ----------
    capacity : int
        Samples kept and drawn (the newest ones).
    window_s : float
        Width of the time axis, seconds (``capacity`` samples at the control rate).
    refresh_hz : float
        Most redraws per second.
    """

    def __init__(
        self,
        capacity: int = 5000,
        window_s: float = 5.0,
        refresh_hz: float = 60.0,
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.buffer = RingBuffer(capacity, len(COLUMNS))
        self._drawn_total = -1
        self.view = _CountingView()
        self.plots, self.curves = add_panels(
            self.view, "time before the newest sample (s)", legend_offset=(-10, 5)
        )  # curves: arm 1 φ, arm 2 φ, arm 1 r, ...
        for plot, panel in zip(self.plots, PANELS, strict=True):
            plot.setMouseEnabled(x=False, y=False)
            plot.hideButtons()
            plot.disableAutoRange()
            plot.setYRange(*panel.initial, padding=0.0)
        self._ranges: list[tuple[float, float]] = [p.initial for p in PANELS]
        self.set_window(window_s)

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.view)

        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self._timer.setInterval(max(1, int(1000.0 / refresh_hz)))  # 16 ms: not below 60 Hz
        self._timer.timeout.connect(self.refresh)
        self._timer.start()

    @property
    def redraws(self) -> int:
        """Repaints of the plot area so far."""
        return self.view.paints

    def set_window(self, seconds: float) -> None:
        """Show the last ``seconds`` of samples."""
        if not seconds > 0:
            raise ValueError(f"the time window must be positive, got {seconds}")
        self.plots[0].setXRange(-seconds, 0.0, padding=0.0)

    def clear(self) -> None:
        """Forget every sample and reset the value ranges (a new recording)."""
        self.buffer.clear()
        self._drawn_total = -1
        for plot, panel in zip(self.plots, PANELS, strict=True):
            plot.setYRange(*panel.initial, padding=0.0)
        self._ranges = [p.initial for p in PANELS]
        for curve in self.curves:
            curve.setData([], [])

    def point_counts(self) -> list[int]:
        """Samples currently held by each of the six curves."""
        return point_counts(self.curves)

    @QtCore.Slot()
    def refresh(self) -> None:
        """Redraw if new samples arrived since the previous redraw (called by the timer)."""
        total = self.buffer.total
        if total == self._drawn_total:
            return
        self._drawn_total = total
        times, values = self.buffer.snapshot()
        if times.size == 0:
            for curve in self.curves:
                curve.setData([], [])
            return
        x = times - times[-1]
        for row, panel in enumerate(PANELS):
            shown = []
            for arm in range(2):
                y = values[:, 3 * arm + panel.column] * panel.scale
                self.curves[2 * row + arm].setData(
                    x, y, skipFiniteCheck=True, connect=panel.connect(y)
                )
                shown.append(y)
            self._grow_range(row, np.concatenate(shown))

    def _grow_range(self, row: int, y: FloatArray) -> None:
        finite = y[np.isfinite(y)]
        if finite.size == 0:
            return
        low, high = self._ranges[row]
        lo, hi = float(finite.min()), float(finite.max())
        if lo >= low and hi <= high:
            return
        step = 10.0
        new = (min(low, np.floor(lo / step) * step), max(high, np.ceil(hi / step) * step))
        self._ranges[row] = new
        self.plots[row].setYRange(*new, padding=0.0)
