"""Model output over the demonstrations: grey demonstration curves, a mean and its ±2σ band.

The training page draws the GMR mean at an elbow angle, the replay page a generated path (and
what was executed). The plots are built once and updated with ``setData`` — a training result or
a ψ-slider step changes data, not items — so redrawing stays short on the GUI thread. All
demonstrations of a panel are one curve, broken between demonstrations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6 import QtCore, QtWidgets

from dresscapture.policy import Demonstration
from ui import style
from ui.widgets.training_plots import fixed_layout

FloatArray = NDArray[np.float64]


def demo_series(demo: Demonstration, max_points: int = 400) -> FloatArray:
    """``(2, M, 3)`` r, θ, φ of both arms in the demonstration's frame, thinned to about
    ``max_points`` samples (what a plot behind a model curve needs)."""
    step = max(1, demo.arm1.shape[0] // max_points)
    return np.stack([demo.frame.to_spherical(arm[::step]) for arm in (demo.arm1, demo.arm2)])


@dataclass(frozen=True)
class CurvePanel:
    """One output against one input, for the mean ±2σ plots.

    Attributes
    ----------
    title, x_label, y_label : str
        Shown on the plot (labels include units).
    demos : sequence of (x (M,), y (M,))
        The demonstrations' curves, display units.
    x : ndarray, shape (N,)
        Query points of the model, display units.
    mean, std : ndarray, shape (N,)
        Model mean and standard deviation at ``x``, display units.
    arm : int
        Colour of the model curve.
    measured : (x (K,), y (K,)), optional
    model_label : str
        Legend text of the model curve.
    """

    title: str
    x_label: str
    y_label: str
    demos: Sequence[tuple[FloatArray, FloatArray]]
    x: FloatArray
    mean: FloatArray
    std: FloatArray
    arm: int = 0
    measured: tuple[FloatArray, FloatArray] | None = None
    """What was executed (x, y), drawn dashed over the model, display units."""
    model_label: str = "GMR mean ±2σ"


def _bounds(arrays: Sequence[FloatArray]) -> tuple[float, float]:
    """Smallest and largest finite value over ``arrays`` ((0, 1) when there is none)."""
    finite = [a[np.isfinite(a)] for a in arrays]
    values = np.concatenate(finite) if finite else np.zeros(0)
    return (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)


def _fit(plot: pg.PlotItem, axis: int, bounds: tuple[float, float], padding: float) -> None:
    """Show ``bounds`` on ``axis`` (0: x, 1: y) with ``padding`` (a fraction of the span) —
    unless the range shown already holds them and is not much wider: the axes (the costliest
    part of a redraw) then stay as they are while the ψ slider moves."""
    low, high = bounds
    pad = padding * max(high - low, 1e-9)
    want = (low - pad, high + pad)
    shown = plot.viewRange()[axis]
    holds = shown[0] <= want[0] and want[1] <= shown[1]
    if holds and want[1] - want[0] >= 0.85 * (shown[1] - shown[0]):
        return
    if axis == 0:
        plot.setXRange(*want, padding=0.0)
    else:
        plot.setYRange(*want, padding=0.0)


class _Slot:
    """The items of one panel's plot."""

    def __init__(self, plot: pg.PlotItem) -> None:
        self.plot = plot
        plot.disableAutoRange()  # ranges are set from the data: nothing to fit while painting
        fixed_layout(plot)
        plot.showGrid(x=True, y=True, alpha=0.2)
        self.demos = plot.plot([], [], pen=pg.mkPen(style.DEMO_COLOR, width=1))
        self.upper = plot.plot([], [], pen=None)
        self.lower = plot.plot([], [], pen=None)
        self.fill = pg.FillBetweenItem(self.upper, self.lower)
        plot.addItem(self.fill)
        self.mean = plot.plot([], [])
        dashed = pg.mkPen(style.MODEL_COLOR, width=1.5, style=QtCore.Qt.PenStyle.DashLine)
        self.measured = plot.plot([], [], pen=dashed)
        self.n_demos = 0

    def show(self, panel: CurvePanel) -> None:
        plot = self.plot
        plot.setTitle(panel.title)
        plot.setLabel("bottom", panel.x_label)
        plot.setLabel("left", panel.y_label)
        self.n_demos = len(panel.demos)
        if panel.demos:
            x = np.concatenate([np.asarray(x, dtype=float) for x, _ in panel.demos])
            y = np.concatenate([np.asarray(y, dtype=float) for _, y in panel.demos])
            ends = np.cumsum([len(x) for x, _ in panel.demos]) - 1
            joined = np.ones(x.size, dtype=bool)
            joined[ends] = False  # no line from one demonstration's end to the next's start
            self.demos.setData(x, y, connect=joined)
        else:
            self.demos.setData([], [])
        self.upper.setData(panel.x, panel.mean + 2 * panel.std)
        self.lower.setData(panel.x, panel.mean - 2 * panel.std)
        self.fill.setBrush(style.band_brush(panel.arm))
        self.mean.setData(panel.x, panel.mean)
        self.mean.setPen(style.arm_pen(panel.arm, 2.5))
        measured = panel.measured if panel.measured is not None else ([], [])
        self.measured.setData(*measured)
        plot.invertX(panel.x_label.startswith("φ"))  # the sleeve goes from +90° to −90°
        xs = [np.asarray(panel.x, dtype=float)] + [
            np.asarray(x, dtype=float) for x, _ in panel.demos
        ]
        ys = [panel.mean - 2 * panel.std, panel.mean + 2 * panel.std]
        ys += [np.asarray(y, dtype=float) for _, y in panel.demos]
        if panel.measured is not None and panel.measured[1].size:
            xs.append(np.asarray(panel.measured[0], dtype=float))
            ys.append(np.asarray(panel.measured[1], dtype=float))
        _fit(plot, 0, _bounds(xs), padding=0.03)
        _fit(plot, 1, _bounds(ys), padding=0.08)

    def clear(self) -> None:
        for curve in (self.demos, self.upper, self.lower, self.mean, self.measured):
            curve.setData([], [])
        self.n_demos = 0


