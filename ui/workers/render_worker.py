"""Rendering the twin off the GUI thread: a worker thread makes frames of a requested size.

A :class:`RenderWorker` thread creates the renderer (an OSMesa/EGL context belongs to the thread
that made it), renders at most ``max_fps`` frames a second into a ``QImage`` and hands each frame
to the GUI thread through a queued signal. A new frame size (the view was resized) remakes the
renderer before the next frame. :func:`render_size` picks the size for a view: its aspect ratio
within a fixed pixel budget, so a wide view is filled at the same frame rate.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from PySide6 import QtCore, QtGui

from dresscapture.sim.render import OrbitCamera

_log = logging.getLogger(__name__)

#: Nice levels the render thread (and the software rasteriser's threads it starts) runs below the
#: rest of the app: on a 2-core machine OSMesa's threads otherwise take the cores from the GUI
#: thread and the recorder (measured here while recording: 34-40 live-plot redraws/s and a 99th
#: percentile GUI block of 33-40 ms at equal priority, 47-54 and 17-22 ms 10 levels below).
RENDER_NICE = 10


def _lower_priority(steps: int) -> None:
    """Best effort: make the calling thread ``steps`` nice levels less urgent (Linux: threads
    created afterwards by it inherit that)."""
    try:
        current = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, min(19, current + steps))
    except (OSError, AttributeError) as error:  # another OS: the view just competes evenly
        _log.info("the render thread keeps its priority (%s)", error)


#: Pixels rendered per frame at most (software rendering: the frame rate falls with the count).
PIXEL_BUDGET = 640 * 480
#: Largest frame the twin's offscreen buffer holds (:mod:`dresscapture.sim.scene`), pixels.
MAX_RENDER_SIZE = (1280, 960)


def render_size(view_width: int, view_height: int, budget: int = PIXEL_BUDGET) -> tuple[int, int]:
    """The frame size (width, height) in pixels for a view: the view's aspect ratio, at most
    ``budget`` pixels, never more than the view shows nor :data:`MAX_RENDER_SIZE`."""
    w, h = max(view_width, 16), max(view_height, 16)
    scale = min(1.0, (budget / (w * h)) ** 0.5, MAX_RENDER_SIZE[0] / w, MAX_RENDER_SIZE[1] / h)
    return max(16, round(w * scale)), max(16, round(h * scale))


class FrameRenderer(Protocol):
    """What the worker renders with; made by a factory *inside* the worker thread."""

    def render(self, camera: OrbitCamera) -> NDArray[np.uint8]:
        """One RGB frame, shape (H, W, 3)."""
        ...

    def close(self) -> None:
        """Free the GL context (called in the worker thread)."""
        ...


#: Makes a renderer of frames ``(width, height)`` pixels (called in the worker thread).
RendererFactory = Callable[[int, int], FrameRenderer]

#: Workers whose thread outlived :meth:`RenderWorker.stop`'s wait, kept referenced until it ends.
_UNFINISHED: set[RenderWorker] = set()


class RenderWorker(QtCore.QObject):
    """Renders frames in its own thread until :meth:`stop`.

    A plain Python thread (not a ``QThread``, whose wrapper must not be released by the thread it
    runs) with signals queued to the GUI thread.
    """

    frame = QtCore.Signal(QtGui.QImage, float)  # image, achieved frames per second
    failed = QtCore.Signal(str)

    def __init__(
        self, factory: RendererFactory, max_fps: float = 30.0, size: tuple[int, int] = (640, 480)
    ) -> None:
        super().__init__()
        self._factory = factory
        self._size = size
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

    @property
    def size(self) -> tuple[int, int]:
        """The frame size asked for, pixels (the renderer is remade before the next frame)."""
        with self._lock:
            return self._size

    def set_size(self, size: tuple[int, int]) -> None:
        with self._lock:
            self._size = size

    def start(self) -> None:
        self._thread.start()

    def set_paused(self, paused: bool) -> None:
        if paused:
            self._running.clear()
        else:
            self._running.set()

    def stop(self, timeout_s: float = 5.0, *, give_up_s: float = 120.0) -> None:
        """Ask the thread to end and wait until it has (the renderer is closed in the thread).

        A frame that is being drawn is finished first, which on a starved machine can take
        longer than ``timeout_s``: the wait then goes on, with a warning, up to ``give_up_s``.
        Returning earlier would let the worker be released while its thread still draws and
        signals through it, and the app be torn down under a renderer in use — what crashed
        the app on closing (a segmentation fault) when a frame took seconds. Should a frame
        outlast ``give_up_s`` (a hung GL driver), the worker is kept alive until its thread ends
        and emits nothing more.
        """
        self._stop.set()
        self._running.set()
        if not self._thread.is_alive():
            return
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            _log.warning(
                "the 3-D view is still drawing a frame after %.1f s; waiting for it", timeout_s
            )
            self._thread.join(max(0.0, give_up_s - timeout_s))
        if self._thread.is_alive():
            _log.error("the 3-D view's render thread has not ended after %.0f s", give_up_s)
            _UNFINISHED.add(self)  # not released while its thread runs

    def _make(self, size: tuple[int, int]) -> FrameRenderer | None:
        try:
            return self._factory(*size)
        except Exception as error:  # shown to the operator, not swallowed
            _log.exception("could not create the scene renderer")
            self.failed.emit(f"The 3-D view could not start: {error}")
            return None

    def run(self) -> None:
        _lower_priority(RENDER_NICE)  # before the renderer starts its rasteriser threads
        made = self.size
        renderer = self._make(made)
        if renderer is None:
            return
        try:
            fps = 0.0
            last = time.perf_counter()
            while not self._stop.is_set():
                if not self._running.is_set():
                    self._running.wait()
                    last = time.perf_counter()  # a paused view's rate starts again
                if self._stop.is_set():
                    break
                start = time.perf_counter()
                if self.size != made:  # the view's shape changed: frames of its aspect
                    renderer.close()
                    made = self.size
                    renderer = self._make(made)
                    if renderer is None:
                        return
                    fps, last = 0.0, time.perf_counter()  # the rate of the new renderer's frames
                rgb = np.ascontiguousarray(renderer.render(self.camera))
                height, width, _ = rgb.shape
                image = QtGui.QImage(
                    rgb.data, width, height, 3 * width, QtGui.QImage.Format.Format_RGB888
                ).copy()
                now = time.perf_counter()
                dt = now - last
                last = now
                fps = 1.0 / dt if fps == 0.0 else 0.9 * fps + 0.1 / max(dt, 1e-6)
                if self._stop.is_set():  # stop() may have stopped waiting: signal no more
                    break
                self.frames += 1
                self.frame.emit(image, fps)
                remaining = self._period - (time.perf_counter() - start)
                if remaining > 0:
                    self._stop.wait(remaining)
        except Exception as error:
            _log.exception("the scene renderer failed")
            if not self._stop.is_set():
                self.failed.emit(f"The 3-D view stopped: {error}")
        finally:
            if renderer is not None:
                renderer.close()
            _UNFINISHED.discard(self)
