"""Plots of a training run: BIC per K, GMR mean ±2σ over the demonstrations, r/θ heat maps.

Each widget takes plain arrays (what the policy and its training report hold) and draws them;
none of them fits or evaluates anything itself.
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


class BicPlots(pg.GraphicsLayoutWidget):
    """One column per GMM: BIC against K on top, held-out error against K below."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.bic_curves: list[pg.PlotDataItem] = []
        self.heldout_curves: list[pg.PlotDataItem] = []
        self.chosen_lines: list[pg.InfiniteLine] = []
        self.setMinimumHeight(260)

    def show_sweeps(self, sweeps: Sequence[BicSweep]) -> None:
        self.clear()
        self.bic_curves, self.heldout_curves, self.chosen_lines = [], [], []
        for col, sweep in enumerate(sweeps):
            ks = np.array(sorted(sweep.bic), dtype=float)
            bic = np.array([sweep.bic[int(k)] for k in ks])
            top = self.addPlot(row=0, col=col, title=sweep.name)
            top.setLabel("left", "BIC")
            top.showGrid(x=True, y=True, alpha=0.25)
            curve = top.plot(ks, bic, pen=style.MODEL_COLOR, symbol="o", symbolSize=6)
            self.bic_curves.append(curve)
            chosen = pg.InfiniteLine(
                sweep.chosen_k,
                angle=90,
                pen=pg.mkPen(style.ERROR_COLOR, width=1.5),
                label=f"K = {sweep.chosen_k}",
                labelOpts={"position": 0.9, "color": style.ERROR_COLOR},
            )
            top.addItem(chosen)
            self.chosen_lines.append(chosen)
            bottom = self.addPlot(row=1, col=col)
            bottom.setXLink(top)
            bottom.setLabel("bottom", "number of components K")
            bottom.showGrid(x=True, y=True, alpha=0.25)
            if sweep.heldout:
                hk = np.array(sorted(sweep.heldout), dtype=float)
                err = np.array([sweep.heldout[int(k)] for k in hk])
                bottom.setLabel("left", f"held-out error ({sweep.heldout_unit})")
                self.heldout_curves.append(
                    bottom.plot(hk, err, pen=style.ARM_COLORS[0], symbol="s", symbolSize=6)
                )
                bottom.addItem(pg.InfiniteLine(sweep.chosen_k, angle=90, pen=style.ERROR_COLOR))
            else:
                bottom.setLabel("left", "held-out error —")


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