class MeanBandPlots(pg.GraphicsLayoutWidget):
    """A grid of plots: grey demonstrations, the model mean and a ±2σ band on each; optionally
    a plot of the demonstrations' elbow angles and the angle shown.

    Parameters
    ----------
    n_panels : int
        Plots built in advance (a different count rebuilds them once).
    psi_plot : bool
        Build the elbow-angle plot too.
    """

    COLUMNS = 3

    def __init__(
        self, n_panels: int = 5, psi_plot: bool = False, parent: QtWidgets.QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self._slots: list[_Slot] = []
        self._psi_plot: pg.PlotItem | None = None
        self._psi_points: pg.PlotDataItem | None = None
        self._psi_line: pg.InfiniteLine | None = None
        self._legend: pg.LegendItem | None = None
        self._build(n_panels, psi_plot)

    @property
    def mean_curves(self) -> list[pg.PlotDataItem]:
        return [slot.mean for slot in self._slots]

    @property
    def demo_curves(self) -> list[pg.PlotDataItem]:
        """One curve per panel holding all its demonstrations."""
        return [slot.demos for slot in self._slots]

    @property
    def demo_counts(self) -> list[int]:
        """Demonstrations drawn on each panel."""
        return [slot.n_demos for slot in self._slots]

    @property
    def measured_curves(self) -> list[pg.PlotDataItem]:
        return [slot.measured for slot in self._slots]

    def _build(self, n_panels: int, psi_plot: bool) -> None:
        self.clear()
        self._slots = []
        self._psi_plot = self._psi_points = self._psi_line = None
        if psi_plot:
            plot = self.addPlot(row=n_panels // self.COLUMNS, col=n_panels % self.COLUMNS)
            plot.disableAutoRange()
            self._psi_plot = plot
            plot.setTitle("elbow angles of the demonstrations")
            plot.setLabel("bottom", "demonstration")
            plot.setLabel("left", "ψ (deg)")
            plot.showGrid(x=False, y=True, alpha=0.2)
            fixed_layout(plot)
            self._psi_points = plot.plot(
                [], [], pen=None, symbol="o", symbolSize=8, symbolBrush=style.DEMO_COLOR[:3]
            )
            self._psi_line = pg.InfiniteLine(
                0.0,
                angle=0,
                pen=style.MODEL_COLOR,
                label="shown: {value:.1f}°",
                labelOpts={
                    "position": 0.92,
                    "color": style.MODEL_COLOR,
                    "anchors": [(1, 1), (1, 1)],
                },
            )
            self._psi_line.setVisible(False)
            plot.addItem(self._psi_line)
        for i in range(n_panels):
            self._slots.append(_Slot(self.addPlot(row=i // self.COLUMNS, col=i % self.COLUMNS)))
        self._legend = self._slots[0].plot.addLegend(offset=(5, 5)) if self._slots else None

    def clear_panels(self) -> None:
        """Empty every plot (the structure stays)."""
        for slot in self._slots:
            slot.clear()
        if self._psi_points is not None and self._psi_line is not None:
            self._psi_points.setData([], [])
            self._psi_line.setVisible(False)

    def show_panels(
        self,
        panels: Sequence[CurvePanel],
        demo_psi_deg: Sequence[float] = (),
        psi_deg: float | None = None,
    ) -> None:
        """Draw ``panels``; with ``demo_psi_deg`` also the demonstrations' elbow angles and the
        angle the panels are drawn at (``psi_deg``). :meth:`prepare`, :meth:`show_panel` and
        :meth:`show_psi` do the same a piece at a time."""
        self.prepare(len(panels), bool(demo_psi_deg))
        for i, panel in enumerate(panels):
            self.show_panel(i, panel)
        self.show_psi(demo_psi_deg, psi_deg)

    def prepare(self, n_panels: int, psi_plot: bool) -> None:
        """Have ``n_panels`` plots and the elbow-angle plot or not (rebuilt only on a change)."""
        if n_panels != len(self._slots) or psi_plot != (self._psi_points is not None):
            self._build(n_panels, psi_plot)

    def show_panel(self, i: int, panel: CurvePanel) -> None:
        """Draw one panel in place ``i`` (the first also sets the legend)."""
        self._slots[i].show(panel)
        if i == 0 and self._legend is not None:
            self._legend.clear()
            self._legend.addItem(self._slots[0].demos, "demos")
            self._legend.addItem(self._slots[0].mean, panel.model_label)
            if panel.measured is not None:
                self._legend.addItem(self._slots[0].measured, "measured")

    def show_psi(self, demo_psi_deg: Sequence[float], psi_deg: float | None) -> None:
        """The demonstrations' elbow angles and the angle shown, degrees (if that plot exists)."""
        plot, points, line = self._psi_plot, self._psi_points, self._psi_line
        if plot is None or points is None or line is None:
            return
        index = np.arange(1, len(demo_psi_deg) + 1, dtype=float)
        points.setData(index, np.asarray(demo_psi_deg, dtype=float))
        line.setVisible(psi_deg is not None)
        line.setValue(0.0 if psi_deg is None else psi_deg)
        plot.setXRange(0.5, len(demo_psi_deg) + 0.5, padding=0)
        shown = [*demo_psi_deg, *([] if psi_deg is None else [psi_deg])]
        plot.setYRange(*_bounds([np.asarray(shown, dtype=float)]), padding=0.15)
        plot.getAxis("bottom").setTicks([[(float(i), str(int(i))) for i in index]])
