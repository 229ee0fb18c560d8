"""GUI performance: live-plot redraw rate and the longest GUI-thread stall.

Run under the offscreen platform (no display needed)::

    QT_QPA_PLATFORM=offscreen MUJOCO_GL=osmesa .venv/bin/python benchmarks/bench_gui.py

Parts, each printed with a ratio against a reference measured in the same process:

``plot``
    The live plot's highest redraw rate (6 curves x 5,000 samples, new samples every frame)
    against a plain pyqtgraph plot of the same data drawn the straightforward way (auto-ranged
    axes). Both redraw synchronously in a tight loop.
``recording``
    The record page on the MuJoCo twin: first the live plot alone on its 60 Hz timer, fed by a
    1 kHz thread (the reference), then while the twin records a demonstration (the scripted
    expert's pull, through the app's recording path into a session file) and renders the 3-D
    view. Prints the redraw rates, their ratio, the scene's frame rate, the longest GUI-thread
    block during each, and the twin's simulated time per wall time while it rendered.
``training``
    The longest GUI-thread block while the training panel retrains on the synthetic
    demonstrations — in the app's training process with its fit workers, started beforehand as
    the window does — and draws the result, against the same page idle.
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import threading
import time
from collections.abc import Callable

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from ui import style
from ui.app import make_application
from ui.main_window import freeze_long_lived
from ui.widgets.live_plot import LivePlot

N_SAMPLES = 5000
RATE_HZ = 1000.0


class StallMonitor(QtCore.QObject):
    """Measures how long the GUI thread fails to run its event loop.

    A 2 ms timer notes the time between its firings; the longest gap minus the interval is the
    longest block of the GUI thread (a frozen window lasts at least that long).
    """

    INTERVAL_MS = 2

    def __init__(self) -> None:
        super().__init__()
        self._timer = QtCore.QTimer(self)
        self._timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        self._timer.setInterval(self.INTERVAL_MS)
        self._timer.timeout.connect(self._tick)
        self._last: float | None = None
        self.longest_s = 0.0
        self.gaps: list[float] = []

    def start(self) -> None:
        self._last = None
        self.longest_s = 0.0
        self.gaps = []
        self._timer.start()

    def stop(self) -> None:
        self._timer.stop()

    def _tick(self) -> None:
        now = time.perf_counter()
        if self._last is not None:
            gap = now - self._last - self.INTERVAL_MS / 1000.0
            self.gaps.append(gap)
            self.longest_s = max(self.longest_s, gap)
        self._last = now

    def percentile_ms(self, q: float) -> float:
        return 1000.0 * float(np.percentile(self.gaps, q)) if self.gaps else 0.0


def _samples(n: int, start: int) -> tuple[np.ndarray, np.ndarray]:
    """A dressing-like sweep: φ falls, r and θ wobble; six columns as the live plot expects."""
    t = (start + np.arange(n)) / RATE_HZ
    phi = np.pi / 2 * np.cos(0.2 * t)
    r = 0.12 + 0.02 * np.sin(3.0 * t)
    theta = 1.4 + 0.1 * np.cos(2.0 * t)
    return t, np.column_stack([r, theta, phi, r + 0.01, theta - 0.05, phi - 0.1])


def _rate(step: Callable[[int], None], seconds: float) -> float:
    frames = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        step(frames)
        frames += 1
    return frames / (time.perf_counter() - start)


def bench_plot(app: QtWidgets.QApplication, seconds: float) -> None:
    new_per_frame = int(RATE_HZ / 60)

    reference = pg.GraphicsLayoutWidget()
    reference.resize(1000, 600)
    curves = []
    for row in range(3):
        plot = reference.addPlot(row=row, col=0)
        curves += [plot.plot(pen=style.arm_pen(arm)) for arm in range(2)]
    reference.show()
    t_all, v_all = _samples(N_SAMPLES + 200_000, 0)

    def reference_step(frame: int) -> None:
        lo = frame * new_per_frame
        t, v = t_all[lo : lo + N_SAMPLES], v_all[lo : lo + N_SAMPLES]
        for i, curve in enumerate(curves):
            curve.setData(t, v[:, (i % 2) * 3 + (2, 0, 1)[i // 2]])
        reference.viewport().repaint()
        app.processEvents()

    live = LivePlot(capacity=N_SAMPLES, window_s=N_SAMPLES / RATE_HZ)
    live.resize(1000, 600)
    live.show()
    live.buffer.extend(t_all[:N_SAMPLES], v_all[:N_SAMPLES])

    def live_step(frame: int) -> None:
        lo = N_SAMPLES + frame * new_per_frame
        live.buffer.extend(t_all[lo : lo + new_per_frame], v_all[lo : lo + new_per_frame])
        live.refresh()
        live.view.viewport().repaint()
        app.processEvents()

    app.processEvents()
    ref_fps = _rate(reference_step, seconds)
    live_fps = _rate(live_step, seconds)
    points = live.point_counts()
    print(f"plot   6 curves x {N_SAMPLES} samples, {new_per_frame} new samples per frame")
    print(f"       plain pyqtgraph (auto-ranged): {ref_fps:7.1f} redraws/s")
    print(f"       LivePlot:                      {live_fps:7.1f} redraws/s")
    print(f"       ratio LivePlot / plain:        {live_fps / ref_fps:7.2f}x  (points {points[0]})")
    _dispose(app, reference)
    _dispose(app, live)


def _dispose(app: QtWidgets.QApplication, widget: QtWidgets.QWidget) -> None:
    """Close and delete a widget in the GUI thread, so that no garbage collection in another
    thread (a training worker) ever finalises it."""
    widget.close()
    widget.deleteLater()
    app.sendPostedEvents(None, QtCore.QEvent.Type.DeferredDelete)
    gc.collect()


def _pump(app: QtWidgets.QApplication, seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 5)
        time.sleep(0.001)


def _feed_thread(live: LivePlot, stop: threading.Event) -> threading.Thread:
    def feed() -> None:
        n = 0
        while not stop.is_set():
            t, v = _samples(16, n)
            live.buffer.extend(t, v)
            n += 16
            time.sleep(0.016)

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    return thread


def bench_recording(app: QtWidgets.QApplication, seconds: float) -> None:
    from dresscapture.capture.twin import Phase
    from dresscapture.session.keypoints import KeypointSet
    from dresscapture.session.records import Garment, TrialInfo
    from dresscapture.session.store import SessionStore
    from dresscapture.sim.backend import SimBackend, SimConfig
    from ui.backends import expert_procedure, prepare_demonstration, renderer_for
    from ui.pages.record.record_page import RecordPage

    monitor = StallMonitor()
    page = RecordPage()
    page.resize(1500, 900)
    page.show()
    _pump(app, 0.5)

    stop = threading.Event()
    feeder = _feed_thread(page.live, stop)
    before = page.live.redraws
    monitor.start()
    _pump(app, seconds)
    monitor.stop()
    alone_fps = (page.live.redraws - before) / seconds
    alone_stall = monitor.longest_s
    stop.set()
    feeder.join()

    phases: list[str] = []
    page.link.phase.connect(phases.append)
    with tempfile.TemporaryDirectory() as folder, SimBackend(SimConfig.posture(135.0)) as robot:
        store = SessionStore(folder)
        page.set_context(robot, store)
        freeze_long_lived()  # as the window does once its backend is connected
        keypoints = KeypointSet.from_points(*robot.subject_keypoints(), "scripted")
        trial = TrialInfo(garment=Garment(kind="tight", armscye_circumference=0.45))
        expert = expert_procedure(robot, seed=0, touch=False, on_phase=page.link.report_phase)
        page.link.start(
            robot, store, trial, None, keypoints, prepare=prepare_demonstration, procedure=expert
        )
        deadline = time.perf_counter() + 120
        while Phase.DRESS.value not in phases and time.perf_counter() < deadline:
            _pump(app, 0.05)
        if Phase.DRESS.value not in phases:
            raise SystemExit(f"the expert did not start dressing (steps seen: {phases})")
        assert renderer_for(robot) is not None
        _pump(app, 0.5)
        before, frames = page.live.redraws, page.scene.frames_shown
        sim_before, wall_before = robot.read_state().time, time.perf_counter()
        monitor.start()
        _pump(app, seconds)
        monitor.stop()
        real_time = (robot.read_state().time - sim_before) / (time.perf_counter() - wall_before)
        recording_fps = (page.live.redraws - before) / seconds
        scene_fps = (page.scene.frames_shown - frames) / seconds
        status = page.link.recorder.status() if page.link.recorder else None
        page.shutdown()
    _dispose(app, page)
    print(f"record live plot on its 60 Hz timer, fed at 1 kHz: {alone_fps:6.1f} redraws/s,")
    print(f"       longest GUI block {alone_stall * 1000:6.1f} ms")
    print(f"       while the twin records and renders:    {recording_fps:6.1f} redraws/s,")
    print(
        f"       longest GUI block {monitor.longest_s * 1000:6.1f} ms "
        f"(99th percentile {monitor.percentile_ms(99):.1f} ms)"
    )
    print(f"       ratio recording / alone:               {recording_fps / alone_fps:6.2f}x")
    print(
        f"       scene view {scene_fps:.1f} frames/s; recording dropped "
        f"{status.dropped if status else '?'} of {status.samples if status else '?'} samples"
    )
    print(f"       the twin's physics meanwhile: {real_time:.2f}x real time (paced to 1.00)")


def _train_synthetic(held_out: bool, *, progress, cancel):  # type: ignore[no-untyped-def]
    """The retrain the benchmark times, run in the app's training process."""
    from dresscapture.learning.sweep import default_workers
    from dresscapture.policy import BimanualPolicy
    from dresscapture.synthetic import synthetic_demonstrations

    demos = synthetic_demonstrations(seed=0)
    policy = BimanualPolicy.train(
        demos, held_out=held_out, progress=progress, cancel=cancel, workers=default_workers()
    )
    return policy, demos


