"""Record a replay into the session store: the path, every executed state, how it ended.

The replay loop drains the backend itself (it watches every state), so its states reach the
session through :class:`ReplayRecording` — pass :meth:`ReplayRecording.write_states` as
``Replay(on_states=...)`` — rather than through a :class:`~dresscapture.capture.Recorder`.
The file is a normal session (``kind = "replay"``): a replay that ends with a robot error or a
lost arm is closed cleanly, its end record saying so. As in a recording, every state also goes
to the session's state journal and a chunk is closed every ``chunk_interval`` of the backend's
clock, so a killed process loses only the states the replay had not drained yet (``sessions
recover``).

Example::

    with ReplayRecording(store, backend, trial) as recording:
        recording.start(plan.path)
        result = Replay(backend, plan, on_states=recording.write_states).run()
        recording.finish(result.reason, result.message)

or, the same in one call, :func:`run_recorded`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Self

from dresscapture.errors import SessionError
from dresscapture.replay.runner import Replay, ReplayResult
from dresscapture.replay.watch import EndReason
from dresscapture.robots.base import Backend, RobotState, TimedPath
from dresscapture.session.keypoints import KeypointSet
from dresscapture.session.metadata import ClockOrigin
from dresscapture.session.records import EndReason as SessionEnd
from dresscapture.session.records import EventKind, RecordingStats, TrialInfo
from dresscapture.session.store import SessionStore
from dresscapture.session.writer import SessionWriter

#: How each way a replay ends is recorded in the session.
_SESSION_END = {
    EndReason.COMPLETED: SessionEnd.COMPLETED,
    EndReason.STOPPED: SessionEnd.STOPPED,
    EndReason.GUARD: SessionEnd.STOPPED,
    EndReason.WORKSPACE: SessionEnd.STOPPED,
    EndReason.SPEED: SessionEnd.STOPPED,
    EndReason.TIMEOUT: SessionEnd.STOPPED,
    EndReason.ERROR: SessionEnd.BACKEND_ERROR,
}


class ReplayRecording:
    """One replay's session file; a context manager that always closes the file."""

    def __init__(self, store: SessionStore, backend: Backend, trial: TrialInfo) -> None:
        self.store = store
        self.backend = backend
        self.trial = replace(trial, kind="replay")
        self.session_id = store.new_session_id()
        self.path: Path = store.root / f"{self.session_id}.mcap"
        self._writer: SessionWriter | None = None
        self._samples = self._missing = 0
        self._first: float | None = None
        self._last_time: float | None = None
        self._last_seq: int | None = None
        self._max_gap = 0.0
        self._cpu = 0.0
        self._next_chunk = 0.0
        self._end: tuple[SessionEnd, str] = (SessionEnd.INTERRUPTED, "the replay did not finish")

    def start(
        self, path: TimedPath, keypoints: KeypointSet | None = None, source: str = "replay"
    ) -> None:
        """Create the file and record the path about to be executed (and the keypoints it was
        generated for, which give the session its ψ and dressing frame); ``source`` names what
        executes it on ``/path``."""
        self.store.create()
        now = self.backend.read_state().time
        self._writer = SessionWriter(
            self.path,
            session_id=self.session_id,
            trial=self.trial,
            backend=self.backend.info,
            origin=ClockOrigin(backend_time=now, unix_ns=time.time_ns()),
            journal=True,
        )
        self._next_chunk = now + self._writer.wake_interval  # on the backend's clock
        self._writer.write_event(now, EventKind.START, f"replay {self.session_id}")
        if keypoints is not None:
            self._writer.write_keypoints(keypoints, now)
            self._writer.write_event(now, EventKind.KEYPOINTS_SET, "the replay's posture")
        self._writer.write_path(now, path, source)
        self._writer.write_event(now, EventKind.PATH_STARTED, source)

    def write_states(self, states: Sequence[RobotState]) -> None:
        """Every executed state (the ``on_states`` of :class:`~dresscapture.replay.Replay`)."""
        writer = self._require()
        started = time.thread_time()
        journal = writer.journal
        if journal is not None:
            for state in states:
                journal.append(state)  # a full ring or an odd state: written all the same
        writer.write_states(states)
        if states and states[-1].time >= self._next_chunk:
            self._next_chunk = states[-1].time + writer.wake_interval
            writer.flush()
            if journal is not None:  # this thread appends too: every row is in the file now
                journal.durable = journal.count
        for state in states:
            if self._last_seq is not None and self._last_time is not None:
                self._missing += max(state.seq - self._last_seq - 1, 0)
                self._max_gap = max(self._max_gap, state.time - self._last_time)
            if self._first is None:
                self._first = state.time
            self._last_seq, self._last_time = state.seq, state.time
            self._samples += 1
        self._cpu += time.thread_time() - started

    def finish(self, reason: EndReason, message: str) -> None:
        """Note how the replay ended (the file is closed on leaving the ``with`` block)."""
        writer = self._require()
        end = _SESSION_END[reason]
        time_s = self._last_time if self._last_time is not None else 0.0
        if end is SessionEnd.BACKEND_ERROR:
            writer.write_event(time_s, EventKind.BACKEND_ERROR, message)
        writer.write_event(time_s, EventKind.STOP, f"{reason.value}: {message}")
        self._end = (end, f"{reason.value}: {message}")

    def close(self) -> None:
        """Close the file with its end record. Safe to call twice."""
        if self._writer is None:
            return
        ended, message = self._end
        duration = (
            self._last_time - self._first
            if self._first is not None and self._last_time is not None
            else 0.0
        )
        self._writer.close(
            RecordingStats(
                ended=ended,
                message=message,
                samples=self._samples,
                dropped_queue=0,
                missing_cycles=self._missing,
                max_gap=self._max_gap,
                duration=duration,
                writer_cpu=self._cpu,
            )
        )
        self._writer = None

    def _require(self) -> SessionWriter:
        if self._writer is None:
            raise SessionError("call start(path) before recording a replay's states")
        return self._writer

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def run_recorded(
    replay: Replay,
    store: SessionStore | None,
    trial: TrialInfo,
    *,
    keypoints: KeypointSet | None = None,
    timeout: float | None = None,
) -> tuple[ReplayResult, str | None]:
    """Execute ``replay``; with a ``store``, record it there as a replay session (with the
    ``keypoints`` the path was generated for).

    Returns the result and the new session's id (``None`` without a store). The file is closed
    whatever happens, its end record saying how the replay ended.
    """
    if store is None:
        return replay.run(timeout=timeout), None
    with ReplayRecording(store, replay.backend, trial) as recording:
        recording.start(replay.plan.path, keypoints)
        replay.on_states = recording.write_states
        result = replay.run(timeout=timeout)
        recording.finish(result.reason, result.message)
    return result, recording.session_id
