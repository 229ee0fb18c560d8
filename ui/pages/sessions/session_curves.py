"""A recorded session's φ / r / θ curves with a time cursor that can be dragged or played.

Whole recordings are long (minutes at 1 kHz): the curves are drawn once with pyqtgraph's
peak downsampling and clipping to the visible range, and the cursor is a movable line whose
position shows the values of both arms at that instant.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6 import QtCore, QtWidgets

from dresscapture.session.reader import Event, Session
from dresscapture.session.records import EventKind
from ui import style
from ui.widgets.spherical_plots import PANELS, add_panels, point_counts

FloatArray = NDArray[np.float64]


#: Events drawn on a session's curves.
_MARKED = {
    EventKind.KEYPOINT_CAPTURED.value,
    EventKind.DEMONSTRATION_START.value,
    EventKind.DEMONSTRATION_END.value,
    EventKind.PATH_STARTED.value,
    EventKind.STOP_BUTTON.value,
}


def session_spherical(session: Session) -> tuple[FloatArray, FloatArray]:
    """Times since the start (N,) and r, θ, φ of both arms (N, 2, 3) in the session's frame."""
    keypoints = session.summary.keypoints
    if keypoints is None:
        raise ValueError(
            f"session {session.summary.session_id} has no arm keypoints, so φ, r and θ are not "
            "defined for it"
        )
    frame = keypoints.frame
    times = session.arms[0].time
    spherical = np.stack([frame.to_spherical(arm.ee_position) for arm in session.arms[:2]], axis=1)
    return times - times[0], spherical


_EVENT_LABELS = {
    EventKind.DEMONSTRATION_START.value: "demo start",
    EventKind.DEMONSTRATION_END.value: "demo end",
    EventKind.PATH_STARTED.value: "replay start",
    EventKind.STOP_BUTTON.value: "STOP",
}


def _event_label(event: Event) -> str:
    if event.kind == EventKind.KEYPOINT_CAPTURED.value:
        return event.message or "keypoint"
    return _EVENT_LABELS.get(event.kind, event.kind.replace("_", " "))


