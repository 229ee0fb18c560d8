"""Settings, results and driver extensions of the recording loop."""

from __future__ import annotations

import gc
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

from dresscapture.robots.base import Driver
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.records import RecordingStats
from dresscapture.session.writer import WriterConfig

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


def raise_process_priority(steps: int = 10) -> bool:
    """Best effort: make the calling thread, and every thread it starts afterwards, ``steps``
    nice levels more urgent than now (at most -20).

    For processes that drive or record the arms at 1 kHz: on a busy machine their threads are
    then delayed less. Call it before starting threads — all of them should get it, since one
    holding the GIL at normal priority holds up the others. Needs CAP_SYS_NICE (root); returns
    whether the priority was raised.
    """
    try:
        current = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, max(-20, current - steps))  # Linux: this thread
    except (OSError, AttributeError) as error:
        _log.info("running at normal priority (%s)", error)
        return False
    return True


def prepare_recording_process(nice_steps: int = 10) -> bool:
    """Best effort: set up a process whose main job is recording (``dresscapture record``).

    Call it once before starting a :class:`Recorder`: it freezes the objects that exist now out
    of the garbage collector (``gc.freeze``), so full collections — which stop every thread —
    stay short, and calls :func:`raise_process_priority`, so the 1 kHz capture and the chunk
    closes, which bound what a crash loses, are delayed less. Returns whether the priority was
    raised.
    """
    gc.collect()
    gc.freeze()
    return raise_process_priority(nice_steps)
