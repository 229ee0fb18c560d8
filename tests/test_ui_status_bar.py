"""The backend status bar: what it says about connection, rate, dropped samples and the disk."""

from __future__ import annotations

import numpy as np

from dresscapture.robots.base import ArmInfo, BackendInfo
from ui.widgets.status_bar import BackendStatusBar


def _info():
    arms = tuple(ArmInfo(name=n, base_pose=np.eye(4)) for n in ("left", "right"))
    return BackendInfo(kind="sim", control_rate_hz=500.0, arms=arms, library="mujoco 4.0.1")


def test_shows_backend_rate_drops_and_store(qtbot, tmp_path):
    bar = BackendStatusBar()
    qtbot.addWidget(bar)
    bar.set_backend(_info(), connected=True)
    assert bar.connection.text() == "● MuJoCo twin connected"
    assert bar.rate.text() == "control rate 500 Hz (nominal)"
    bar.set_capture(samples=990, dropped=0, max_gap_s=0.002, elapsed_s=2.0)
    assert bar.rate.text() == "control rate 495 / 500 Hz"
    assert bar.dropped.text() == "dropped 0 · max gap 2.0 ms"
    assert bar.dropped.objectName() == ""
    bar.set_capture(samples=990, dropped=4, max_gap_s=0.01, elapsed_s=2.0)
    assert bar.dropped.objectName() == "statusBad"
    bar.set_store(tmp_path)
    assert bar.store.text() == f"store {tmp_path}"
    assert bar.disk.text().startswith("disk ") and bar.disk.text().endswith(" free")
    bar.set_backend(_info(), connected=False)
    assert bar.connection.objectName() == "statusBad"


def test_a_missing_store_is_reported_not_hidden(qtbot, tmp_path):
    bar = BackendStatusBar()
    qtbot.addWidget(bar)
    bar.set_store(tmp_path / "gone")
    assert bar.disk.text().startswith("disk unreadable")