class SessionCurves(QtWidgets.QWidget):
    """Three plots sharing a time axis, one curve per arm, a cursor across all three."""

    cursor_moved = QtCore.Signal(float)  # seconds since the start

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.view = pg.GraphicsLayoutWidget()
        self.plots, self.curves = add_panels(
            self.view, "time since the start of the recording (s)", legend_offset=(10, -10)
        )
        self.cursors: list[pg.InfiniteLine] = []
        for plot in self.plots:
            cursor = pg.InfiniteLine(0.0, angle=90, movable=True, pen=pg.mkPen("#c62828", width=2))
            cursor.sigPositionChanged.connect(self._cursor_dragged)
            plot.addItem(cursor)
            self.cursors.append(cursor)
        self.readout = QtWidgets.QLabel("—")
        self.readout.setObjectName("hint")
        self.play_button = QtWidgets.QPushButton("▶ Play")
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self._play_toggled)
        bar = QtWidgets.QHBoxLayout()
        bar.addWidget(self.play_button)
        bar.addWidget(self.readout, 1)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.view, 1)
        layout.addLayout(bar)
        self._times = np.zeros(0)
        self._values = np.zeros((0, 2, 3))
        self._markers: list[pg.InfiniteLine] = []
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(33)
        self._timer.timeout.connect(self._advance)
        self._clock = QtCore.QElapsedTimer()
        self._play_from = 0.0

    @property
    def cursor_time(self) -> float:
        return float(self.cursors[0].value())

    def set_events(self, events: Sequence[tuple[float, str]]) -> None:
        """Mark events (seconds since the start, label) with dashed lines across the plots."""
        for line in self._markers:
            line.getViewBox().removeItem(line) if line.getViewBox() else None
        self._markers = []
        pen = pg.mkPen("#7b1fa2", width=1, style=QtCore.Qt.PenStyle.DashLine)
        for t, label in events:
            for row, plot in enumerate(self.plots):
                line = pg.InfiniteLine(
                    t,
                    angle=90,
                    pen=pen,
                    label=label if row == 0 else None,
                    labelOpts={
                        "position": 0.96,
                        "color": "#7b1fa2",
                        "anchors": [(0, 0), (1, 0)],  # left of the line near the right edge
                        "fill": (255, 255, 255, 200),
                    },
                )
                plot.addItem(line)
                self._markers.append(line)

    def clear(self) -> None:
        self.play_button.setChecked(False)
        self.set_events([])
        self._times = np.zeros(0)
        self._values = np.zeros((0, 2, 3))
        for curve in self.curves:
            curve.setData([], [])
        self.readout.setText("—")

    def show_session(self, session: Session) -> str:
        """Draw a whole recording with its events; returns a title line for it (HTML).

        Raises ValueError when the session has no keypoints (no φ, r, θ)."""
        times, spherical = session_spherical(session)
        self.set_series(times, spherical)
        start = float(session.arms[0].time[0])
        self.set_events(
            [(e.time - start, _event_label(e)) for e in session.events if e.kind in _MARKED]
        )
        summary = session.summary
        psi = "" if summary.psi is None else f", ψ = {np.rad2deg(summary.psi):.1f}°"
        return (
            f"<b>{summary.session_id}</b> — {summary.trial.kind}, {summary.trial.garment.kind} "
            f"garment{psi}, {times.size} samples over {times[-1]:.1f} s"
        )

    def set_series(self, times: FloatArray, spherical: FloatArray) -> None:
        """Show a recording.

        Parameters
        ----------
        times : ndarray, shape (N,)
            Seconds since the start of the recording.
        spherical : ndarray, shape (N, 2, 3)
            ``r`` (m), ``theta``, ``phi`` (rad) of both arms.
        """
        self.play_button.setChecked(False)
        self._times = np.asarray(times, dtype=np.float64)
        self._values = np.asarray(spherical, dtype=np.float64)
        for row, panel in enumerate(PANELS):
            for arm in range(2):
                y = self._values[:, arm, panel.column] * panel.scale
                self.curves[2 * row + arm].setData(self._times, y, connect=panel.connect(y))
        for plot in self.plots:
            plot.enableAutoRange()
        self.set_cursor(float(self._times[0]) if self._times.size else 0.0)

    def point_counts(self) -> list[int]:
        """Samples held by each of the six curves."""
        return point_counts(self.curves)

    def set_cursor(self, t: float) -> None:
        """Move the cursor to time ``t`` (s), clipped to the recording."""
        if self._times.size:
            t = float(np.clip(t, self._times[0], self._times[-1]))
        for cursor in self.cursors:
            cursor.blockSignals(True)
            cursor.setValue(t)
            cursor.blockSignals(False)
        self._show_values(t)
        self.cursor_moved.emit(t)

    def values_at(self, t: float) -> FloatArray:
        """``(2, 3)`` r, θ, φ of both arms at the sample nearest ``t``."""
        if not self._times.size:
            raise ValueError("no recording is shown")
        index = int(np.clip(np.searchsorted(self._times, t), 0, self._times.size - 1))
        return self._values[index]

    def _cursor_dragged(self, line: pg.InfiniteLine) -> None:
        self.set_cursor(float(line.value()))

    def _show_values(self, t: float) -> None:
        if not self._times.size:
            self.readout.setText("—")
            return
        v = self.values_at(t)
        parts = [f"t = {t:.2f} s"]
        for arm in range(2):
            r, theta, phi = v[arm]
            parts.append(
                f"{style.ARM_NAMES[arm]}: φ {np.rad2deg(phi):+.1f}°, r {r * 100:.1f} cm, "
                f"θ {np.rad2deg(theta):.1f}°"
            )
        self.readout.setText("   ".join(parts))

    def _play_toggled(self, playing: bool) -> None:
        if playing and self._times.size:
            if self.cursor_time >= self._times[-1]:
                self.set_cursor(float(self._times[0]))
            self._play_from = self.cursor_time
            self._clock.start()
            self._timer.start()
            self.play_button.setText("❚❚ Pause")
        else:
            self._timer.stop()
            self.play_button.setText("▶ Play")
            if playing:
                self.play_button.setChecked(False)

    def _advance(self) -> None:
        t = self._play_from + self._clock.elapsed() / 1000.0
        self.set_cursor(t)
        if t >= self._times[-1]:
            self.play_button.setChecked(False)
