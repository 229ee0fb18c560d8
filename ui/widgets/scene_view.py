"""The twin's 3-D view: frames from a render thread, orbited with the mouse.

:class:`SceneView` paints the newest frame of its :class:`~ui.workers.render_worker.RenderWorker`
scaled to its size — rendered in the view's aspect ratio (the renderer is remade when the view's
shape settles) — shows the achieved frame rate, and turns mouse drags and the wheel into an
:class:`~dresscapture.sim.render.OrbitCamera` (the twin renderer's camera, degrees) the worker
reads before each frame. Rendering pauses while the view is hidden.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.sim.render import OrbitCamera
from ui.workers.render_worker import PIXEL_BUDGET, RendererFactory, RenderWorker, render_size


class SceneView(QtWidgets.QWidget):
    """Shows the worker's frames; left-drag orbits, the wheel zooms, Shift-drag is reported."""

    failed = QtCore.Signal(str)
    view_drag = QtCore.Signal(float, float)  # pixels right, pixels up (Shift + left drag)

    #: Degrees of orbit per pixel dragged.
    ORBIT_PER_PIXEL = 0.4

    def __init__(
        self,
        factory: RendererFactory | None = None,
        max_fps: float = 30.0,
        pixel_budget: int = PIXEL_BUDGET,
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Expanding
        )
        self.setFocusPolicy(QtCore.Qt.FocusPolicy.ClickFocus)
        self._image: QtGui.QImage | None = None
        self.fps = 0.0
        self.frames_shown = 0
        self._drag: QtCore.QPointF | None = None
        self._message = "no scene"
        self._hint = ""
        self._worker: RenderWorker | None = None
        self._max_fps = max_fps
        self._budget = pixel_budget
        self._resized = QtCore.QTimer(self)  # the renderer is remade once resizing settles
        self._resized.setSingleShot(True)
        self._resized.setInterval(250)
        self._resized.timeout.connect(self._apply_size)
        if factory is not None:
            self.set_renderer(factory)

    @property
    def camera(self) -> OrbitCamera:
        return self._worker.camera if self._worker else OrbitCamera()

    @property
    def frame_size(self) -> tuple[int, int]:
        """Width and height of the newest frame shown, pixels ((0, 0) before the first)."""
        return (0, 0) if self._image is None else (self._image.width(), self._image.height())

    def set_renderer(self, factory: RendererFactory | None, why_none: str = "no scene") -> None:
        """Render with a new renderer (``None`` stops rendering and shows ``why_none``)."""
        self.stop()
        self._image = None
        self._message = "starting the 3-D view…" if factory else why_none
        if factory is not None:
            size = render_size(self.width(), self.height(), self._budget)
            self._worker = RenderWorker(factory, self._max_fps, size)
            self._worker.frame.connect(self._on_frame)
            self._worker.failed.connect(self._on_failed)
            self._worker.set_paused(not self.isVisible())
            self._worker.start()
        self.update()

    def stop(self) -> None:
        """End the render thread (also done when the widget closes)."""
        if self._worker is not None:
            self._worker.stop()
            self._worker = None

    @property
    def hint(self) -> str:
        return self._hint

    def set_hint(self, text: str) -> None:
        """Text drawn along the bottom of the view, over the scene (e.g. the teleoperation
        keys while they apply); empty for none."""
        self._hint = text
        self.update()

    @QtCore.Slot(QtGui.QImage, float)
    def _on_frame(self, image: QtGui.QImage, fps: float) -> None:
        self._image = image
        self.fps = fps
        self.frames_shown += 1
        self.update()

    @QtCore.Slot(str)
    def _on_failed(self, message: str) -> None:
        self._message = message
        self._image = None
        self.update()
        self.failed.emit(message)

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        painter = QtGui.QPainter(self)
        painter.fillRect(self.rect(), QtGui.QColor("#2b2d31"))
        if self._image is None:
            painter.setPen(QtGui.QColor("#e0e0e0"))
            painter.drawText(self.rect(), QtCore.Qt.AlignmentFlag.AlignCenter, self._message)
            self._paint_hint(painter)
            return
        scaled = self._image.size().scaled(self.size(), QtCore.Qt.AspectRatioMode.KeepAspectRatio)
        target = QtCore.QRect(QtCore.QPoint(0, 0), scaled)
        target.moveCenter(self.rect().center())
        painter.setRenderHint(QtGui.QPainter.RenderHint.SmoothPixmapTransform)
        painter.drawImage(target, self._image)
        painter.setPen(QtGui.QColor("white"))
        painter.drawText(
            target.adjusted(8, 6, -8, -6),
            QtCore.Qt.AlignmentFlag.AlignTop | QtCore.Qt.AlignmentFlag.AlignRight,
            f"{self.fps:4.1f} fps · drag: orbit · wheel: zoom · Shift-drag: move arm",
        )
        self._paint_hint(painter)

    def _paint_hint(self, painter: QtGui.QPainter) -> None:
        if not self._hint:
            return
        flags = QtCore.Qt.TextFlag.TextWordWrap | QtCore.Qt.AlignmentFlag.AlignLeft
        area = self.rect().adjusted(10, 0, -10, -8)
        bounds = painter.boundingRect(area, int(flags), self._hint)
        box = QtCore.QRect(area.left(), area.bottom() - bounds.height(), area.width(), 0)
        box.setHeight(bounds.height())
        painter.fillRect(box.adjusted(-6, -4, 6, 4), QtGui.QColor(0, 0, 0, 170))
        painter.setPen(QtGui.QColor("white"))
        painter.drawText(box, int(flags), self._hint)

    def mousePressEvent(self, event: QtGui.QMouseEvent) -> None:
        if event.button() == QtCore.Qt.MouseButton.LeftButton:
            self._drag = event.position()

    def mouseMoveEvent(self, event: QtGui.QMouseEvent) -> None:
        if self._drag is None or self._worker is None:
            return
        delta = event.position() - self._drag
        self._drag = event.position()
        if event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier:
            self.view_drag.emit(delta.x(), -delta.y())
            return
        self._worker.camera = self._worker.camera.orbit(
            -delta.x() * self.ORBIT_PER_PIXEL, -delta.y() * self.ORBIT_PER_PIXEL
        )

    def mouseReleaseEvent(self, event: QtGui.QMouseEvent) -> None:
        self._drag = None

    def wheelEvent(self, event: QtGui.QWheelEvent) -> None:
        if self._worker is not None:
            steps = event.angleDelta().y() / 120.0
            self._worker.camera = self._worker.camera.orbit(zoom=1.1**steps)

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:
        self._resized.start()
        super().resizeEvent(event)

    def _apply_size(self) -> None:
        if self._worker is not None:
            self._worker.set_size(render_size(self.width(), self.height(), self._budget))

    def showEvent(self, event: QtGui.QShowEvent) -> None:
        if self._worker is not None:
            self._worker.set_paused(False)
        super().showEvent(event)

    def hideEvent(self, event: QtGui.QHideEvent) -> None:
        if self._worker is not None:
            self._worker.set_paused(True)
        super().hideEvent(event)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.stop()
        super().closeEvent(event)
