"""The :class:`Recorder`: threads, queue, counters and the recording's public API."""

from __future__ import annotations

import collections
import functools
import logging
import math
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Self

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.calibration import tool_point
from dresscapture.capture.config import CaptureConfig, RecordingResult
from dresscapture.capture.driving import DrivenArms
from dresscapture.capture.handoff import Handoff
from dresscapture.capture.keypoints import KeypointStep
from dresscapture.capture.touch import NO_STATE_TIMEOUT
from dresscapture.errors import BackendError, GeometryError, SessionError
from dresscapture.robots.base import Backend, Driver, FloatArray, RobotState, TimedPath, arm_label
from dresscapture.scheduling import raise_scheduling
from dresscapture.session.annotations import update_annotation
from dresscapture.session.keypoints import Keypoint, KeypointSet
from dresscapture.session.live import CaptureState, CaptureStatus, LiveFeed, Observer
from dresscapture.session.live_server import LiveServer
from dresscapture.session.metadata import ClockOrigin
from dresscapture.session.records import EndReason, EventKind, RecordingStats, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.session.writer import DiskFullError, SessionWriter
from dresscapture.stillness import Stillness, StillnessTracker

_log = logging.getLogger(__name__)

#: States kept for keypoint capture's stillness test (2 s at 1 kHz: more than one hold).
_RECENT = 2000


def _next_tick(tick: float, interval: float, now: float) -> float:
    """The next time on a fixed grid (late loops do not drift it), never in the past."""
    tick += interval
    return tick if tick > now else now + interval


