"""The three stacked φ / r / θ plots of both arms, as the live plot and a session's curves draw
them: one panel per coordinate sharing the time axis, one curve per arm in the arm's colour."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray

from ui import style


@dataclass(frozen=True)
class Panel:
    """One coordinate's plot."""

    title: str
    column: int
    """Column of the coordinate in an arm's ``(r, theta, phi)`` triple."""
    unit: str
    """Unit shown to people."""
    scale: float
    """From SI (m, rad) to :attr:`unit`."""
    initial: tuple[float, float]
    """Value range shown before any data, in :attr:`unit`."""
    wraps: bool = False
    """An angle in (-180°, 180°]: a jump across ±180° is drawn as a break, not a line."""

    def connect(self, y: NDArray[np.float64]) -> str | NDArray[np.bool_]:
        """The ``connect`` argument of pyqtgraph's ``setData`` for values ``y`` (shown units):
        which consecutive points a line joins."""
        if not self.wraps or y.size < 2:
            return "auto"
        joined = np.abs(np.diff(y)) < 180.0
        if joined.all():
            return "auto"
        return np.append(joined, False)


#: φ, r, θ from top to bottom (the order of the paper's figures).
PANELS = (
    Panel("φ  azimuth", 2, "deg", 180.0 / np.pi, (-120.0, 120.0), wraps=True),
    Panel("r  radius", 0, "cm", 100.0, (0.0, 40.0)),
    Panel("θ  polar angle", 1, "deg", 180.0 / np.pi, (0.0, 180.0)),
)


def add_panels(
    view: pg.GraphicsLayoutWidget, time_label: str, legend_offset: tuple[float, float]
) -> tuple[list[pg.PlotItem], list[pg.PlotDataItem]]:
    """Add the three plots to ``view``; returns them and their six curves (arm 1 φ, arm 2 φ,
    arm 1 r, ...). Long series are drawn with peak downsampling, clipped to the visible range."""
    plots: list[pg.PlotItem] = []
    curves: list[pg.PlotDataItem] = []
    for row, panel in enumerate(PANELS):
        plot = view.addPlot(row=row, col=0)
        plot.setLabel("left", f"{panel.title} ({panel.unit})")
        plot.getAxis("left").setWidth(64)
        plot.setMenuEnabled(False)
        plot.showGrid(x=True, y=True, alpha=0.25)
        plot.setDownsampling(auto=True, mode="peak")
        plot.setClipToView(True)
        if row > 0:
            plot.setXLink(plots[0])
        if row == len(PANELS) - 1:
            plot.setLabel("bottom", time_label)
        else:
            plot.getAxis("bottom").setStyle(showValues=False)
        if row == 0:
            legend = plot.addLegend(offset=legend_offset, colCount=2, brush=(255, 255, 255, 210))
            legend.setLabelTextSize("9pt")
        for arm in range(2):
            curves.append(plot.plot(pen=style.arm_pen(arm), name=style.ARM_NAMES[arm]))
        plots.append(plot)
    return plots, curves


def point_counts(curves: Sequence[pg.PlotDataItem]) -> list[int]:
    """Samples held by each curve (all of them, not only the downsampled ones drawn)."""
    counts = []
    for curve in curves:
        x, _ = curve.getOriginalDataset()
        counts.append(0 if x is None else len(x))
    return counts