class MeanBandPlots(pg.GraphicsLayoutWidget):
    """A grid of plots: grey demonstrations, the model mean and a ±2σ band on each."""

    COLUMNS = 3

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.mean_curves: list[pg.PlotDataItem] = []
        self.demo_curves: list[list[pg.PlotDataItem]] = []
        self.measured_curves: list[pg.PlotDataItem] = []

    def show_panels(
        self,
        panels: Sequence[CurvePanel],
        demo_psi_deg: Sequence[float] = (),
        psi_deg: float | None = None,
    ) -> None:
        """Draw ``panels``; with ``demo_psi_deg`` also a plot of the demonstrations' elbow
        angles and the angle the panels are drawn at (``psi_deg``)."""
        self.clear()
        self.mean_curves, self.demo_curves, self.measured_curves = [], [], []
        if demo_psi_deg:
            n = len(panels)
            plot = self.addPlot(row=n // self.COLUMNS, col=n % self.COLUMNS)
            plot.setTitle("elbow angles of the demonstrations")
            plot.setLabel("bottom", "demonstration")
            plot.setLabel("left", "ψ (deg)")
            plot.showGrid(x=False, y=True, alpha=0.2)
            index = np.arange(1, len(demo_psi_deg) + 1, dtype=float)
            plot.plot(
                index,
                np.asarray(demo_psi_deg),
                pen=None,
                symbol="o",
                symbolSize=8,
                symbolBrush=style.DEMO_COLOR[:3],
            )
            if psi_deg is not None:
                plot.addItem(
                    pg.InfiniteLine(
                        psi_deg,
                        angle=0,
                        pen=style.MODEL_COLOR,
                        label=f"shown: {psi_deg:.1f}°",
                        labelOpts={
                            "position": 0.92,
                            "color": style.MODEL_COLOR,
                            "anchors": [(1, 1), (1, 1)],
                        },
                    )
                )
            plot.setXRange(0.5, len(demo_psi_deg) + 0.5, padding=0)
            plot.getAxis("bottom").setTicks([[(float(i), str(int(i))) for i in index]])
        for i, panel in enumerate(panels):
            plot = self.addPlot(row=i // self.COLUMNS, col=i % self.COLUMNS, title=panel.title)
            plot.setLabel("bottom", panel.x_label)
            plot.setLabel("left", panel.y_label)
            plot.showGrid(x=True, y=True, alpha=0.2)
            demo_pen = pg.mkPen(style.DEMO_COLOR, width=1)
            self.demo_curves.append([plot.plot(x, y, pen=demo_pen) for x, y in panel.demos])
            upper = plot.plot(panel.x, panel.mean + 2 * panel.std, pen=None)
            lower = plot.plot(panel.x, panel.mean - 2 * panel.std, pen=None)
            plot.addItem(pg.FillBetweenItem(upper, lower, brush=style.band_brush(panel.arm)))
            self.mean_curves.append(
                plot.plot(panel.x, panel.mean, pen=style.arm_pen(panel.arm, 2.5))
            )
            if panel.measured is not None:
                dashed = pg.mkPen(style.MODEL_COLOR, width=1.5, style=QtCore.Qt.PenStyle.DashLine)
                self.measured_curves.append(plot.plot(*panel.measured, pen=dashed))
            plot.invertX(panel.x_label.startswith("φ"))  # the sleeve goes from +90° to −90°
            ys = [panel.mean - 2 * panel.std, panel.mean + 2 * panel.std]
            ys += [y for _, y in panel.demos]
            if panel.measured is not None and panel.measured[1].size:
                ys.append(panel.measured[1])
            low = min(float(np.nanmin(y)) for y in ys)
            high = max(float(np.nanmax(y)) for y in ys)
            plot.setYRange(low, high, padding=0.08)
            if i == 0:
                legend = plot.addLegend(offset=(5, 5))
                legend.addItem(self.demo_curves[-1][0] if self.demo_curves[-1] else upper, "demos")
                legend.addItem(self.mean_curves[-1], panel.model_label)
                if self.measured_curves:
                    legend.addItem(self.measured_curves[-1], "measured")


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
    """The paper's surfaces r(φ, ψ) and θ(φ, ψ) as colour maps, one per output."""

    COLUMNS = 2

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.images: list[pg.ImageItem] = []

    def show_maps(self, maps: Sequence[HeatMap]) -> None:
        self.clear()
        self.images = []
        cmap = pg.colormap.get("viridis")
        for i, heat in enumerate(maps):
            row, col = divmod(i, self.COLUMNS)
            plot = self.addPlot(row=row, col=2 * col, title=heat.title)
            plot.setLabel("bottom", heat.x_label)
            plot.setLabel("left", "ψ elbow angle (deg)")
            image = pg.ImageItem(np.asarray(heat.values, dtype=float).T, axisOrder="col-major")
            image.setColorMap(cmap)
            dphi = (heat.phi[-1] - heat.phi[0]) / max(len(heat.phi) - 1, 1)
            dpsi = (heat.psi[-1] - heat.psi[0]) / max(len(heat.psi) - 1, 1)
            image.setRect(
                QtCore.QRectF(
                    heat.phi[0] - dphi / 2,
                    heat.psi[0] - dpsi / 2,
                    heat.phi[-1] - heat.phi[0] + dphi,
                    heat.psi[-1] - heat.psi[0] + dpsi,
                )
            )
            plot.addItem(image)
            plot.invertX(True)
            if heat.psi_trained is not None:
                for bound in heat.psi_trained:
                    plot.addItem(
                        pg.InfiniteLine(
                            bound,
                            angle=0,
                            pen=pg.mkPen("w", width=1, style=QtCore.Qt.PenStyle.DashLine),
                        )
                    )
            finite = np.asarray(heat.values)[np.isfinite(heat.values)]
            levels = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            bar = pg.ColorBarItem(
                values=levels, colorMap=cmap, label=heat.unit, interactive=False, width=14
            )
            bar.setImageItem(image)
            self.addItem(bar, row=row, col=2 * col + 1)
            self.images.append(image)