class Recorder:
    """Record one trial from ``backend`` into a new session of ``store``.

    Parameters
    ----------
    backend : Backend
        Connected; any backend of the protocol.
    store : SessionStore
        Where the session file is created.
    trial : TrialInfo
        Garment, subject, operator (the trial's metadata).
    driver : Driver, optional
        Stepped with the newest state after each drain; its targets go to ``backend.guide()``.
    keypoints : KeypointSet, optional
        Keypoints measured before (e.g. reused for several trials of one posture).
    config : CaptureConfig, optional
    live : LiveServer, optional
        Also serve the recording live (Foxglove's WebSocket protocol) while it is written.
    """

    def __init__(
        self,
        backend: Backend,
        store: SessionStore,
        *,
        trial: TrialInfo,
        driver: Driver | None = None,
        keypoints: KeypointSet | None = None,
        config: CaptureConfig | None = None,
        live: LiveServer | None = None,
    ) -> None:
        self.backend = backend
        self.store = store
        self.trial = trial
        self.config = config or CaptureConfig()
        self.session_id = store.new_session_id()
        self.path = store.root / f"{self.session_id}.mcap"
        self._driven = DrivenArms(driver) if driver is not None else None
        self._initial_keypoints = keypoints
        self._live_server = live
        self._handoff = Handoff(self.config.queue_capacity)
        self._stop = threading.Event()
        self._driver_done = threading.Event()
        self._lock = threading.Lock()
        self._state = CaptureState.RECORDING
        self._end: tuple[EndReason, str] | None = None
        self._latest: RobotState | None = None
        self._recent: collections.deque[RobotState] = collections.deque(maxlen=_RECENT)
        self._recent_ready = threading.Condition()
        self._keypoint_step = KeypointStep()
        self._writer: SessionWriter | None = None
        self._final_stats: RecordingStats | None = None
        self._result: RecordingResult | None = None
        self._live = LiveFeed(self.status, self.config.live_rate_hz, n_arms=len(backend.info.arms))
        self._threads: list[threading.Thread] = []

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Create the session file and start recording."""
        if self._threads:
            raise SessionError("this recorder was started already; use a new Recorder per trial")
        self.backend.require_connected()
        self.store.create()
        # The recording starts now: what the backend buffered before belongs to no trial.
        self.backend.drain(timeout=0.0)
        first = self.backend.read_state()
        live = self._live_server
        self._writer = SessionWriter(
            self.path,
            session_id=self.session_id,
            trial=self.trial,
            backend=self.backend.info,
            origin=ClockOrigin(backend_time=first.time, unix_ns=time.time_ns()),
            config=self.config.writer,
            live=live.open_session(self.session_id) if live is not None else None,
            journal=live is None,  # live: chunks close every 20 ms for the view anyway
        )
        self._handoff.attach(self._writer.journal)
        self._latest = first
        self._threads = [
            threading.Thread(target=self._write_loop, name="dresscapture-writer", daemon=True),
            threading.Thread(target=self._capture_loop, name="dresscapture-capture", daemon=True),
        ]
        self._event(EventKind.START, f"recording {self.session_id}")
        if self._initial_keypoints is not None:
            self.set_keypoints(self._initial_keypoints)
        for thread in self._threads:
            thread.start()
        self._live.start(self.backend.consumer_priority)

    def stop(self, reason: EndReason = EndReason.STOPPED, message: str = "") -> RecordingResult:
        """End the recording (safe to call again: returns the same result)."""
        if self._result is not None:
            return self._result
        if not self._threads:
            raise SessionError("the recorder was never started")
        self._finish(reason, message)
        for thread in self._threads:
            thread.join()
        self._live.stop()
        assert self._final_stats is not None
        self._result = RecordingResult(
            self.session_id, self.path, self._final_stats, self._keypoint_step.keypoints
        )
        return self._result

    def _finish(self, reason: EndReason, message: str) -> None:
        with self._lock:
            if self._end is None:
                self._end = (reason, message)
                self._state = CaptureState.FAILED if reason.abnormal else CaptureState.ENDED
        self._stop.set()
        self._driver_done.set()

    @property
    def result(self) -> RecordingResult:
        if self._result is None:
            raise SessionError("the recording has not ended yet; call stop()")
        return self._result

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.stop(EndReason.COMPLETED)
        else:
            self.stop(EndReason.STOPPED, f"stopped by {exc_type.__name__ if exc_type else ''}")

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the driver finished or the recording ended; False on timeout."""
        return self._driver_done.wait(timeout)

    @property
    def ended(self) -> bool:
        """True once the recording stopped (for whatever reason)."""
        return self._stop.is_set()

    # -- what callers add --------------------------------------------------------------------

    def add_observer(self, observer: Observer) -> Callable[[], None]:
        """Call ``observer(LiveUpdate)`` on the live thread; returns an unsubscribe function."""
        return self._live.subscribe(observer)

    def set_driver(self, driver: Driver | None) -> None:
        """Start (or stop, with None) driving the arms with ``driver``."""
        self._driver_done.clear()
        self._driven = DrivenArms(driver) if driver is not None else None

    def mark(self, kind: EventKind, message: str = "", **fields: object) -> None:
        """Record an event at the newest state's time (e.g. ``STOP_BUTTON``)."""
        self._event(kind, message, **fields)

    def discard(self, message: str = "discarded while recording") -> None:
        """Mark this trial discarded now (an event, and the annotation; reversible later)."""
        self._event(EventKind.DISCARD, message)
        update_annotation(self.path, self.session_id, kept=False, notes=message)

    def write_path(self, path: TimedPath, source: str) -> None:
        """Record the path a replay is about to execute."""
        t = self._now()
        self._put_op(lambda w: w.write_path(t, path, source))
        self._event(EventKind.PATH_STARTED, source)

    def _now(self) -> float:
        """The robot clock now, for an event: the backend's newest state (``clock``). The
        capture loop's last drained state is up to a drain behind (its wait, longer on a busy
        computer), so an operator's two marks stamped with it would be that much off the robot
        time between them. The drained state where the backend gives no time (a fault)."""
        try:
            return self.backend.clock()
        except BackendError:
            latest = self._latest
            return latest.time if latest is not None else 0.0

    def _put_op(self, func: Callable[[SessionWriter], None]) -> None:
        self._handoff.put_op(func)

    def _event(self, kind: EventKind, message: str = "", **fields: object) -> None:
        t = self._now()
        self._put_op(lambda w: w.write_event(t, kind, message, **fields))

    # -- keypoints ---------------------------------------------------------------------------

    def capture_keypoint(
        self,
        name: str,
        *,
        arm: int = 0,
        tool_offset: ArrayLike | None = None,
        stillness: Stillness | None = None,
    ) -> Keypoint:
        """Take keypoint ``name`` at ``arm``'s tool tip once it holds still (the operator
        confirmed it): the mean over the still stretch (:mod:`~dresscapture.stillness`).
        ``tool_offset`` (end-effector frame, m) defaults to the backend's
        (:attr:`Backend.tool_offset`: the real pair's robot file sets it).

        Raises :class:`~dresscapture.stillness.NotSettledError` (a
        :class:`GeometryError`) when the arm does not settle within ``stillness.timeout`` s of
        the backend's clock. Once wrist, elbow and shoulder are all captured the frame and ψ are
        computed and stored; degenerate keypoints raise :class:`GeometryError` (and are
        recorded as rejected) — capture the one the message names again.

        A scripted driver's touches (reported through ``Driver.touching``) are taken at once on
        the capture thread: the driver itself says when its end effector is on the point.
        """
        state = self._latest
        if state is None:
            raise SessionError("no robot state yet; start the recorder first")
        step = self._keypoint_step
        if tool_offset is None:
            tool_offset = self.backend.tool_offset
        if threading.current_thread() in self._threads:
            keypoint = step.take(name, state, arm=arm, tool_offset=tool_offset)
        else:
            offset = np.asarray(tool_offset, dtype=np.float64)
            if offset.shape != (3,) or not np.all(np.isfinite(offset)):
                raise GeometryError(f"the tool offset must be a finite (3,) vector, got {offset}")
            if arm not in range(len(state.arms)):
                raise GeometryError(f"there is no arm {arm}; arms are 0..{len(state.arms) - 1}")
            point, at = self._still_point(arm, offset, stillness or Stillness())
            keypoint = step.take_point(name, point, at, arm, offset)
        x, y, z = keypoint.position.tolist()
        self._event(EventKind.KEYPOINT_CAPTURED, name, arm=arm, x=x, y=y, z=z)
        if step.complete:
            try:
                keypoints = step.build()
            except GeometryError as error:
                self._event(EventKind.KEYPOINTS_REJECTED, str(error))
                raise
            self._store_keypoints(keypoints)
        return keypoint

    def _still_point(
        self, arm: int, offset: FloatArray, stillness: Stillness
    ) -> tuple[FloatArray, float]:
        """Wait until ``arm``'s tool tip holds still; its mean position and the backend time."""
        with self._recent_ready:
            recent = list(self._recent)
        start = recent[-1].time if recent else None
        tracker = StillnessTracker(stillness, start=start)
        last_new = time.monotonic()
        newest = -math.inf
        while True:
            for state in recent:
                if state.time > newest:
                    tracker.add(state.time, tool_point(state.arms[arm].ee_pose, offset))
                    newest = state.time
            if tracker.settled():
                return tracker.point(), newest
            if tracker.timed_out:
                raise tracker.refusal(arm_label(arm))
            if self.ended:
                raise SessionError("the recording ended before the keypoint could be taken")
            now = time.monotonic()
            with self._recent_ready:
                self._recent_ready.wait(0.05)
                recent = [s for s in self._recent if s.time > newest]
            if recent:
                last_new = now
            elif now - last_new > NO_STATE_TIMEOUT:
                raise SessionError(
                    f"no robot state for {NO_STATE_TIMEOUT:.0f} s while taking a keypoint; "
                    "check the robot connection"
                )

    def set_keypoints(self, keypoints: KeypointSet) -> None:
        """Use ``keypoints`` for this trial (stored at once, with ψ and the frame)."""
        self._keypoint_step.use(keypoints)
        self._store_keypoints(keypoints)

    def _store_keypoints(self, keypoints: KeypointSet) -> None:
        t = self._now()
        self._put_op(lambda w: w.write_keypoints(keypoints, t))
        self._event(EventKind.KEYPOINTS_SET, f"psi = {np.rad2deg(keypoints.psi):.1f} deg")
        self._live.set_frame(keypoints.frame)

    @property
    def keypoints(self) -> KeypointSet | None:
        return self._keypoint_step.keypoints

    # -- status ------------------------------------------------------------------------------

    def status(self) -> CaptureStatus:
        """The counters now (thread-safe)."""
        writer = self._writer
        handoff = self._handoff
        latest, first = self._latest, handoff.first_time
        elapsed = latest.time - first if latest is not None and first is not None else 0.0
        with self._lock:
            state = self._state
            message = self._end[1] if self._end else ""
        return CaptureStatus(
            state=state,
            elapsed=elapsed,
            samples=handoff.samples,
            written=writer.samples if writer else 0,
            dropped_queue=handoff.dropped_queue,
            missing_cycles=handoff.missing_cycles,
            max_gap=writer.max_gap if writer else 0.0,
            writer_cpu=handoff.file_cpu,
            keypoints=self._keypoint_step.captured(),
            psi=keypoints.psi if (keypoints := self._keypoint_step.keypoints) else None,
            message=message,
        )

    # -- the threads -------------------------------------------------------------------------

    def _step_driver(self, latest: RobotState) -> None:
        driven = self._driven
        if driven is None:
            return
        step = driven.step(latest)
        if step.touching is not None and not self._keypoint_step.has(step.touching[0]):
            self.capture_keypoint(step.touching[0], arm=step.touching[1])
        if step.demonstrating is not None:
            start, end = EventKind.DEMONSTRATION_START, EventKind.DEMONSTRATION_END
            self._event(start if step.demonstrating else end)
        if step.targets is None:
            self._driven = None
            self._event(EventKind.NOTE, "driver finished")
            self._driver_done.set()
        else:
            self.backend.guide(step.targets)

    def _take(self, states: list[RobotState]) -> list[RobotState]:
        self._handoff.offer_all(states)
        for state in states:
            self._live.push(state)
        if states:
            self._latest = states[-1]
            with self._recent_ready:
                self._recent.extend(states)
                self._recent_ready.notify_all()
        return states

    def _capture_loop(self) -> None:
        raise_scheduling(self.backend.consumer_priority)
        config = self.config
        next_status = time.monotonic()
        next_garment = -math.inf  # on the backend's clock: a free-running twin has its own pace
        try:
            while not self._stop.is_set():
                started = time.monotonic()
                states = self._take(self.backend.drain(timeout=0.05))
                if states:
                    self._step_driver(states[-1])
                    if states[-1].time >= next_garment:
                        garment = self.backend.garment_state()
                        if garment is not None and garment.time >= next_garment:
                            next_garment = garment.time + config.garment_interval
                            self._put_op(
                                functools.partial(SessionWriter.write_garment, garment=garment)
                            )
                if started >= next_status:
                    next_status = _next_tick(next_status, config.status_interval, started)
                    self._write_status()
                rest = config.poll_interval - (time.monotonic() - started)
                if rest > 0:
                    self._stop.wait(rest)
            if self._end is not None and not self._end[0].abnormal:
                self._take(self.backend.drain(timeout=0.0))  # every cycle up to the stop
        except BackendError as error:
            _log.error("robot error while recording %s: %s", self.session_id, error)
            self._event(EventKind.BACKEND_ERROR, str(error))
            self._finish(EndReason.BACKEND_ERROR, f"robot error: {error}")
        except GeometryError as error:  # a scripted driver touched degenerate keypoints
            self._finish(EndReason.STOPPED, f"keypoints rejected: {error}")
        except Exception as error:
            _log.exception("the capture loop of %s failed", self.session_id)
            self._finish(EndReason.BACKEND_ERROR, f"capture loop failed: {error!r}")
        finally:
            self._write_status()
            self._event(EventKind.STOP, self._end[1] if self._end else "")
            self._handoff.close()

    def _write_status(self) -> None:
        counters = self.status().counters()
        t = self._now()
        self._put_op(lambda w: w.write_status(t, counters))

    def _write_loop(self) -> None:
        raise_scheduling(self.backend.consumer_priority)
        writer = self._writer
        assert writer is not None
        error = self._handoff.run_writer(writer, writer.wake_interval)
        if isinstance(error, DiskFullError):
            self._finish(EndReason.DISK_FULL, str(error))
        elif error is not None:
            _log.error("the writer of %s failed: %s", self.session_id, error)
            self._finish(EndReason.WRITE_ERROR, str(error))
        self._stop.set()
        reason, message = self._end or (EndReason.COMPLETED, "")
        self._final_stats = self._handoff.stats(writer, reason, message)
        writer.close(self._final_stats)
