"""Writing one session file while it is recorded.

The file is an MCAP file with zstd-compressed chunks, each followed by its message indexes, and
a summary (chunk, metadata and attachment indexes, statistics) at the end — what every MCAP
reader, Foxglove's indexed reader included, expects. foxglove-sdk's Rust writer writes it by
default (:mod:`dresscapture.session.engines`). Chunks are closed by time —
:meth:`SessionWriter.flush`, every ``chunk_interval`` seconds, and whenever a record other than
a robot state is written — not only by size. With ``journal=True`` the writer also keeps
the recording's state journal beside the file (:mod:`dresscapture.session.journal`), which the
capture thread appends every control cycle to: a process killed at any moment loses only the
cycles not yet drained from the robot, since :func:`dresscapture.session.recover.recover_session`
rebuilds every complete chunk and adds the journal's newer states. The journal is deleted when
the file is closed.

Robot states are written in batches (:meth:`SessionWriter.write_states`), serialized straight
from their arrays (:mod:`dresscapture.session.wire`). With a live server
(:mod:`dresscapture.session.live_server`) every message also goes to its channels, from this
thread, as the same bytes.

Write errors (a full disk above all) stop the writer: the file is truncated to the end of the
last complete record, an end record and a footer are appended when the space allows, and
:class:`SessionWriteError` (:class:`DiskFullError` for a full disk) says what happened. The
result is a valid MCAP file holding every complete chunk.

A :class:`SessionWriter` belongs to one thread (the recorder's writer thread); it is not
thread-safe.
"""

from __future__ import annotations

import errno
import logging
import math
import os
from bisect import bisect_left
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import accumulate, repeat
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dresscapture.errors import SessionError
from dresscapture.robots.base import BackendInfo, GarmentState, RobotState, TimedPath
from dresscapture.session import foxglove as fg
from dresscapture.session import messages, wire
from dresscapture.session import schemas as sc
from dresscapture.session.engines import Engine, Logger, open_engine
from dresscapture.session.journal import StateJournal, journal_path
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.metadata import (
    META_BACKEND,
    META_KEYPOINTS,
    META_RECORDING,
    META_SESSION,
    META_TRIAL,
    ClockOrigin,
    backend_metadata,
    backend_warnings,
    session_metadata,
)
from dresscapture.session.records import EndReason, EventKind, RecordingStats, TrialInfo
from dresscapture.session.sink import FileSink, Syncer, fsync_dir
from dresscapture.session.view import FoxgloveView

_log = logging.getLogger(__name__)

_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
#: Bytes kept allocated past the end of a file being written: room for the data written until
#: the next reservation (renewed every _RESERVE_STEP bytes) and the end record, plus an
#: estimate of the summary section per chunk (its chunk index and statistics).
_END_RESERVE = 256 * 1024
_RESERVE_STEP = 128 * 1024
_SUMMARY_PER_CHUNK = 160


class SessionWriteError(SessionError):
    """Writing a session file failed; the file keeps everything up to its last complete chunk."""


class DiskFullError(SessionWriteError):
    """The disk (or quota, or file-size limit) ran out while recording."""


