"""The recording loop: read a backend at its control rate and write the session, live.

A :class:`Recorder` runs three threads. The capture thread drains the backend (every control
cycle since the previous drain), counts cycles the backend never delivered (``seq`` gaps),
steps an optional :class:`~dresscapture.robots.base.Driver` with the newest state and passes its
targets to ``backend.guide()``, and hands every state to the writer thread through a bounded
queue (a full queue drops the state and counts it). The writer thread owns the
:class:`~dresscapture.session.writer.SessionWriter`. The live thread feeds observers
(:mod:`dresscapture.session.live`). Nothing here knows which backend it reads.

Keypoint capture is a step of the same loop: with an arm's end effector at the wrist, elbow and
shoulder, :meth:`Recorder.capture_keypoint` takes the newest state's end-effector position (plus
an optional tool offset in the end-effector frame); once all three are there, the dressing frame
and ψ are computed at once and stored, and degenerate keypoints are refused with the
:class:`~dresscapture.errors.GeometryError` to show the operator. A scripted driver (the twin's
expert, :class:`~dresscapture.robots.synthetic_driver.SyntheticDresser`) that reports what it is
touching has its keypoints confirmed automatically.

Example::

    store = SessionStore("sessions")
    with SyntheticBackend() as robot, Recorder(robot, store, trial=trial) as recorder:
        recorder.add_observer(print_status)
        recorder.set_driver(SyntheticDresser.for_seed(0))
        recorder.wait(timeout=30.0)
    print(recorder.result.summary_line())
"""

from __future__ import annotations

import functools
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol, Self, cast, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from dresscapture.errors import BackendError, DresscaptureError, GeometryError, SessionError
from dresscapture.robots.base import Backend, Driver, RobotState, TimedPath
from dresscapture.session.annotations import update_annotation
from dresscapture.session.live import CaptureState, CaptureStatus, LiveFeed, Observer
from dresscapture.session.records import (
    KEYPOINT_NAMES,
    EndReason,
    EventKind,
    Keypoint,
    KeypointSet,
    RecordingStats,
    TrialInfo,
)
from dresscapture.session.store import SessionStore
from dresscapture.session.writer import (
    ClockOrigin,
    DiskFullError,
    SessionWriteError,
    SessionWriter,
    WriterConfig,
)

_log = logging.getLogger(__name__)


@runtime_checkable
class ScriptedDriver(Driver, Protocol):
    """A driver that says what it is doing (the twin's expert, the synthetic dresser)."""

    def touching(self) -> tuple[str, int] | None:
        """``(keypoint name, arm)`` while that arm's end effector rests on the keypoint."""
        ...

    def demonstrating(self) -> bool:
        """True while the dressing motion itself runs."""
        ...


