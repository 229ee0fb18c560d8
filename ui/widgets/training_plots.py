"""Plots of a training run: BIC per K and r/θ heat maps (the GMR mean ±2σ is in
:mod:`ui.widgets.band_plots`).

Each widget takes plain arrays (what the policy and its training report hold) and draws them;
none of them fits or evaluates anything itself. The plots are built once and then updated, so a
new result costs the GUI thread data updates, not new plot items.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6 import QtCore, QtWidgets

from ui import style

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BicSweep:
    """One GMM's model selection: BIC (and held-out error) for each K tried.

    Attributes
    ----------
    name : str
        E.g. ``"GMM1 (ψ, φ1) → (r1, θ1)"``.
    bic : mapping of int to float
        BIC per K.
    chosen_k : int
    heldout : mapping of int to float, optional
        Leave-one-demonstration-out error per K, in ``heldout_unit``.
    heldout_unit : str
    """

    name: str
    bic: Mapping[int, float]
    chosen_k: int
    heldout: Mapping[int, float] | None = None
    heldout_unit: str = "mm"


def fixed_layout(plot: pg.PlotItem, width: int = 64, bottom_label: bool = True) -> None:
    """Keep ``plot``'s layout still when its data, title and labels change: a fixed left axis
    width (it would fit itself to longer numbers) and space kept for a title and a bottom
    label. A layout change while data arrives costs a second paint of the whole view."""
    plot.getAxis("left").setWidth(width)
    for name in ("left", "bottom"):  # else an axis resizes itself while it paints
        plot.getAxis(name).setStyle(autoExpandTextSpace=False, autoReduceTextSpace=False)
    if plot.titleLabel.text in ("", None):
        plot.setTitle(" ")
    if bottom_label and not plot.getAxis("bottom").labelText:
        plot.setLabel("bottom", " ")


def equal_columns(view: pg.GraphicsLayoutWidget, columns: int) -> None:
    """Share the width equally among ``columns`` columns whatever their titles say (else a new
    title moves every plot and the whole view paints again)."""
    for col in range(columns):
        view.ci.layout.setColumnStretchFactor(col, 1)
        view.ci.layout.setColumnPreferredWidth(col, 1.0)


class BicPlots(pg.GraphicsLayoutWidget):
    """One column per GMM: BIC against K on top, held-out error against K below. Built once
    for the GMMs named by ``titles`` (another count rebuilds it), then updated with
    ``setData``."""

    def __init__(
        self, titles: Sequence[str] = ("", "", ""), parent: QtWidgets.QWidget | None = None
    ) -> None:
        super().__init__(parent)
        self.setMinimumHeight(260)
        self._titles = tuple(titles)  # known in advance: a new title would move the columns
        self.bic_curves: list[pg.PlotDataItem] = []
        self.heldout_curves: list[pg.PlotDataItem] = []
        self.chosen_lines: list[pg.InfiniteLine] = []
        self._heldout_lines: list[pg.InfiniteLine] = []
        self._plots: list[tuple[pg.PlotItem, pg.PlotItem]] = []
        self._build(len(self._titles))

    def _build(self, columns: int) -> None:
        self.clear()
        self.bic_curves, self.heldout_curves, self.chosen_lines = [], [], []
        self._heldout_lines, self._plots = [], []
        for col in range(columns):
            top = self.addPlot(row=0, col=col)
            if col < len(self._titles) and self._titles[col]:
                top.setTitle(self._titles[col])
            top.disableAutoRange()  # ranges are set from the data: nothing to fit while painting
            top.setLabel("left", "BIC")
            fixed_layout(top, bottom_label=False)  # the plot below names K
            top.showGrid(x=True, y=True, alpha=0.25)
            self.bic_curves.append(
                top.plot([], [], pen=style.MODEL_COLOR, symbol="o", symbolSize=6)
            )
            chosen = pg.InfiniteLine(
                0.0,
                angle=90,
                pen=pg.mkPen(style.ERROR_COLOR, width=1.5),
                label="K = {value:.0f}",
                labelOpts={"position": 0.9, "color": style.ERROR_COLOR},
            )
            top.addItem(chosen)
            self.chosen_lines.append(chosen)
            bottom = self.addPlot(row=1, col=col)
            bottom.disableAutoRange()
            bottom.setXLink(top)
            bottom.setLabel("bottom", "number of components K")
            fixed_layout(bottom)
            bottom.showGrid(x=True, y=True, alpha=0.25)
            self.heldout_curves.append(
                bottom.plot([], [], pen=style.ARM_COLORS[0], symbol="s", symbolSize=6)
            )
            line = pg.InfiniteLine(0.0, angle=90, pen=style.ERROR_COLOR)
            bottom.addItem(line)
            self._heldout_lines.append(line)
            self._plots.append((top, bottom))
        equal_columns(self, columns)

    def show_sweeps(self, sweeps: Sequence[BicSweep]) -> None:
        """Draw every sweep (see :meth:`show_sweep` to draw them one at a time)."""
        self.prepare(len(sweeps))
        for i, sweep in enumerate(sweeps):
            self.show_sweep(i, sweep)

    def prepare(self, columns: int) -> None:
        """Have ``columns`` columns (rebuilt only if the count differs)."""
        if columns != len(self._plots):
            self._build(columns)

    def show_sweep(self, i: int, sweep: BicSweep) -> None:
        """Draw one GMM's sweep in column ``i``."""
        top, bottom = self._plots[i]
        top.setTitle(sweep.name)
        ks = np.array(sorted(sweep.bic), dtype=float)
        bic = np.array([sweep.bic[int(k)] for k in ks])
        self.bic_curves[i].setData(ks, bic)
        if ks.size:
            top.setXRange(ks[0] - 0.5, ks[-1] + 0.5, padding=0.0)
            top.setYRange(float(bic.min()), float(bic.max()), padding=0.1)
        self.chosen_lines[i].setValue(sweep.chosen_k)
        self._heldout_lines[i].setValue(sweep.chosen_k)
        self._heldout_lines[i].setVisible(bool(sweep.heldout))
        if sweep.heldout:
            hk = np.array(sorted(sweep.heldout), dtype=float)
            err = np.array([sweep.heldout[int(k)] for k in hk])
            bottom.setLabel("left", f"held-out error ({sweep.heldout_unit})")
            self.heldout_curves[i].setData(hk, err)
            bottom.setYRange(float(err.min()), float(err.max()), padding=0.1)
        else:
            bottom.setLabel("left", "held-out error —")
            self.heldout_curves[i].setData([], [])


