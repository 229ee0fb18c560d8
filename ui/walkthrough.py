"""Drive the app on the MuJoCo twin through a whole session, saving a screenshot of each view.

``scripts/screenshots`` runs this under Xvfb (``QT_QPA_PLATFORM=xcb``), the way an operator
would see the window; ``scripts/run`` runs it with the offscreen platform when there is no
display — the app's own loop, headless::

    $ scripts/screenshots                       # writes docs/screenshots/*.png
    $ .venv/bin/python -m ui.walkthrough --out /tmp/shots --demos 124 139 146

It records the scripted expert's demonstrations at several elbow angles (rebuilding the twin's
subject for each, as the replay page's ψ slider does), retrains with one click, previews and runs
a replay, and grabs the record, sessions, training and replay views along the way. Everything
goes through the window's own widgets; a session store of its own is used (``--store``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from PySide6 import QtWidgets

from dresscapture.capture.twin import Phase
from ui.app import install_exception_hook, make_application
from ui.backends import BackendChoice
from ui.main_window import AppConfig, MainWindow
from ui.widgets.live_plot import COLUMNS

_log = logging.getLogger(__name__)

#: Arm 1's φ once the expert's pull has passed the elbow, rad (it runs from the wrist side,
#: φ > 0, to the shoulder side).
PAST_THE_ELBOW = -0.3


class Driver:
    """Runs the event loop until conditions hold, and saves grabs of the window."""

    def __init__(self, app: QtWidgets.QApplication, window: MainWindow, out: Path) -> None:
        self.app, self.window, self.out = app, window, out

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.app.processEvents()
            time.sleep(0.005)

    def until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > end:
                raise SystemExit(f"screenshots: timed out waiting for {what}")
            if self.window.errors.isVisible():
                raise SystemExit(
                    f"screenshots: the app shows an error: {self.window.errors.message}"
                )
            self.app.processEvents()
            time.sleep(0.005)

    def _scenes_fit(self) -> bool:
        """Whether each visible 3-D view shows a frame of its own shape (it is remade after
        the view's size settles)."""
        for scene in (self.window.record.scene, self.window.replay.scene):
            if not scene.isVisible():
                continue
            width, height = scene.frame_size
            if not (scene.frames_shown and height):
                return False  # still starting: no frame to show yet
            if abs(width / height - scene.width() / scene.height()) > 0.03 * width / height:
                return False
        return True

    def shot(self, name: str) -> Path:
        self.pump(0.5)
        self.until(self._scenes_fit, 30, "the 3-D view to fit its new size")
        path = self.out / f"{name}.png"
        self.window.grab().save(str(path))
        print(f"wrote {path}")
        return path

    def connected(self) -> None:
        self.until(lambda: self.window.backend is not None, 120, "the twin to connect")
        self.pump(1.0)

    def record_expert(self, shot: str | None = None) -> None:
        """Record one expert demonstration; grab the record view once the pull is past the
        elbow (what the window shows: the expert's step and arm 1's φ in the live plot)."""
        window = self.window
        record = window.record
        window.tabs.setCurrentWidget(record)
        record.panel.expert.setChecked(True)
        record.link.last_result = None
        record.panel.start_button.click()
        self.until(lambda: record.link.recording, 60, "the recording to start")
        if shot:

            def past_the_elbow() -> bool:
                if record.panel.phase.text() != Phase.DRESS.value:
                    return False
                _, values = record.live.buffer.snapshot()
                phi = values[:, COLUMNS.index("phi1")] if len(values) else values
                return bool(len(phi) and np.isfinite(phi[-1]) and phi[-1] < PAST_THE_ELBOW)

            self.until(past_the_elbow, 600, "the expert's pull")
            self.shot(shot)
        self.until(
            lambda: record.link.last_result is not None and not record.link.recording,
            600,
            "the demonstration to end",
        )

    def posture(self, psi_deg: float) -> None:
        self.window.set_twin_posture(psi_deg)
        self.connected()


def run(out: Path, store: Path, demos: Sequence[float], replay_psi: float) -> int:
    out.mkdir(parents=True, exist_ok=True)
    app = make_application(sys.argv[:1])
    choice = BackendChoice(kind="sim", psi_deg=replay_psi, realtime=True)
    window = MainWindow(AppConfig(backend=choice, store=store, operator="screenshots"))
    install_exception_hook(window)
    window.resize(1560, 960)
    window.show()
    window.start()
    drive = Driver(app, window, out)
    try:
        drive.connected()
        drive.record_expert(shot="record")
        for psi in demos:
            drive.posture(psi)
            drive.record_expert()
        drive.posture(replay_psi)

        window.tabs.setCurrentWidget(window.sessions)
        browser = window.sessions
        drive.until(lambda: browser.model.rowCount() >= len(demos) + 1, 30, "the listing")
        last = window.record.link.last_result
        if last is not None:
            opened: list[str] = []
            browser.opened.connect(opened.append)
            browser.select(last.session_id)
            drive.until(lambda: bool(opened), 120, "the session's curves")
        drive.shot("sessions")

        window.tabs.setCurrentWidget(window.training)
        window.training.held_out.setChecked(True)
        window.training.start_training()
        drive.until(lambda: not window.training.training, 1800, "training")  # a busy machine
        # The results draw one plot per turn of the event loop: wait for the last one.
        drive.until(lambda: not window.training.drawing, 120, "every training plot")
        drive.shot("training")
        window.training.results.setCurrentIndex(1)
        drive.shot("training-surfaces")
        window.training.results.setCurrentIndex(0)

        window.tabs.setCurrentWidget(window.replay)
        replay = window.replay
        drive.until(lambda: replay.run_button.isEnabled(), 30, "the replay page")
        replay.make_preview()
        drive.shot("replay-preview")
        replay.run()
        drive.until(lambda: not replay.running, 600, "the replay")
        drive.pump(2.0)
        drive.shot("replay")
        trial = replay.trial
        if trial is not None:
            print(f"replay: {trial.state_text}")
            print(f"dressing effectiveness: {replay.effectiveness.text()}")
        print(window.training.summary.text())
    finally:
        window.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/screenshots"))
    parser.add_argument("--store", type=Path, help="session store (default: a temporary one)")
    parser.add_argument(
        "--demos",
        type=float,
        nargs="+",
        default=[124.0, 129.6, 138.6, 146.0],
        help="elbow angles of the demonstrations besides the first, degrees",
    )
    parser.add_argument("--replay-psi", type=float, default=134.0, help="degrees")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.store is not None:
        return run(args.out, args.store, args.demos, args.replay_psi)
    with tempfile.TemporaryDirectory(prefix="dresscapture-shots-") as folder:
        return run(args.out, Path(folder), args.demos, args.replay_psi)


if __name__ == "__main__":
    sys.exit(main())
