"""The 3-D view: frames rendered by MuJoCo in a worker thread, orbit from the mouse, fps shown."""

from __future__ import annotations

import threading

import pytest
from PySide6 import QtCore

from tests.ui_support import SmallSceneRenderer
from ui.scene_view import SceneView


def test_frames_arrive_from_a_worker_thread_and_the_mouse_orbits(qtbot):
    made_in = []

    renderer_cameras = []

    def factory():
        made_in.append(threading.get_ident())
        renderer = SmallSceneRenderer()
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
    def factory():
        raise RuntimeError("no OpenGL context available")

    view = SceneView()
    qtbot.addWidget(view)
    view.show()
    with qtbot.waitSignal(view.failed, timeout=5000) as failed:
        view.set_renderer(factory)
    assert "no OpenGL context available" in failed.args[0]
