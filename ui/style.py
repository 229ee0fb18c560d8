"""Colours, pens and the application style sheet, applied once when the app starts."""

from __future__ import annotations

from importlib import resources

import pyqtgraph as pg
from PySide6 import QtGui, QtWidgets

#: One colour per arm everywhere in the app: arm 1 (the paper's robot arm 1, the single-arm
#: baseline's arm) and arm 2.
ARM_COLORS = ("#1f6fd1", "#e8731a")
ARM_NAMES = ("arm 1", "arm 2")
#: Demonstrations drawn behind model output.
DEMO_COLOR = (120, 120, 120, 110)
#: Model output (GMR mean) and its ±2σ band.
MODEL_COLOR = "#111111"
BAND_ALPHA = 60
ERROR_COLOR = "#b3261e"
OK_COLOR = "#1b7f3b"


def arm_pen(arm: int, width: float = 1.0) -> QtGui.QPen:
    return pg.mkPen(ARM_COLORS[arm], width=width)


def band_brush(arm: int) -> QtGui.QBrush:
    color = QtGui.QColor(ARM_COLORS[arm])
    color.setAlpha(BAND_ALPHA)
    return QtGui.QBrush(color)


def configure_pyqtgraph() -> None:
    """Global pyqtgraph options; call once after the QApplication exists."""
    pg.setConfigOptions(background="w", foreground="#222222", antialias=False)


def apply(app: QtWidgets.QApplication) -> None:
    """Style the whole application (pyqtgraph options and ``app.qss``)."""
    configure_pyqtgraph()
    app.setStyle("Fusion")
    font = app.font()
    font.setPointSizeF(max(font.pointSizeF(), 10.0))
    app.setFont(font)
    app.setStyleSheet(resources.files("ui").joinpath("app.qss").read_text(encoding="utf-8"))
