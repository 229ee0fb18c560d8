"""The 3-D view: frames rendered by MuJoCo in a worker thread, orbit from the mouse, fps shown."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from PySide6 import QtCore

from tests.ui_support import SmallSceneRenderer
from ui.widgets.scene_view import SceneView
from ui.workers.render_worker import MAX_RENDER_SIZE, RenderWorker, render_size


def test_frames_arrive_from_a_worker_thread_and_the_mouse_orbits(qtbot):
    made_in = []

    renderer_cameras = []

    def factory(width, height):
        made_in.append(threading.get_ident())
        renderer = SmallSceneRenderer(width, height)
        renderer.cameras = renderer_cameras
        return renderer

    view = SceneView(factory, max_fps=30)
    qtbot.addWidget(view)
    view.resize(400, 300)
    view.show()
    qtbot.waitUntil(lambda: view.frames_shown >= 3, timeout=15000)
    assert made_in and made_in[0] != threading.get_ident()
    assert view.fps > 0
    image = view.grab().toImage()
    centre = image.pixelColor(200, 150)
    assert (centre.red(), centre.green(), centre.blue()) != (0x2B, 0x2D, 0x31)  # not background

    before = view.camera
    qtbot.mousePress(view, QtCore.Qt.MouseButton.LeftButton, pos=QtCore.QPoint(100, 100))
    qtbot.mouseMove(view, QtCore.QPoint(150, 120))
    qtbot.mouseRelease(view, QtCore.Qt.MouseButton.LeftButton, pos=QtCore.QPoint(150, 120))
    after = view.camera
    assert after.azimuth == pytest.approx((before.azimuth - 50 * SceneView.ORBIT_PER_PIXEL) % 360)
    assert after.elevation == pytest.approx(before.elevation - 20 * SceneView.ORBIT_PER_PIXEL)
    qtbot.waitUntil(lambda: renderer_cameras[-1] == after, timeout=10_000)  # the worker uses it
    view.stop()


def test_a_renderer_that_cannot_start_is_reported(qtbot):
    def factory(width, height):
        raise RuntimeError("no OpenGL context available")

    view = SceneView()
    qtbot.addWidget(view)
    view.show()
    with qtbot.waitSignal(view.failed, timeout=5000) as failed:
        view.set_renderer(factory)
    assert "no OpenGL context available" in failed.args[0]


def test_frames_take_the_views_shape_within_the_pixel_budget(qtbot):
    sizes = []

    def factory(width, height):
        sizes.append((width, height))
        return SmallSceneRenderer(width, height)

    view = SceneView(factory, max_fps=30, pixel_budget=200 * 150)
    qtbot.addWidget(view)
    view.resize(400, 300)
    view.show()
    qtbot.waitUntil(lambda: view.frames_shown >= 1, timeout=15000)
    view.resize(900, 300)  # a wide view: frames of its shape, not a letterboxed 4:3 one
    qtbot.waitUntil(lambda: view.frame_size[0] > 2 * view.frame_size[1], timeout=15000)
    width, height = view.frame_size
    assert width / height == pytest.approx(3.0, rel=0.02)
    assert width * height <= 200 * 150 * 1.01
    assert sizes[0] == (200, 150) and sizes[-1] == (width, height)
    image = view.grab().toImage()  # filled to the sides
    edge = image.pixelColor(5, 150)
    assert (edge.red(), edge.green(), edge.blue()) != (0x2B, 0x2D, 0x31)
    view.stop()


def test_render_size_keeps_the_aspect_and_the_limits():
    assert render_size(640, 480) == (640, 480)
    assert render_size(320, 240) == (320, 240)  # never more than the view shows
    w, h = render_size(2400, 600)
    assert w / h == pytest.approx(4.0, rel=0.01) and w * h <= 640 * 480
    w, h = render_size(20000, 100, budget=10**7)
    assert w <= MAX_RENDER_SIZE[0] and h <= MAX_RENDER_SIZE[1]


class _SlowRenderer:
    """A frame that takes as long as it is told to (a render on a starved machine)."""

    def __init__(self, started: threading.Event, release: threading.Event) -> None:
        self.started, self.release, self.closed_in = started, release, None

    def render(self, camera):
        self.started.set()
        assert self.release.wait(30.0)
        return np.zeros((16, 16, 3), np.uint8)

    def close(self):
        self.closed_in = threading.get_ident()


def test_stopping_waits_for_the_frame_being_drawn_and_nothing_is_signalled_after(qtbot):
    started, release = threading.Event(), threading.Event()
    made = []

    def factory(width, height):
        made.append(_SlowRenderer(started, release))
        return made[-1]

    worker = RenderWorker(factory, max_fps=30.0, size=(16, 16))
    frames = []
    worker.frame.connect(lambda image, fps: frames.append(fps), QtCore.Qt.DirectConnection)
    worker.start()
    assert started.wait(10.0)
    # The frame outlasts stop()'s first wait: stop() must go on waiting, not return under it.
    timer = threading.Timer(1.0, release.set)
    timer.start()
    begun = time.monotonic()
    worker.stop(timeout_s=0.2)
    waited = time.monotonic() - begun
    timer.join()
    assert not worker._thread.is_alive(), "stop() returned while the thread still ran"
    assert waited >= 0.5, f"stop() returned after {waited:.2f} s, before the frame ended"
    assert made[0].closed_in == worker._thread.ident, "the renderer is closed in its thread"
    assert frames == [], "the frame finished after stop() was not signalled"
