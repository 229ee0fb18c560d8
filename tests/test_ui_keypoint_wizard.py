"""The keypoint wizard: wrist → elbow → shoulder, ψ shown, bad keypoints refused with the reason."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore

from dresscapture.geometry import elbow_angle
from ui import style
from ui.pages.record.keypoint_wizard import KeypointWizard


class Touches:
    """End-effector positions the operator brings the arm to, one per capture."""

    def __init__(self, *points):
        self.points = [np.asarray(p, dtype=float) for p in points]
        self.asked = []

    def __call__(self, name, arm):
        self.asked.append((name, arm))
        return self.points.pop(0)


WRIST, ELBOW, SHOULDER = (0.55, 0.0, 0.85), (0.30, 0.02, 0.80), (0.12, 0.05, 1.05)


@pytest.fixture
def wizard(qtbot):
    style.configure_pyqtgraph()
    widget = KeypointWizard()
    qtbot.addWidget(widget)
    widget.show()
    return widget


def test_three_captures_give_psi_and_the_frame(qtbot, wizard):
    touches = Touches(WRIST, ELBOW, SHOULDER)
    wizard.set_source(touches)
    wizard.arm_choice.setCurrentIndex(1)
    assert wizard.capture_button.text() == "Capture wrist [K]"
    qtbot.mouseClick(wizard.capture_button, QtCore.Qt.MouseButton.LeftButton)
    assert wizard.capture_button.text() == "Capture elbow [K]"
    assert wizard.frame is None and wizard.psi_label.text() == "ψ —"
    qtbot.mouseClick(wizard.capture_button, QtCore.Qt.MouseButton.LeftButton)
    with qtbot.waitSignal(wizard.frame_ready) as ready:
        qtbot.mouseClick(wizard.capture_button, QtCore.Qt.MouseButton.LeftButton)
    psi = np.rad2deg(elbow_angle(WRIST, ELBOW, SHOULDER))
    assert ready.args[0].psi == pytest.approx(np.deg2rad(psi))
    assert wizard.psi_label.text() == f"ψ = {psi:.1f}°"
    assert wizard.rows["elbow"].text() == "(300, 20, 800) mm"
    assert not wizard.capture_button.isEnabled()
    assert len(wizard.drawing.listDataItems()) > 0
    assert touches.asked == [("wrist", 1), ("elbow", 1), ("shoulder", 1)]


def test_collinear_keypoints_are_refused_with_the_reason(qtbot, wizard):
    # On the line wrist → elbow: a straight arm defines no arm plane.
    straight_shoulder = np.add(ELBOW, 0.8 * np.subtract(ELBOW, WRIST))
    wizard.set_source(Touches(WRIST, ELBOW, straight_shoulder, SHOULDER))
    for _ in range(3):
        wizard.capture()
    assert wizard.frame is None
    assert "Refused the shoulder" in wizard.message.text()
    assert "collinear" in wizard.message.text()
    assert wizard.step == 2 and wizard.capture_button.text() == "Capture shoulder [K]"
    with qtbot.waitSignal(wizard.frame_ready):
        wizard.capture()
    assert wizard.frame is not None


def test_the_same_point_twice_is_refused(qtbot, wizard):
    wizard.set_source(Touches(WRIST, WRIST, SHOULDER))
    for _ in range(3):
        wizard.capture()
    assert wizard.frame is None
    assert "same point captured twice" in wizard.message.text()


def test_back_and_start_over_drop_the_frame(qtbot, wizard):
    wizard.set_source(Touches(WRIST, ELBOW, SHOULDER, SHOULDER))
    for _ in range(3):
        wizard.capture()
    with qtbot.waitSignal(wizard.frame_cleared):
        wizard.undo()
    assert wizard.frame is None and wizard.step == 2
    wizard.capture()
    assert wizard.frame is not None
    wizard.restart()
    assert wizard.step == 0 and wizard.frame is None


def test_a_failing_end_effector_read_is_shown(qtbot, wizard):
    def broken(name, arm):
        raise OSError("robot unreachable")

    wizard.set_source(broken)
    wizard.capture()
    assert "robot unreachable" in wizard.message.text() and wizard.step == 0


def test_a_capture_refused_by_the_source_is_shown(qtbot, wizard):
    from dresscapture.errors import GeometryError

    def refuse(name, arm):
        raise GeometryError("the keypoints are (nearly) collinear")

    wizard.set_source(refuse)
    wizard.capture()
    assert wizard.step == 0
    assert wizard.message.text() == "Refused the wrist: the keypoints are (nearly) collinear"