def bench_training(app: QtWidgets.QApplication, seconds: float) -> None:
    from ui.pages.training.training_panel import TrainingOutcome, TrainingPanel
    from ui.workers.training_process import TrainingProcess

    process = TrainingProcess()
    process.start()  # as the window does when it opens (MainWindow.start)

    def train(progress, cancel, held_out, garment):  # type: ignore[no-untyped-def]
        # As the app's trainer (ui.policy_files): the job runs in the training process.
        policy, demos = process.run(_train_synthetic, held_out, progress=progress, cancel=cancel)
        return TrainingOutcome(policy, demos)

    panel = TrainingPanel(train)
    panel.resize(1500, 950)
    panel.show()
    monitor = StallMonitor()
    _pump(app, 0.5)
    freeze_long_lived()  # as the window does once its backend is connected
    monitor.start()
    _pump(app, seconds)
    monitor.stop()
    idle = monitor.longest_s
    monitor.start()
    start = time.perf_counter()
    panel.start_training()
    while panel.training:
        _pump(app, 0.05)
    took = time.perf_counter() - start
    monitor.stop()
    during = monitor.longest_s
    print(f"train  retrain of 8 synthetic demonstrations with held-out error: {took:.1f} s")
    print(
        f"       longest GUI block idle {idle * 1000:6.1f} ms, while training "
        f"{during * 1000:6.1f} ms (99th percentile {monitor.percentile_ms(99):.1f} ms),"
    )
    print(
        f"       drawing the result included; ratio training / idle {during / max(idle, 1e-4):.1f}x"
    )
    panel.close()
    process.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="length of each measurement")
    parser.add_argument(
        "parts", nargs="*", default=[], help="plot, recording, training (default: all)"
    )
    args = parser.parse_args(argv)
    app = make_application(sys.argv[:1])  # as the app starts: style, thread switch interval
    parts = set(args.parts or ["plot", "recording", "training"])
    if "plot" in parts:
        bench_plot(app, args.seconds)
    if "recording" in parts:
        bench_recording(app, args.seconds)
    if "training" in parts:
        bench_training(app, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
