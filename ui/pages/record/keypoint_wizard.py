"""The keypoint wizard: wrist → elbow → shoulder, then ψ and the dressing frame.

The operator brings an end effector to each keypoint and presses *Capture* (or K). The point is
taken by ``capture(name, arm)`` — in the app the recorder's own keypoint step, which stores it in
the session — so the wizard works the same on the real arms (moved by hand) and on the twin
(teleoperated). Once the three exist the frame is drawn from
:meth:`DressingFrame.from_keypoints`; a refused keypoint (:class:`GeometryError`, from the
recorder or from the frame) is shown with the reason and must be captured again.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.errors import GeometryError
from dresscapture.geometry import KEYPOINT_NAMES, DressingFrame
from ui import style
from ui.workers.tasks import describe_error

FloatArray = NDArray[np.float64]
PointSource = Callable[[str, int], FloatArray]
"""``capture(keypoint name, arm) -> world position (3,)``; raises GeometryError to refuse."""


class FrameDrawing(pg.PlotWidget):
    """The arm and its dressing frame, drawn in the arm's plane (frame x right, y up)."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMenuEnabled(False)
        self.setAspectLocked(True)
        self.hideButtons()
        self.setLabel("bottom", "frame x (cm)")
        self.setLabel("left", "frame y (cm)")
        self.showGrid(x=True, y=True, alpha=0.2)
        self.setMinimumHeight(200)
        self._items: list[pg.GraphicsObject] = []
        self.getPlotItem().setVisible(False)  # nothing to draw before the three keypoints

    def clear_frame(self) -> None:
        for item in self._items:
            self.removeItem(item)
        self._items = []
        self.getPlotItem().setVisible(False)

    def show_frame(self, frame: DressingFrame) -> None:
        """Draw the keypoints, the frame's origin and x / y axes, and the φ sweep, in cm."""
        self.clear_frame()
        self.getPlotItem().setVisible(True)
        pts = frame.transform_world_to_frame(np.stack([frame.wrist, frame.elbow, frame.shoulder]))
        xy = 100.0 * pts[:, :2]
        reach = float(np.max(np.linalg.norm(xy, axis=1)))
        sweep = np.linspace(np.pi / 2, -np.pi / 2, 60)
        radius = 0.55 * reach
        self._add(
            pg.PlotDataItem(
                radius * np.cos(sweep),
                radius * np.sin(sweep),
                pen=pg.mkPen("#7b1fa2", width=1, style=QtCore.Qt.PenStyle.DashLine),
            )
        )
        self._add(
            pg.ArrowItem(pos=(0.0, -radius), angle=180, headLen=10, brush="#7b1fa2", pen=None)
        )
        self._add_text("φ: +90° → 0° → −90°", radius * 1.1, -radius * 0.5, "#7b1fa2", (0, 0.5))
        arm = pg.PlotDataItem(
            xy[:, 0], xy[:, 1], pen=pg.mkPen("#444444", width=3), symbol="o", symbolSize=9
        )
        self._add(arm)
        anchors = ((1.1, 0.5), (-0.15, 0.5), (1.1, 0.5))
        for name, (x, y), anchor in zip(KEYPOINT_NAMES, xy, anchors, strict=True):
            self._add_text(name, x, y, anchor=anchor, bold=True)
        length = 0.6 * float(np.linalg.norm(xy[1]))  # x points at the elbow: stop short of it
        for axis, colour, label in (((1.0, 0.0), "#c62828", "x"), ((0.0, 1.0), "#2e7d32", "y")):
            end = np.array(axis) * length
            self._add(pg.PlotDataItem([0, end[0]], [0, end[1]], pen=pg.mkPen(colour, width=2)))
            self._add_text(label, end[0], end[1], colour=colour, anchor=(0.5, 1.0))
        self._add_text("O", 0.0, 0.0, anchor=(1.3, 0.0))
        self.setXRange(-0.6 * reach, 0.9 * reach)
        self.setYRange(-1.1 * reach, 1.1 * reach)

    def _add(self, item: pg.GraphicsObject) -> None:
        self.addItem(item)
        self._items.append(item)

    def _add_text(
        self,
        text: str,
        x: float,
        y: float,
        colour: str = "#222222",
        anchor: tuple[float, float] = (0.5, 0.5),
        bold: bool = False,
    ) -> None:
        item = pg.TextItem(text, color=colour, anchor=anchor)
        if bold:
            font = QtGui.QFont()
            font.setBold(True)
            font.setPointSize(11)
            item.setFont(font)
        item.setPos(float(x), float(y))
        self._add(item)


