"""The app's link to the recording loop (:class:`dresscapture.capture.Recorder`).

:class:`RecordingLink` starts one :class:`Recorder` per trial — the same recorder ``dresscapture
record`` uses — and turns its observer callbacks into Qt signals. The recorder's live thread
pushes φ / r / θ straight into the live plot's thread-safe ring buffer (no per-sample signal),
and a status signal carries the counters to the labels. Stopping joins the recorder's threads
off the GUI thread. Nothing here reads the robot or writes the file itself.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable

import numpy as np
from PySide6 import QtCore

from dresscapture.capture import CaptureConfig, Recorder, RecordingResult
from dresscapture.robots.base import Backend, Driver
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.live import CaptureState, CaptureStatus, LiveUpdate
from dresscapture.session.live_server import LiveServer
from dresscapture.session.records import EndReason, EventKind, TrialInfo
from dresscapture.session.store import SessionStore
from ui.widgets.ring_buffer import RingBuffer
from ui.workers.tasks import Report, Task, describe_error

_log = logging.getLogger(__name__)

#: A scripted demonstration run on a started recorder; returns a line for the operator.
Procedure = Callable[[Recorder], str]

#: Observer updates per second: one per display frame.
LIVE_RATE_HZ = 60.0


class RecordingLink(QtCore.QObject):
    """Start, watch and stop recordings; one at a time."""

    started = QtCore.Signal(str)  # session id
    status = QtCore.Signal(object)  # CaptureStatus, about LIVE_RATE_HZ times a second
    keypoints_changed = QtCore.Signal(object)  # KeypointSet | None
    ended = QtCore.Signal(object)  # RecordingResult
    failed = QtCore.Signal(str)
    phase = QtCore.Signal(str)  # the step a scripted demonstration begins, or its final line

    def __init__(self, plot_buffer: RingBuffer | None = None, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self._buffer = plot_buffer
        self._recorder: Recorder | None = None
        self._stopping: Task | None = None
        self._starting: Task | None = None
        self._ended_seen = False
        self._driven = False
        self._procedure: Procedure | None = None
        self._demonstration: Task | None = None
        self._last_keypoints: KeypointSet | None = None
        self.last_result: RecordingResult | None = None
        self.live: LiveServer | None = None
        """The Foxglove live view that recordings started from now on are served to."""

    @property
    def recorder(self) -> Recorder | None:
        return self._recorder

    @property
    def recording(self) -> bool:
        return self._recorder is not None

    def start(
        self,
        backend: Backend,
        store: SessionStore,
        trial: TrialInfo,
        driver: Driver | None = None,
        keypoints: KeypointSet | None = None,
        prepare: Callable[[Backend], None] | None = None,
        procedure: Procedure | None = None,
    ) -> None:
        """Start a recording off the GUI thread: ``prepare(backend)`` (e.g. switch to guiding),
        then the recorder. :attr:`started` or :attr:`failed` follows.

        The arms are driven by ``driver`` (teleoperation), or by ``procedure`` — a scripted
        demonstration (:func:`ui.backends.expert_procedure`) run in a worker thread once the
        recorder runs; the recording is completed when it returns."""
        if self._recorder is not None or self._starting is not None:
            raise RuntimeError("a recording is already running; stop it first")
        config = CaptureConfig(live_rate_hz=LIVE_RATE_HZ)
        live = self.live

        def work(report: Report, cancel: threading.Event) -> Recorder:
            if prepare is not None:
                prepare(backend)
            recorder = Recorder(
                backend,
                store,
                trial=trial,
                driver=driver,
                keypoints=keypoints,
                config=config,
                live=live,
            )
            recorder.add_observer(self._observe)
            recorder.start()
            return recorder

        if self._buffer is not None:
            self._buffer.clear()
        self._ended_seen = False
        self._driven = driver is not None
        self._procedure = procedure
        self._last_keypoints = keypoints
        task = Task("start recording", work, self)
        task.done.connect(self._on_started)
        task.failed.connect(self._on_start_failed)
        self._starting = task
        task.start()

    @property
    def starting(self) -> bool:
        return self._starting is not None

    def _on_started(self, recorder: Recorder) -> None:
        self._starting = None
        self._recorder = recorder
        self.started.emit(recorder.session_id)
        if recorder.keypoints is not None:
            self.keypoints_changed.emit(recorder.keypoints)
        if self._procedure is not None:
            self._run_procedure(recorder, self._procedure)

    def _run_procedure(self, recorder: Recorder, procedure: Procedure) -> None:
        def work(report: Report, cancel: threading.Event) -> str:
            try:
                return procedure(recorder)
            except Exception as error:  # say why in the recording itself, then the window
                recorder.mark(EventKind.NOTE, describe_error(error))
                raise

        task = Task("demonstration", work, self)
        task.done.connect(self._on_procedure_done)
        task.failed.connect(self._on_procedure_failed)
        self._demonstration = task
        task.start()

    def _on_procedure_done(self, note: str) -> None:
        self._demonstration = None
        self.phase.emit(note)
        self.stop(EndReason.COMPLETED, note)

    def _on_procedure_failed(self, message: str) -> None:
        self._demonstration = None
        self.phase.emit("stopped")
        self.stop(EndReason.STOPPED, message)
        self.failed.emit(f"The demonstration stopped: {message}")

    def report_phase(self, phase: str) -> None:
        """Thread-safe: forward a scripted demonstration's step to :attr:`phase`."""
        with contextlib.suppress(RuntimeError):  # the window is gone
            self.phase.emit(phase)

    def _on_start_failed(self, message: str) -> None:
        self._starting = None
        self.failed.emit(f"Could not start recording: {message}")

    def _observe(self, update: LiveUpdate) -> None:
        """On the recorder's live thread: feed the plot buffer, forward the status."""
        if self._buffer is not None and update.spherical is not None and update.times.size:
            spherical = update.spherical[:, :2, :].reshape(update.times.size, 6)
            self._buffer.extend(update.times, spherical)
        with contextlib.suppress(RuntimeError):  # the window is gone; the file is still written
            self.status.emit(update.status)

    def capture_keypoint(self, name: str, arm: int) -> np.ndarray:
        """Take a keypoint at ``arm``'s end effector now (raises GeometryError if refused)."""
        recorder = self._require()
        keypoint = recorder.capture_keypoint(name, arm=arm)
        self._check_keypoints(recorder)
        return np.asarray(keypoint.position)

    def poll_keypoints(self) -> None:
        """Notice keypoints the recorder set on its own (a scripted driver touched them)."""
        if self._recorder is not None:
            self._check_keypoints(self._recorder)

    def _check_keypoints(self, recorder: Recorder) -> None:
        keypoints = recorder.keypoints
        if keypoints is not self._last_keypoints:
            self._last_keypoints = keypoints
            self.keypoints_changed.emit(keypoints)

    def set_driver(self, driver: Driver | None) -> None:
        self._require().set_driver(driver)

    def mark(self, kind: EventKind, message: str = "") -> None:
        self._require().mark(kind, message)

    def discard(self) -> None:
        """Mark the running recording discarded (it keeps recording until stopped)."""
        self._require().discard("discarded by the operator while recording")

    def _require(self) -> Recorder:
        if self._recorder is None:
            raise RuntimeError("no recording is running")
        return self._recorder

    def note_status(self, status: CaptureStatus) -> None:
        """Called with each status: stops the recording once its driver finished (the scripted
        expert is done), and follows a recorder that ended itself (robot error, disk full)."""
        recorder = self._recorder
        if recorder is None or self._ended_seen:
            return
        if status.state is not CaptureState.RECORDING:
            self._ended_seen = True
            reason = (
                EndReason.COMPLETED
                if status.state is CaptureState.ENDED
                else EndReason.BACKEND_ERROR
            )
            self.stop(reason, status.message)
        elif self._driven and recorder.wait(timeout=0.0):
            self._ended_seen = True
            self.stop(EndReason.COMPLETED, "the scripted demonstration finished")

    def stop(self, reason: EndReason = EndReason.STOPPED, message: str = "") -> None:
        """Stop the recording off the GUI thread; :attr:`ended` or :attr:`failed` follows."""
        recorder = self._recorder
        if recorder is None or self._stopping is not None:
            return

        def work(report: Report, cancel: threading.Event) -> RecordingResult:
            return recorder.stop(reason, message)

        task = Task("stop recording", work, self)
        task.done.connect(self._on_stopped)
        task.failed.connect(self._on_stop_failed)
        self._stopping = task
        task.start()

    def stop_now(self, timeout_s: float = 10.0) -> RecordingResult | None:
        """Stop and wait (closing the window): every recorded sample reaches the file, and a
        scripted demonstration has let go of the backend."""
        try:
            return self._stop_and_wait(timeout_s)
        finally:
            if self._demonstration is not None:  # it ends with the recording
                self._demonstration.wait(timeout_s)

    def _stop_and_wait(self, timeout_s: float) -> RecordingResult | None:
        if self._starting is not None:
            self._starting.wait(timeout_s)
            recorder = self._starting_result()
        else:
            recorder = self._recorder
        if recorder is None:
            return None
        if self._stopping is not None:
            self._stopping.wait(timeout_s)
            result: RecordingResult | None = self._stopping.result
            return result
        try:
            result = recorder.stop(EndReason.STOPPED, "the app was closed")
        except Exception:
            _log.exception("stopping the recording while closing failed")
            return None
        self._recorder = None
        self.last_result = result
        return result

    def _starting_result(self) -> Recorder | None:
        """A recorder whose start finished but whose 'started' signal was not delivered yet."""
        task, self._starting = self._starting, None
        return None if task is None else task.result

    def _on_stopped(self, result: RecordingResult) -> None:
        self._recorder = None
        self._stopping = None
        self.last_result = result
        self.ended.emit(result)
        if result.stats.ended.abnormal:
            self.failed.emit(
                f"The recording ended: {result.stats.message or result.stats.ended.value}"
            )

    def _on_stop_failed(self, message: str) -> None:
        self._recorder = None
        self._stopping = None
        self.failed.emit(f"Stopping the recording failed: {message}")
