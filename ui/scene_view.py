"""The twin's 3-D view: rendered offscreen in a worker thread, orbited with the mouse.

A :class:`RenderWorker` thread creates the renderer (an OSMesa/EGL context belongs to the thread
that made it), renders at most ``max_fps`` frames a second into a ``QImage`` and hands each frame
to the GUI thread through a queued signal. :class:`SceneView` paints the newest frame scaled to
its size, shows the achieved frame rate, and turns mouse drags and the wheel into an
:class:`~dresscapture.sim.render.OrbitCamera` (the twin renderer's camera, degrees) the worker
reads before each frame. Rendering pauses while the view is hidden.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore, QtGui, QtWidgets

from dresscapture.sim.render import OrbitCamera

_log = logging.getLogger(__name__)


class FrameRenderer(Protocol):
    """What the worker renders with; made by a factory *inside* the worker thread."""

    def render(self, camera: OrbitCamera) -> NDArray[np.uint8]:
        """One RGB frame, shape (H, W, 3)."""
        ...

    def close(self) -> None:
        """Free the GL context (called in the worker thread)."""
        ...


RendererFactory = Callable[[], FrameRenderer]


class RenderWorker(QtCore.QObject):
    """Renders frames in its own thread until :meth:`stop`.

    A plain Python thread (not a ``QThread``, whose wrapper must not be released by the thread it
    runs) with signals queued to the GUI thread.
    """

    frame = QtCore.Signal(QtGui.QImage, float)  # image, achieved frames per second
    failed = QtCore.Signal(str)

    def __init__(self, factory: RendererFactory, max_fps: float = 30.0) -> None:
        super().__init__()
        self._factory = factory
        self._period = 1.0 / max_fps
        self._camera = OrbitCamera()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self.run, name="scene-render", daemon=True)
        self.frames = 0

    @property
    def camera(self) -> OrbitCamera:
        with self._lock:
            return self._camera

    @camera.setter
    def camera(self, camera: OrbitCamera) -> None:
        with self._lock:
            self._camera = camera

    def start(self) -> None:
        self._thread.start()

    def set_paused(self, paused: bool) -> None:
        if paused:
            self._running.clear()
        else:
            self._running.set()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the thread to end and wait for it (the renderer is closed in the thread)."""
        self._stop.set()
        self._running.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                _log.warning("the render thread did not stop within %.1f s", timeout_s)

    def run(self) -> None:
        try:
            renderer = self._factory()
        except Exception as error:  # shown to the operator, not swallowed
            _log.exception("could not create the scene renderer")
            self.failed.emit(f"The 3-D view could not start: {error}")
            return
        try:
            fps = 0.0
            last = time.perf_counter()
            while not self._stop.is_set():
                self._running.wait()
                if self._stop.is_set():
                    break
                start = time.perf_counter()
                rgb = np.ascontiguousarray(renderer.render(self.camera))
                height, width, _ = rgb.shape
                image = QtGui.QImage(
                    rgb.data, width, height, 3 * width, QtGui.QImage.Format.Format_RGB888
                ).copy()
                now = time.perf_counter()
                dt = now - last
                last = now
                fps = 1.0 / dt if fps == 0.0 else 0.9 * fps + 0.1 / max(dt, 1e-6)
                self.frames += 1
                self.frame.emit(image, fps)
                remaining = self._period - (time.perf_counter() - start)
                if remaining > 0:
                    self._stop.wait(remaining)
        except Exception as error:
            _log.exception("the scene renderer failed")
            self.failed.emit(f"The 3-D view stopped: {error}")
        finally:
            renderer.close()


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
        self._worker: RenderWorker | None = None
        self._max_fps = max_fps
        if factory is not None:
            self.set_renderer(factory)

    @property
    def camera(self) -> OrbitCamera:
        return self._worker.camera if self._worker else OrbitCamera()

    def set_renderer(self, factory: RendererFactory | None) -> None:
        """Render with a new renderer (``None`` stops rendering)."""
        self.stop()
        self._image = None
        self._message = "starting the 3-D view…" if factory else "no scene"
        if factory is not None:
            self._worker = RenderWorker(factory, self._max_fps)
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