@dataclass(frozen=True)
class WriterConfig:
    """How a session file is written."""

    chunk_interval: float = 0.5
    """Seconds between chunk closes (:meth:`SessionWriter.flush`) while only robot states come:
    the recorder's writer thread wakes this often. A killed process loses no more for it, since
    the states are in the journal (:mod:`dresscapture.session.journal`) as they are drained, and
    every other record wakes the writer and is closed into a chunk at once; a power loss loses
    up to this plus ``fsync_interval``."""
    journal_span: float = 2.0
    """Seconds of control cycles the state journal holds (at the backend's control rate): a
    chunk interval and 1.5 s to spare, so that only a writer held up for longer leaves cycles
    outside it (they are still written, but a kill meanwhile loses them). A suite run beside a
    CPU-bound process once held the writer up 0.3 s past its wake."""
    unjournaled_chunk_interval: float = 0.02
    """Seconds between the recorder writer's wake-ups and chunk closes when there is no state
    journal: while a live server is attached (how late the live view is), or where the journal
    could not be mapped. A kill then loses about this interval."""
    chunk_size: int = 1 << 20
    """Also close a chunk once it holds this many uncompressed bytes."""
    fsync_interval: float = 1.0
    """fsync the file this often (on a thread of its own), s; bounds what a power loss
    loses."""
    viz_rate_hz: float = 20.0
    """Rate of the Foxglove channels (``/tf``, end-effector poses), Hz."""
    path_rate_hz: float = 10.0
    """Points per second of the end-effector paths drawn in ``/scene/paths``."""
    path_block: float = 5.0
    """Seconds of path per scene entity (see :func:`foxglove.path_segment`)."""
    path_update: float = 0.5
    """How often the newest path block is rewritten, s."""
    spherical_rate_hz: float = 100.0
    """Rate of ``/spherical`` (both end effectors' r, θ, φ once the keypoints are set), Hz."""
    engine: Engine = Engine.FOXGLOVE
    """The MCAP writer: foxglove-sdk's Rust writer, or the ``mcap`` package's Python writer
    with protobuf's message classes (the reference, slower)."""

    def __post_init__(self) -> None:
        for name in (
            "chunk_interval",
            "unjournaled_chunk_interval",
            "journal_span",
            "fsync_interval",
            "viz_rate_hz",
            "path_rate_hz",
            "path_block",
            "path_update",
            "spherical_rate_hz",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.chunk_size < 1024:
            raise ValueError(f"chunk_size must be at least 1024 bytes, got {self.chunk_size}")


def _raise(error: OSError) -> None:
    raise error


class LiveChannels(Protocol):
    """Where a writer also sends its messages while a live server runs
    (:class:`dresscapture.session.live_server.LiveSession`)."""

    @property
    def loggers(self) -> Mapping[str, Logger]:
        """The live channels' loggers by topic."""
        ...

    def latch(self, topic: str, data: bytes, log_time: int) -> None:
        """Keep a message that is sent once (the person's arm) for clients that come later."""

    def flush(self) -> None:
        """Called at every chunk close: resend kept messages to clients that came later."""

    def close(self) -> None: ...


#: Topics written once or rarely whose last message a live client that connects later needs.
LATCHED_TOPICS = frozenset({"/keypoints", "/scene/arm", "/path/generated"})


def _pack(message: Any) -> bytes:
    data: bytes = message.SerializeToString()
    return data


class SessionWriter:
    """Write one session file; end it with :meth:`close` and the recording's end status."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        session_id: str,
        trial: TrialInfo,
        backend: BackendInfo,
        origin: ClockOrigin,
        config: WriterConfig | None = None,
        live: LiveChannels | None = None,
        journal: bool = False,
    ) -> None:
        self.path = Path(path)
        self.config = config or WriterConfig()
        self.origin = origin
        self._backend = backend
        try:
            self._sink = FileSink(self.path)
        except FileExistsError as error:
            raise SessionWriteError(
                f"{self.path} already exists; a session file is never overwritten"
            ) from error
        except OSError as error:
            raise SessionWriteError(
                f"cannot create {self.path} ({error.strerror}); check the store folder"
            ) from error
        self._closed = False
        self.error: SessionWriteError | None = None
        self.samples = 0
        self.max_gap = 0.0
        self.first_time: float | None = None
        self.last_time: float | None = None
        self._view = FoxgloveView(backend, self.config)
        self._live = live
        self._engine: Any = None
        self._open_bytes = 0
        """Uncompressed message bytes in the open chunk: the writer closes chunks itself, at
        known record boundaries (see ``chunk_size``)."""
        try:
            self._guard(self._start, session_id, trial)
        except SessionWriteError:  # nothing recorded yet: leave no half-made file behind
            self._discard_file()
            raise
        self._chunks = 0
        self._reserved_at = 0
        self.disk_full: DiskFullError | None = None
        try:
            self._sink.reserve(_END_RESERVE)
        except OSError as error:  # no room even to start: leave no file behind
            self._discard_file()
            raise DiskFullError(
                f"{self._full(error)}: there is no room to start a recording (it needs "
                f"{_END_RESERVE // 1024} KiB free); free some space or record into another "
                "--store"
            ) from error
        self.journal: StateJournal | None = None
        """The state journal, with ``journal=True``; the recorder's capture thread appends to
        it."""
        if journal:
            journal_capacity = max(1, math.ceil(self.config.journal_span * backend.control_rate_hz))
            try:
                self.journal = StateJournal(
                    journal_path(self.path), len(backend.arms), journal_capacity
                )
            except OSError as error:
                if error.errno in _DISK_FULL_ERRNOS:
                    self._discard_file()
                    raise DiskFullError(
                        f"{self._full(error)}: there is no room for the recording's state "
                        f"journal ({journal_capacity} control cycles); free some space or "
                        "record into another --store"
                    ) from error
                _log.warning(
                    "%s: no state journal (%s); recording with chunks closed every %.0f ms "
                    "instead, which a kill can lose",
                    self.path.name,
                    error,
                    1e3 * self.config.unjournaled_chunk_interval,
                )
        self._syncer = Syncer(self._sink.fd, self.config.fsync_interval)

    @property
    def wake_interval(self) -> float:
        """How often the recorder's writer thread writes what is queued and closes a chunk: the
        chunk interval with a state journal, the unjournaled one without."""
        config = self.config
        if self.journal is not None:
            return config.chunk_interval
        return config.unjournaled_chunk_interval

    def _discard_file(self) -> None:
        if self._engine is not None:
            self._engine.abandon()
        if self._live is not None:
            self._live.close()
        os.close(self._sink.fd)
        self.path.unlink(missing_ok=True)

    # -- setup -------------------------------------------------------------------------------

    def _start(self, session_id: str, trial: TrialInfo) -> None:
        config = self.config
        # The engine never closes a chunk by itself (it would write it, and the sink could not
        # tell where the chunk ends); the writer does, at config.chunk_size.
        self._engine = open_engine(config.engine, self._sink, sc.TOPICS.values())
        self._loggers: dict[str, Logger] = dict(self._engine.loggers)
        self._live_loggers: Mapping[str, Logger] = self._live.loggers if self._live else {}
        self._encode_state = (
            wire.encode_robot_state if config.engine is Engine.FOXGLOVE else messages.robot_state
        )
        self._engine.metadata(META_SESSION, session_metadata(session_id, self.origin))
        self._engine.metadata(META_TRIAL, trial.to_metadata())
        backend = backend_metadata(self._backend)
        self._engine.metadata(META_BACKEND, backend)
        for warning in backend_warnings(backend):
            _log.warning("%s", warning)
        self._engine.flush()
        self._sink.mark_good()
        os.fsync(self._sink.fd)

    def _guard(self, func: Any, *args: Any) -> None:
        """Run a write; turn an OSError into a :class:`SessionWriteError` and stop writing."""
        if self.error is not None:
            raise self.error
        if self._closed:
            raise SessionWriteError(f"{self.path.name} is already closed")
        try:
            func(*args)
        except OSError as error:
            at = f"t = {self.last_time:.3f} s" if self.last_time is not None else "the start"
            if error.errno in _DISK_FULL_ERRNOS:
                self.error = DiskFullError(
                    f"{self._full(error)}; recording stopped at {at} and {self.path.name} "
                    "keeps everything up to its last complete chunk. Free some space (or "
                    "record into another --store) and record again."
                )
            else:
                self.error = SessionWriteError(
                    f"writing {self.path} failed at {at}: {error}; the file keeps everything "
                    "up to its last complete chunk. Check the disk, then record again."
                )
            raise self.error from error

    def _full(self, error: OSError) -> str:
        if error.errno == errno.EFBIG:
            return f"{self.path.name} reached the file-size limit ({error.strerror})"
        if error.errno == errno.EDQUOT:
            return f"the disk quota of {self.path.parent} is used up ({error.strerror})"
        return f"the disk holding {self.path.parent} is full ({error.strerror})"

    def _put(self, topic: str, log_time: int, data: bytes) -> None:
        self._loggers[topic](data, log_time, None)
        self._open_bytes += len(data)
        live = self._live
        if live is not None:
            live.loggers[topic](data, log_time, None)
            if topic in LATCHED_TOPICS:
                live.latch(topic, data, log_time)

    # -- messages ----------------------------------------------------------------------------

    def write_state(self, state: RobotState) -> None:
        """One control cycle of both arms (and, decimated, its Foxglove view)."""
        self._guard(self._write_states, (state,), None)

    def write_states(
        self, states: Sequence[RobotState], *, encoded: Sequence[bytes] | None = None
    ) -> None:
        """Consecutive control cycles, in order (the recorder's hot path). ``encoded``: the same
        states already serialized (the recorder's, from journal rows all at once:
        :func:`wire.encode_state_rows`)."""
        self._guard(self._write_states, states, encoded)

    def serialize_rows(self, start: int, n: int) -> list[bytes] | None:
        """The ``/robot/state`` messages of journal rows ``start`` to ``start + n``, serialized
        at once (:func:`wire.encode_state_rows`), for :meth:`write_states`; None with the
        reference engine, which serializes each state with protobuf's classes as the writer
        before did. No view of the mapping outlives the call (the journal is unmapped at
        close)."""
        journal = self.journal
        if journal is None or self.config.engine is not Engine.FOXGLOVE:
            return None
        return [
            data
            for block in journal.rows(start, start + n)
            for data in wire.encode_state_rows(block)
        ]

    def _write_states(self, states: Sequence[RobotState], encoded: Sequence[bytes] | None) -> None:
        n = len(states)
        if not n:
            return
        if encoded is None:
            encode = self._encode_state
            encoded = [encode(state) for state in states]
        elif len(encoded) != n:
            raise ValueError(f"{len(encoded)} messages for {n} states")
        times = [state.time for state in states]
        unix_ns, origin_s = self.origin.unix_ns, self.origin.backend_time
        offsets = np.round((np.array(times) - origin_s) * 1e9)  # ClockOrigin.log_time
        if not np.isfinite(offsets).all():
            bad = states[int(np.flatnonzero(~np.isfinite(offsets))[0])]
            raise SessionError(
                f"cycle {bad.seq} has the time {bad.time}: the robot's clock gave no time to "
                "log it at; the file keeps every cycle before it"
            )
        log_times = (offsets.astype(np.int64) + unix_ns).tolist()
        if self.last_time is None:
            self.first_time = self.last_time = times[0]
        steps = np.diff(np.array([self.last_time, *times]))
        known = steps[~np.isnan(steps)]
        if known.size:
            self.max_gap = max(self.max_gap, float(known.max()))
        ordered = known.size == n and bool((steps[1:] >= 0).all())  # bisect finds due points
        ends = list(accumulate(map(len, encoded), initial=0))  # message bytes before state i
        log = self._loggers[sc.ROBOT_STATE]
        live = self._live_loggers.get(sc.ROBOT_STATE)
        view = self._view
        chunk_size = self.config.chunk_size
        start = 0
        while start < n:
            # up to and including the next state the Foxglove view is due at, or that fills
            # the chunk
            due = view.next_due
            room = chunk_size - self._open_bytes + ends[start]
            if ordered:
                last = min(bisect_left(times, due, start), bisect_left(ends, room) - 1, n - 1)
            else:
                last = start
                while last < n - 1 and not times[last] >= due and ends[last + 1] < room:
                    last += 1
            last = max(last, start)
            stop = last + 1
            part, part_times = encoded[start:stop], log_times[start:stop]
            deque(map(log, part, part_times, repeat(None)), maxlen=0)  # one call per state
            if live is not None:
                deque(map(live, part, part_times, repeat(None)), maxlen=0)
            self.samples += stop - start
            self.last_time = times[last]
            self._open_bytes += ends[stop] - ends[start]
            if times[last] >= due:
                for topic, view_data in view.messages(states[last], log_times[last]):
                    self._put(topic, log_times[last], view_data)
            if self._open_bytes >= chunk_size:
                self.flush()
            start = stop
        if self._sink.failure is not None:  # a write inside a log call (which reports nothing)
            raise self._sink.failure

    def write_event(
        self, time_s: float, kind: EventKind, message: str = "", **fields: object
    ) -> None:
        """An event on ``/events`` (extra ``fields`` are stored as text key/value pairs)."""
        data = messages.event(time_s, kind, message, fields)
        self._guard(self._put, "/events", self.origin.log_time(time_s), data)

    def write_keypoints(self, keypoints: KeypointSet, time_s: float) -> None:
        """The keypoints, ψ and dressing frame (channel, metadata record and 3-D scene)."""

        def write() -> None:
            log_time = self.origin.log_time(time_s)
            self._put("/keypoints", log_time, messages.keypoint_set(keypoints, time_s))
            self._put("/scene/arm", log_time, _pack(fg.arm_scene(log_time, keypoints)))
            self._engine.metadata(META_KEYPOINTS, keypoints.to_metadata())
            self._sink.mark_good()
            self._view.set_keypoints(keypoints)

        self._guard(write)

    def write_garment(self, garment: GarmentState) -> None:
        """The twin's garment state (channel and armscye ring in the 3-D scene)."""

        def write() -> None:
            log_time = self.origin.log_time(garment.time)
            self._put("/garment", log_time, messages.garment_state(garment))
            if len(garment.armscye) >= 2:
                scene = fg.garment_scene(log_time, garment.armscye)
                self._put("/scene/garment", log_time, _pack(scene))

        self._guard(write)

    def write_path(self, time_s: float, path: TimedPath, source: str) -> None:
        """The path a replay executes (``/path/generated`` and a line per arm in the scene)."""

        def write() -> None:
            log_time = self.origin.log_time(time_s)
            self._put("/path/generated", log_time, messages.generated_path(time_s, path, source))
            lines = [(arm, path.positions_of(arm)) for arm in path.arms]
            self._put("/scene/paths", log_time, _pack(fg.generated_path_scene(log_time, lines)))

        self._guard(write)

    def write_status(self, time_s: float, counters: Mapping[str, float]) -> None:
        """Recording counters on ``/capture/status`` (fields of ``CaptureStatus``)."""
        data = messages.capture_status(time_s, counters)
        self._guard(self._put, "/capture/status", self.origin.log_time(time_s), data)

    # -- chunks, durability, end -------------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk: everything written so far is then recoverable after a kill.
        The recorder calls it every ``chunk_interval``.

        Raises :class:`DiskFullError` when the room kept for the file's end can no longer be
        reserved: stop writing then and :meth:`close` — the file still closes normally.
        """
        self._guard(self._engine.flush)
        self._sink.mark_good()
        self._open_bytes = 0
        self._chunks += 1
        if self._live is not None:
            self._live.flush()
        if self._syncer.error is not None:  # e.g. ENOSPC reported at writeback
            self._guard(_raise, self._syncer.error)
        if self._sink.offset - self._reserved_at >= _RESERVE_STEP:
            self._reserve_end()

    def _reserve_end(self) -> None:
        """Keep room for the end record and the summary (it grows with the chunk count)."""
        self._reserved_at = self._sink.offset
        try:
            self._sink.reserve(_END_RESERVE + _SUMMARY_PER_CHUNK * self._chunks)
        except OSError as error:
            at = f"t = {self.last_time:.3f} s" if self.last_time is not None else "the start"
            self.disk_full = DiskFullError(
                f"{self._full(error)}; recording stopped at {at} and {self.path.name} was "
                "closed normally with everything recorded until then. Free some space (or "
                "record into another --store) and record again."
            )
            raise self.disk_full from error

    def close(self, stats: RecordingStats) -> None:
        """Write the end record and the summary, fsync and close. Safe to call twice.

        After a write error the file is cut back to its last complete record and closed with
        an end record and a footer (without summary) when there is room for them.
        """
        if self._closed:
            return
        self._syncer.stop()
        try:
            if self.error is None:
                self._guard(self._engine.flush)  # the last chunk first: kept if the end fails
                self._sink.mark_good()
                try:
                    self._guard(self._engine.metadata, META_RECORDING, stats.to_metadata())
                    self._guard(self._engine.finish)
                    self._sink.release_reserve()
                    os.fsync(self._sink.fd)
                except SessionWriteError:
                    self._engine.abandon()
                    raise
            else:
                self._engine.abandon()
                self._finish_after_error(stats)
        except SessionWriteError:
            self._engine.abandon()
            self._finish_after_error(stats)
        finally:
            self._closed = True
            if self._live is not None:
                self._live.close()
            os.close(self._sink.fd)
            if self.journal is not None:  # the file now holds all it will ever hold
                self.journal.close(delete=True)
            fsync_dir(self.path.parent)

    def _finish_after_error(self, stats: RecordingStats) -> None:
        error = self.error
        ended = EndReason.DISK_FULL if isinstance(error, DiskFullError) else EndReason.WRITE_ERROR
        if stats.ended in (EndReason.DISK_FULL, EndReason.WRITE_ERROR, EndReason.BACKEND_ERROR):
            ended = stats.ended
        end = replace(stats, ended=ended, message=str(error) if error else stats.message)
        try:
            self._sink.end_after_error(META_RECORDING, end.to_metadata())
        except OSError as tail_error:
            _log.error(
                "%s: no room for the end record (%s); the file ends after its last complete "
                "chunk — `dresscapture sessions recover` rebuilds it",
                self.path.name,
                tail_error,
            )