@dataclass(frozen=True)
class HeatMap:
    """Values on a regular (φ, ψ) grid, display units.

    Attributes
    ----------
    title, unit : str
    phi, psi : ndarray, shapes (P,) and (S,)
        Grid axes, degrees, increasing.
    values : ndarray, shape (S, P)
        ``values[j, i]`` at ``(phi[i], psi[j])``.
    psi_trained : tuple of float, optional
        ψ range of the demonstrations, drawn as two dashed lines.
    x_label : str
    """

    title: str
    unit: str
    phi: FloatArray
    psi: FloatArray
    values: FloatArray
    psi_trained: tuple[float, float] | None = None
    x_label: str = "φ (deg)"


class HeatMaps(pg.GraphicsLayoutWidget):
    """The paper's surfaces r(φ, ψ) and θ(φ, ψ) as colour maps, one per output. Built once for
    ``n_maps`` maps (another count rebuilds it), then updated with new images."""

    COLUMNS = 2

    def __init__(self, n_maps: int = 4, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.images: list[pg.ImageItem] = []
        self._plots: list[pg.PlotItem] = []
        self._bars: list[pg.ColorBarItem] = []
        self._bounds: list[tuple[pg.InfiniteLine, ...]] = []
        self._build(n_maps)

    def _build(self, n_maps: int) -> None:
        self.clear()
        self.images, self._plots, self._bars, self._bounds = [], [], [], []
        cmap = pg.colormap.get("viridis")
        dashed = pg.mkPen("w", width=1, style=QtCore.Qt.PenStyle.DashLine)
        for i in range(n_maps):
            row, col = divmod(i, self.COLUMNS)
            plot = self.addPlot(row=row, col=2 * col)
            plot.disableAutoRange()
            plot.setLabel("left", "ψ elbow angle (deg)")
            fixed_layout(plot)
            plot.invertX(True)
            image = pg.ImageItem(axisOrder="col-major")
            image.setColorMap(cmap)
            plot.addItem(image)
            bounds = (
                pg.InfiniteLine(0.0, angle=0, pen=dashed),
                pg.InfiniteLine(0.0, angle=0, pen=dashed),
            )
            for line in bounds:
                line.setVisible(False)
                plot.addItem(line)
            bar = pg.ColorBarItem(values=(0.0, 1.0), colorMap=cmap, interactive=False, width=14)
            bar.setImageItem(image)
            self.addItem(bar, row=row, col=2 * col + 1)
            self.images.append(image)
            self._plots.append(plot)
            self._bars.append(bar)
            self._bounds.append(bounds)

    def show_maps(self, maps: Sequence[HeatMap]) -> None:
        """Draw every map (see :meth:`show_map` to draw them one at a time)."""
        self.prepare(len(maps))
        for i, heat in enumerate(maps):
            self.show_map(i, heat)

    def prepare(self, n_maps: int) -> None:
        """Have ``n_maps`` maps (rebuilt only if the count differs)."""
        if n_maps != len(self.images):
            self._build(n_maps)

    def show_map(self, i: int, heat: HeatMap) -> None:
        """Draw one map in place ``i``."""
        plot, image, bar = self._plots[i], self.images[i], self._bars[i]
        plot.setTitle(heat.title)
        plot.setLabel("bottom", heat.x_label)
        values = np.asarray(heat.values, dtype=float)
        finite = values[np.isfinite(values)]
        levels = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        image.setImage(values.T, autoLevels=False, levels=levels)
        dphi = (heat.phi[-1] - heat.phi[0]) / max(len(heat.phi) - 1, 1)
        dpsi = (heat.psi[-1] - heat.psi[0]) / max(len(heat.psi) - 1, 1)
        rect = QtCore.QRectF(
            heat.phi[0] - dphi / 2,
            heat.psi[0] - dpsi / 2,
            heat.phi[-1] - heat.phi[0] + dphi,
            heat.psi[-1] - heat.psi[0] + dpsi,
        )
        image.setRect(rect)
        plot.setRange(rect, padding=0.02)
        bar.setLevels(levels)
        bar.axis.setLabel(heat.unit)
        for line, bound in zip(self._bounds[i], heat.psi_trained or (None, None), strict=True):
            line.setVisible(bound is not None)
            if bound is not None:
                line.setValue(bound)