class KeypointWizard(QtWidgets.QGroupBox):
    """Capture the three keypoints in order; emits :attr:`frame_ready` with the frame."""

    frame_ready = QtCore.Signal(object)  # DressingFrame
    frame_cleared = QtCore.Signal()
    arm_changed = QtCore.Signal(int)  # which arm measures

    def __init__(
        self, read_point: PointSource | None = None, parent: QtWidgets.QWidget | None = None
    ) -> None:
        super().__init__("Arm keypoints", parent)
        self._read_point = read_point
        self._points: list[FloatArray] = []
        self.frame: DressingFrame | None = None

        self.arm_choice = QtWidgets.QComboBox()
        self.arm_choice.addItems([f"touch with {name}" for name in style.ARM_NAMES])
        self.arm_choice.currentIndexChanged.connect(self.arm_changed)
        self.capture_button = QtWidgets.QPushButton()
        self.capture_button.setObjectName("primaryButton")
        self.capture_button.clicked.connect(self.capture)
        self.undo_button = QtWidgets.QPushButton("Back")
        self.undo_button.clicked.connect(self.undo)
        self.restart_button = QtWidgets.QPushButton("Start over")
        self.restart_button.clicked.connect(self.restart)
        self.rows = {name: QtWidgets.QLabel("—") for name in KEYPOINT_NAMES}
        self.psi_label = QtWidgets.QLabel("ψ —")
        self.psi_label.setObjectName("bigValue")
        self.message = QtWidgets.QLabel()
        self.message.setWordWrap(True)
        self.drawing = FrameDrawing()
        self.drawing_hint = QtWidgets.QLabel(
            "The arm and its dressing frame are drawn here once wrist, elbow and shoulder exist."
        )
        self.drawing_hint.setObjectName("hint")
        self.drawing_hint.setWordWrap(True)

        grid = QtWidgets.QFormLayout()
        for name, label in self.rows.items():
            label.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
            grid.addRow(f"{name}:", label)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.capture_button, 2)
        buttons.addWidget(self.undo_button, 1)
        buttons.addWidget(self.restart_button, 1)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addWidget(self.arm_choice)
        layout.addLayout(grid)
        layout.addLayout(buttons)
        layout.addWidget(self.message)
        layout.addWidget(self.psi_label)
        layout.addWidget(self.drawing_hint)
        layout.addWidget(self.drawing, 1)
        self._update()

    @property
    def arm(self) -> int:
        """The arm whose end effector touches the keypoints (0 or 1)."""
        return self.arm_choice.currentIndex()

    @property
    def step(self) -> int:
        """Index of the next keypoint to capture (3 when all are captured)."""
        return len(self._points)

    def set_source(self, read_point: PointSource | None) -> None:
        """Where captured points come from (``None`` disables capturing)."""
        self._read_point = read_point
        self._update()

    def set_keypoints(self, wrist: FloatArray, elbow: FloatArray, shoulder: FloatArray) -> bool:
        """Show keypoints captured elsewhere (the scripted expert's touches, a previous trial's);
        False if they define no frame."""
        self._points = [np.asarray(p, dtype=np.float64) for p in (wrist, elbow, shoulder)]
        return self._build()

    @QtCore.Slot()
    def capture(self) -> None:
        """Capture the current keypoint from ``read_point``."""
        if self._read_point is None or self.step >= len(KEYPOINT_NAMES):
            return
        name = KEYPOINT_NAMES[self.step]
        try:
            point = np.asarray(self._read_point(name, self.arm), dtype=np.float64).reshape(3)
        except GeometryError as error:
            self._show_message(f"Refused the {name}: {error}", True)
            self._update()
            return
        except Exception as error:
            self._show_message(f"Could not read the end effector: {describe_error(error)}", True)
            return
        self._points.append(point)
        if self.step < len(KEYPOINT_NAMES):
            self._show_message(f"{KEYPOINT_NAMES[self.step - 1]} captured.", False)
            self._update()
        else:
            self._build()

    @QtCore.Slot()
    def undo(self) -> None:
        if self._points:
            self._points.pop()
            self._discard_frame()
            self._show_message("", False)
            self._update()

    @QtCore.Slot()
    def restart(self) -> None:
        self._points = []
        self._discard_frame()
        self._show_message("", False)
        self._update()

    def _build(self) -> bool:
        try:
            frame = DressingFrame.from_keypoints(*self._points)
        except GeometryError as error:
            refused = KEYPOINT_NAMES[len(self._points) - 1]
            self._points.pop()
            self._discard_frame()
            self._show_message(f"Refused the {refused}: {error}", True)
            self._update()
            return False
        self.frame = frame
        self.drawing.show_frame(frame)
        self._show_message("Dressing frame ready.", False)
        self._update()
        self.frame_ready.emit(frame)
        return True

    def _discard_frame(self) -> None:
        if self.frame is not None:
            self.frame = None
            self.drawing.clear_frame()
            self.frame_cleared.emit()

    def _show_message(self, text: str, error: bool) -> None:
        self.message.setText(text)
        colour = style.ERROR_COLOR if error else style.OK_COLOR
        self.message.setStyleSheet(f"color: {colour};")

    def _update(self) -> None:
        for i, name in enumerate(KEYPOINT_NAMES):
            if i < len(self._points):
                mm = np.round(1000.0 * self._points[i]) + 0.0  # + 0.0: no "-0"
                text = f"({mm[0]:.0f}, {mm[1]:.0f}, {mm[2]:.0f}) mm"
            else:
                text = "← next" if i == self.step else "—"
            self.rows[name].setText(text)
        done = self.step >= len(KEYPOINT_NAMES)
        self.capture_button.setText(
            "All captured" if done else f"Capture {KEYPOINT_NAMES[self.step]} [K]"
        )
        self.capture_button.setEnabled(not done and self._read_point is not None)
        self.undo_button.setEnabled(bool(self._points))
        self.psi_label.setText(
            f"ψ = {np.rad2deg(self.frame.psi):.1f}°" if self.frame is not None else "ψ —"
        )
        self.drawing_hint.setVisible(self.frame is None)