@dataclass(frozen=True)
class CaptureConfig:
    """Settings of the recording loop."""

    queue_capacity: int = 10_000
    """Control cycles that may wait for the writer (10 s at 1 kHz) before cycles are dropped."""
    poll_interval: float = 0.005
    """Seconds between drains of the backend."""
    status_interval: float = 1.0
    """Seconds between ``/capture/status`` records."""
    garment_interval: float = 1.0 / 30.0
    """Seconds between garment states, for backends that simulate a garment."""
    live_rate_hz: float = 30.0
    """Observer updates per second."""
    writer: WriterConfig = field(default_factory=WriterConfig)

    def __post_init__(self) -> None:
        if self.queue_capacity < 1:
            raise ValueError(f"queue_capacity must be at least 1, got {self.queue_capacity}")
        for name in ("poll_interval", "status_interval", "garment_interval", "live_rate_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class RecordingResult:
    """What a finished recording produced."""

    session_id: str
    path: Path
    stats: RecordingStats
    keypoints: KeypointSet | None

    @property
    def dropped(self) -> int:
        return self.stats.dropped

    def summary_line(self) -> str:
        """One line for people, e.g. for the CLI."""
        s = self.stats
        load = 100.0 * s.writer_cpu / s.duration if s.duration > 0 else 0.0
        return (
            f"{self.path.name}: {s.ended.value}, {s.duration:.1f} s, {s.samples} samples, "
            f"{s.dropped} dropped ({s.dropped_queue} queue, {s.missing_cycles} missing), "
            f"max gap {s.max_gap * 1000:.1f} ms, writer {load:.1f} % of a core"
        )


@dataclass(frozen=True)
class _Op:
    """A non-sample item for the writer thread (never dropped)."""

    func: Callable[[SessionWriter], None]


_STOP = object()


def raise_process_priority(nice: int = -10) -> bool:
    """Best effort: run the calling thread, and every thread it starts afterwards, at ``nice``.

    Call it once, before starting a :class:`Recorder`, in a process whose main job is
    recording (``dresscapture record`` does): on a busy machine the 1 kHz capture and the chunk
    closes, which bound what a crash loses, are then delayed less. All threads of the process
    should get it, not only the recorder's — a thread holding the GIL at normal priority would
    hold up the others. Needs CAP_SYS_NICE (root) to go below 0; returns False without it.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)  # Linux: the calling thread; inherited
    except (OSError, AttributeError) as error:
        _log.info("recording at normal priority (%s)", error)
        return False
    return True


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
    ) -> None:
        self.backend = backend
        self.store = store
        self.trial = trial
        self.config = config or CaptureConfig()
        self.session_id = store.new_session_id()
        self.path = store.root / f"{self.session_id}.mcap"
        self._driver = driver
        self._scripted = isinstance(driver, ScriptedDriver)
        self._initial_keypoints = keypoints
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._driver_done = threading.Event()
        self._lock = threading.Lock()
        self._state = CaptureState.RECORDING
        self._end: tuple[EndReason, str] | None = None
        self._latest: RobotState | None = None
        self._first_time: float | None = None
        self._last_seq: int | None = None
        self._samples = self._dropped_queue = self._missing = 0
        self._captured: dict[str, Keypoint] = {}
        self._keypoints: KeypointSet | None = None
        self._demonstrating = False
        self._writer: SessionWriter | None = None
        self._writer_cpu = 0.0
        self._final_stats: RecordingStats | None = None
        self._result: RecordingResult | None = None
        self._live = LiveFeed(self.status, self.config.live_rate_hz)
        self._threads: list[threading.Thread] = []

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Create the session file and start recording."""
        if self._threads:
            raise SessionError("this recorder was started already; use a new Recorder per trial")
        self.backend.require_connected()
        self.store.create()
        first = self.backend.read_state()
        origin = ClockOrigin(backend_time=first.time, unix_ns=time.time_ns())
        self._writer = SessionWriter(
            self.path,
            session_id=self.session_id,
            trial=self.trial,
            backend=self.backend.info,
            origin=origin,
            config=self.config.writer,
        )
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
        self._live.start()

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
            self.session_id, self.path, self._final_stats, self._keypoints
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
        return self._stop.is_set()

    # -- what callers add --------------------------------------------------------------------

    def add_observer(self, observer: Observer) -> Callable[[], None]:
        """Call ``observer(LiveUpdate)`` on the live thread; returns an unsubscribe function."""
        return self._live.subscribe(observer)

    def set_driver(self, driver: Driver | None) -> None:
        """Start (or stop, with None) driving the arms with ``driver``."""
        self._driver_done.clear()
        self._scripted = isinstance(driver, ScriptedDriver)
        self._driver = driver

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
        latest = self._latest
        return latest.time if latest is not None else 0.0

    def _put_op(self, func: Callable[[SessionWriter], None]) -> None:
        self._queue.put(_Op(func))

    def _event(self, kind: EventKind, message: str = "", **fields: object) -> None:
        t = self._now()
        self._put_op(lambda w: w.write_event(t, kind, message, **fields))

    # -- keypoints ---------------------------------------------------------------------------

    def capture_keypoint(
        self, name: str, *, arm: int = 0, tool_offset: ArrayLike = (0.0, 0.0, 0.0)
    ) -> Keypoint:
        """Take keypoint ``name`` at ``arm``'s end effector now (the operator confirmed it).

        Once wrist, elbow and shoulder are all captured the frame and ψ are computed and
        stored; degenerate keypoints raise :class:`GeometryError` (and are recorded as
        rejected) — capture the one the message names again.
        """
        if name not in KEYPOINT_NAMES:
            raise GeometryError(f"unknown keypoint {name!r}; capture one of {KEYPOINT_NAMES}")
        state = self._latest
        if state is None:
            raise SessionError("no robot state yet; start the recorder first")
        if arm not in range(len(state.arms)):
            raise GeometryError(f"there is no arm {arm}")
        pose = state.arms[arm].ee_pose
        offset = np.asarray(tool_offset, dtype=np.float64)
        position = pose[:3, :3] @ offset + pose[:3, 3]
        keypoint = Keypoint(name, position, "end_effector", arm, offset, state.time)
        x, y, z = position.tolist()
        self._event(EventKind.KEYPOINT_CAPTURED, name, arm=arm, x=x, y=y, z=z)
        with self._lock:
            self._captured[name] = keypoint
            complete = all(n in self._captured for n in KEYPOINT_NAMES)
            points = dict(self._captured)
        if complete:
            try:
                keypoints = KeypointSet(**points)
            except GeometryError as error:
                self._event(EventKind.KEYPOINTS_REJECTED, str(error))
                raise
            self.set_keypoints(keypoints)
        return keypoint

    def set_keypoints(self, keypoints: KeypointSet) -> None:
        """Use ``keypoints`` for this trial (stored at once, with ψ and the frame)."""
        t = self._now()
        with self._lock:
            self._keypoints = keypoints
            self._captured = {n: getattr(keypoints, n) for n in KEYPOINT_NAMES}
        self._put_op(lambda w: w.write_keypoints(keypoints, t))
        self._event(EventKind.KEYPOINTS_SET, f"psi = {np.rad2deg(keypoints.psi):.1f} deg")
        self._live.set_frame(keypoints.frame)

    @property
    def keypoints(self) -> KeypointSet | None:
        return self._keypoints

    # -- status ------------------------------------------------------------------------------

    def status(self) -> CaptureStatus:
        """The counters now (thread-safe)."""
        writer = self._writer
        latest, first = self._latest, self._first_time
        elapsed = latest.time - first if latest is not None and first is not None else 0.0
        with self._lock:
            captured = tuple(n for n in KEYPOINT_NAMES if n in self._captured)
            state = self._state
            message = self._end[1] if self._end else ""
        return CaptureStatus(
            state=state,
            elapsed=elapsed,
            samples=self._samples,
            written=writer.samples if writer else 0,
            dropped_queue=self._dropped_queue,
            missing_cycles=self._missing,
            max_gap=writer.max_gap if writer else 0.0,
            writer_cpu=self._writer_cpu,
            keypoints=captured,
            psi=self._keypoints.psi if self._keypoints else None,
            message=message,
        )

    # -- the threads -------------------------------------------------------------------------

    def _accept(self, state: RobotState) -> None:
        if self._last_seq is not None:
            step = state.seq - self._last_seq
            if step <= 0:
                _log.warning("backend repeated cycle %d; ignored", state.seq)
                return
            self._missing += step - 1
        else:
            self._first_time = state.time
        self._last_seq = state.seq
        self._samples += 1
        if self._queue.qsize() >= self.config.queue_capacity:
            self._dropped_queue += 1
        else:
            self._queue.put(state)
        self._live.push(state)

    def _step_driver(self, latest: RobotState) -> None:
        driver = self._driver
        if driver is None:
            return
        targets: Mapping[int, Any] | None = driver.step(latest)
        if self._scripted:
            scripted = cast(ScriptedDriver, driver)
            touching = scripted.touching()
            if touching is not None and touching[0] not in self._captured:
                self.capture_keypoint(touching[0], arm=touching[1])
            demonstrating = scripted.demonstrating()
            if demonstrating != self._demonstrating:
                self._demonstrating = demonstrating
                kind = (
                    EventKind.DEMONSTRATION_START if demonstrating else EventKind.DEMONSTRATION_END
                )
                self._event(kind)
        if targets is None:
            self._driver = None
            self._event(EventKind.NOTE, "driver finished")
            self._driver_done.set()
        else:
            self.backend.guide(targets)

    def _capture_loop(self) -> None:
        config = self.config
        next_status = next_garment = time.monotonic()
        try:
            while not self._stop.is_set():
                started = time.monotonic()
                states = self.backend.drain(timeout=0.05)
                for state in states:
                    self._accept(state)
                if states:
                    self._latest = states[-1]
                    self._step_driver(states[-1])
                if started >= next_garment:
                    next_garment = started + config.garment_interval
                    garment = self.backend.garment_state()
                    if garment is not None:
                        self._put_op(
                            functools.partial(SessionWriter.write_garment, garment=garment)
                        )
                if started >= next_status:
                    next_status = started + config.status_interval
                    self._write_status()
                rest = config.poll_interval - (time.monotonic() - started)
                if rest > 0:
                    self._stop.wait(rest)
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
            self._queue.put(_STOP)

    def _write_status(self) -> None:
        s = self.status()
        counters = {
            "elapsed": s.elapsed,
            "samples": s.samples,
            "dropped_queue": s.dropped_queue,
            "missing_cycles": s.missing_cycles,
            "max_gap": s.max_gap,
            "writer_cpu": s.writer_cpu,
        }
        t = self._now()
        self._put_op(lambda w: w.write_status(t, counters))

    def _write_loop(self) -> None:
        writer = self._writer
        assert writer is not None
        cpu_start = time.thread_time()
        # Wake once per chunk, write everything queued and close the chunk: a killed process
        # loses at most about one chunk interval, and the writer wakes only 1/interval times a
        # second (waking per sample costs more than writing it).
        interval = self.config.writer.chunk_interval
        get = self._queue.get_nowait
        deadline = time.monotonic()
        try:
            running = True
            while running:
                try:
                    while True:
                        item = get()
                        if isinstance(item, RobotState):
                            writer.write_state(item)
                        elif isinstance(item, _Op):
                            item.func(writer)
                        elif item is _STOP:
                            running = False
                            break
                except queue.Empty:
                    pass
                writer.flush()
                self._writer_cpu = time.thread_time() - cpu_start
                deadline = max(deadline + interval, time.monotonic() - interval)
                if running:
                    time.sleep(max(0.0, deadline - time.monotonic()))
        except SessionWriteError as error:
            reason = (
                EndReason.DISK_FULL if isinstance(error, DiskFullError) else EndReason.WRITE_ERROR
            )
            _log.error("%s", error)
            self._finish(reason, str(error))
        except DresscaptureError as error:
            _log.exception("the writer of %s failed", self.session_id)
            self._finish(EndReason.WRITE_ERROR, str(error))
        finally:
            self._stop.set()
            self._writer_cpu = time.thread_time() - cpu_start
            reason, message = self._end or (EndReason.COMPLETED, "")
            first, last = writer.first_time, writer.last_time
            self._final_stats = RecordingStats(
                ended=reason,
                message=message,
                samples=writer.samples,
                dropped_queue=self._dropped_queue,
                missing_cycles=self._missing,
                max_gap=writer.max_gap,
                duration=(last - first) if first is not None and last is not None else 0.0,
                writer_cpu=self._writer_cpu,
            )
            writer.close(self._final_stats)
