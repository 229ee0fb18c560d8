"""The live view of a recording: status counters and recent samples for plots.

A :class:`~dresscapture.capture.Recorder` publishes through a :class:`LiveFeed`. Observers are
plain callables ``(LiveUpdate) -> None`` registered with ``Recorder.add_observer``; they are
called on the feed's own thread, about ``rate_hz`` times a second, with every sample that
arrived since the previous call and the current :class:`CaptureStatus`. The capture loop never
calls observer code, so a slow or failing observer cannot make the recording drop samples (a
failing one is logged and unsubscribed). A Qt app forwards each update through a signal (queued
connection) and must not touch widgets from the callback itself.

Example::

    def plot(update: LiveUpdate) -> None:
        if update.spherical is not None:
            phi_arm0 = update.spherical[:, 0, 2]     # (N,), radians
        print(update.status.samples, update.status.dropped, update.status.max_gap)

    unsubscribe = recorder.add_observer(plot)
"""

from __future__ import annotations

import enum
import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dresscapture.geometry import DressingFrame
from dresscapture.robots.base import RobotState
from dresscapture.scheduling import raise_scheduling

FloatArray = NDArray[np.float64]

_log = logging.getLogger(__name__)


class CaptureState(enum.Enum):
    """Where a recording is."""

    RECORDING = "recording"
    ENDED = "ended"
    """Closed normally (duration, driver finished, operator stop)."""
    FAILED = "failed"
    """Closed because of a robot error, a full disk or another failure (see the message)."""


@dataclass(frozen=True)
class CaptureStatus:
    """Counters of a recording at one moment."""

    state: CaptureState
    elapsed: float
    """Backend time since the first sample, s."""
    samples: int
    """Control cycles handed to the writer."""
    written: int
    """Control cycles in the file so far."""
    dropped_queue: int
    """Cycles lost because the writer's queue was full."""
    missing_cycles: int
    """Cycles the backend never delivered (gaps in ``seq``)."""
    max_gap: float
    """Largest time between consecutive written samples, s."""
    writer_cpu: float
    """CPU time writing the file took so far, s: the writer thread's and the capture thread's
    appends to the state journal."""
    keypoints: tuple[str, ...] = ()
    """Keypoints captured so far."""
    psi: float | None = None
    """Elbow angle once the keypoints define a frame, rad."""
    message: str = ""

    @property
    def dropped(self) -> int:
        """Every cycle missing from the file."""
        return self.dropped_queue + self.missing_cycles

    def counters(self) -> dict[str, float]:
        """The fields of a ``/capture/status`` record."""
        return {
            "elapsed": self.elapsed,
            "samples": self.samples,
            "dropped_queue": self.dropped_queue,
            "missing_cycles": self.missing_cycles,
            "max_gap": self.max_gap,
            "writer_cpu": self.writer_cpu,
        }

    @property
    def writer_load(self) -> float:
        """Writer CPU as a fraction of one core over the elapsed time."""
        return self.writer_cpu / self.elapsed if self.elapsed > 0 else 0.0


@dataclass(frozen=True)
class LiveUpdate:
    """The samples that arrived since the previous update (N may be 0).

    Attributes
    ----------
    times : ndarray, shape (N,)
        Backend clock, s.
    seq : ndarray of int, shape (N,)
    ee_positions : ndarray, shape (N, A, 3)
        End-effector positions of the A arms in world, m.
    gripper_widths : ndarray, shape (N, A)
        m.
    spherical : ndarray, shape (N, A, 3), or None
        ``r`` (m), ``theta``, ``phi`` (rad) of each end effector in the dressing frame, once the
        keypoints are known.
    status : CaptureStatus
    """

    times: FloatArray
    seq: NDArray[np.int64]
    ee_positions: FloatArray
    gripper_widths: FloatArray
    spherical: FloatArray | None
    status: CaptureStatus


Observer = Callable[[LiveUpdate], None]


class LiveFeed:
    """Collects recent samples from the capture thread and hands them to observers.

    Parameters
    ----------
    status : callable
        Returns the current :class:`CaptureStatus` (called on the feed's thread).
    rate_hz : float
        Updates per second.
    max_pending : int
        Samples kept between updates; if observers fall behind, the oldest are skipped (the
        recording itself is not affected).
    n_arms : int
        Arms of the backend: the shape of an update's arrays when no sample came since the last.
    """

    def __init__(
        self,
        status: Callable[[], CaptureStatus],
        rate_hz: float = 30.0,
        max_pending: int = 10_000,
        n_arms: int = 2,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self._status = status
        self._n_arms = n_arms
        self._period = 1.0 / rate_hz
        self._pending: deque[RobotState] = deque(maxlen=max_pending)
        self._lock = threading.Lock()
        self._observers: list[Observer] = []
        self._frame: DressingFrame | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dresscapture-live", daemon=True)
        self._priority = 0

    def push(self, state: RobotState) -> None:
        """Queue one sample (capture thread; O(1))."""
        self._pending.append(state)

    def set_frame(self, frame: DressingFrame | None) -> None:
        """The dressing frame for φ, r, θ (None until the keypoints are known)."""
        self._frame = frame

    def subscribe(self, observer: Observer) -> Callable[[], None]:
        """Register an observer; returns a function that unregisters it (an update already
        being delivered may still reach it once)."""
        with self._lock:
            self._observers.append(observer)

        def unsubscribe() -> None:
            with self._lock:
                if observer in self._observers:
                    self._observers.remove(observer)

        return unsubscribe

    def start(self, priority: int = 0) -> None:
        """Start the feed's thread, at realtime (FIFO) ``priority`` where permitted (0: normal;
        see :attr:`Backend.consumer_priority`)."""
        self._priority = priority
        self._thread.start()

    def stop(self) -> None:
        """Send a last update (with the final status) and stop the thread."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        raise_scheduling(self._priority)
        while not self._stop.wait(self._period):
            self._publish()
        self._publish()

    def _take(self) -> list[RobotState]:
        batch = []
        pending = self._pending
        while pending:
            batch.append(pending.popleft())
        return batch

    def _publish(self) -> None:
        with self._lock:
            observers = list(self._observers)
        batch = self._take()
        if not observers:
            return
        update = self.make_update(batch, self._frame, self._status(), self._n_arms)
        for observer in observers:
            try:
                observer(update)
            except Exception:
                _log.exception("a recording observer failed and was unsubscribed")
                with self._lock:
                    if observer in self._observers:
                        self._observers.remove(observer)

    @staticmethod
    def make_update(
        batch: list[RobotState],
        frame: DressingFrame | None,
        status: CaptureStatus,
        n_arms: int = 2,
    ) -> LiveUpdate:
        """A :class:`LiveUpdate` from states (vectorised φ, r, θ); with no states, its arrays
        are empty with ``n_arms`` arms."""
        n_arms = len(batch[0].arms) if batch else n_arms
        positions = np.array(
            [[arm.ee_pose[:3, 3] for arm in s.arms] for s in batch], dtype=np.float64
        ).reshape(len(batch), n_arms, 3)
        widths = np.array(
            [[arm.gripper_width for arm in s.arms] for s in batch], dtype=np.float64
        ).reshape(len(batch), n_arms)
        spherical = None
        if frame is not None:
            flat = positions.reshape(-1, 3)
            spherical = (frame.to_spherical(flat) if flat.size else flat).reshape(positions.shape)
        return LiveUpdate(
            times=np.array([s.time for s in batch], dtype=np.float64),
            seq=np.array([s.seq for s in batch], dtype=np.int64),
            ee_positions=positions,
            gripper_widths=widths,
            spherical=spherical,
            status=status,
        )
