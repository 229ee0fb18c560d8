"""GUI performance: live-plot redraw rate and the longest GUI-thread stall.

Run under the offscreen platform (no display needed)::

    QT_QPA_PLATFORM=offscreen MUJOCO_GL=osmesa .venv/bin/python benchmarks/bench_gui.py

Parts, each printed with a ratio against a reference measured in the same process:

``plot``
    The live plot's highest redraw rate (6 curves x 5,000 samples, new samples every frame)
    against a plain pyqtgraph plot of the same data drawn the straightforward way (auto-ranged
    axes). Both redraw synchronously in a tight loop.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from ui import style
from ui.live_plot import LivePlot

N_SAMPLES = 5000
RATE_HZ = 1000.0


class StallMonitor(QtCore.QObject):
    """Measures how long the GUI thread fails to run its event loop.

    A 2 ms timer notes the time between its firings; the longest gap minus the interval is the
    longest block of the GUI thread (a frozen window lasts at least that long).
    """

    INTERVAL_MS = 2

    def __init__(self) -> None:
        super().__init__()
        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self._timer.setInterval(self.INTERVAL_MS)
        self._timer.timeout.connect(self._tick)
        self._last: float | None = None
        self.longest_s = 0.0
        self.gaps: list[float] = []

    def start(self) -> None:
        self._last = None
        self.longest_s = 0.0
        self.gaps = []
        self._timer.start()

    def stop(self) -> None:
        self._timer.stop()

    def _tick(self) -> None:
        now = time.perf_counter()
        if self._last is not None:
            gap = now - self._last - self.INTERVAL_MS / 1000.0
            self.gaps.append(gap)
            self.longest_s = max(self.longest_s, gap)
        self._last = now

    def percentile_ms(self, q: float) -> float:
        return 1000.0 * float(np.percentile(self.gaps, q)) if self.gaps else 0.0


def _samples(n: int, start: int) -> tuple[np.ndarray, np.ndarray]:
    """A dressing-like sweep: φ falls, r and θ wobble; six columns as the live plot expects."""
    t = (start + np.arange(n)) / RATE_HZ
    phi = np.pi / 2 * np.cos(0.2 * t)
    r = 0.12 + 0.02 * np.sin(3.0 * t)
    theta = 1.4 + 0.1 * np.cos(2.0 * t)
    return t, np.column_stack([r, theta, phi, r + 0.01, theta - 0.05, phi - 0.1])


def _rate(step: Callable[[int], None], seconds: float) -> float:
    frames = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        step(frames)
        frames += 1
    return frames / (time.perf_counter() - start)


def bench_plot(app: QtWidgets.QApplication, seconds: float) -> None:
    new_per_frame = int(RATE_HZ / 60)

    reference = pg.GraphicsLayoutWidget()
    reference.resize(1000, 600)
    curves = []
    for row in range(3):
        plot = reference.addPlot(row=row, col=0)
        curves += [plot.plot(pen=style.arm_pen(arm)) for arm in range(2)]
    reference.show()
    t_all, v_all = _samples(N_SAMPLES + 200_000, 0)

    def reference_step(frame: int) -> None:
        lo = frame * new_per_frame
        t, v = t_all[lo : lo + N_SAMPLES], v_all[lo : lo + N_SAMPLES]
        for i, curve in enumerate(curves):
            curve.setData(t, v[:, (i % 2) * 3 + (2, 0, 1)[i // 2]])
        reference.viewport().repaint()
        app.processEvents()

    live = LivePlot(capacity=N_SAMPLES, window_s=N_SAMPLES / RATE_HZ)
    live.resize(1000, 600)
    live.show()
    live.buffer.extend(t_all[:N_SAMPLES], v_all[:N_SAMPLES])

    def live_step(frame: int) -> None:
        lo = N_SAMPLES + frame * new_per_frame
        live.buffer.extend(t_all[lo : lo + new_per_frame], v_all[lo : lo + new_per_frame])
        live.refresh()
        live.view.viewport().repaint()
        app.processEvents()

    app.processEvents()
    ref_fps = _rate(reference_step, seconds)
    live_fps = _rate(live_step, seconds)
    points = live.point_counts()
    print(f"plot   6 curves x {N_SAMPLES} samples, {new_per_frame} new samples per frame")
    print(f"       plain pyqtgraph (auto-ranged): {ref_fps:7.1f} redraws/s")
    print(f"       LivePlot:                      {live_fps:7.1f} redraws/s")
    print(f"       ratio LivePlot / plain:        {live_fps / ref_fps:7.2f}x  (points {points[0]})")
    reference.close()
    live.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="length of each measurement")
    parser.add_argument("parts", nargs="*", default=[], help="plot (default: all)")
    args = parser.parse_args(argv)
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    assert isinstance(app, QtWidgets.QApplication)
    style.apply(app)
    parts = set(args.parts or ["plot"])
    if "plot" in parts:
        bench_plot(app, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
