"""The bounded hand-off from the capture thread to the writer thread, with its accounting.

The capture thread :meth:`Handoff.offer_all` s the control cycles it drains: cycles missing from
the backend (gaps in ``seq``) are counted, the cycle is appended to the recording's state
journal (:mod:`dresscapture.session.journal`), where a killed process cannot lose it, and
queued for the writer; a full queue drops the cycle and counts it (a full journal does not: the
cycle is written, only not kill-safe until its chunk closes). Other records
(events, keypoints, garment states) go through :meth:`Handoff.put_op`, are never dropped, and
wake the writer. The writer thread runs :meth:`Handoff.run_writer`: it wakes once per chunk
interval, or at once for a record other than a state, writes everything queued (each run of
journaled states serialized from its journal rows at once) and closes the chunk. It wakes only
that often since waking a thread costs more than writing a sample; the journal, not the chunk
interval, bounds what a kill loses.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dresscapture.errors import DresscaptureError
from dresscapture.robots.base import RobotState
from dresscapture.session.journal import Appended, StateJournal
from dresscapture.session.records import EndReason, RecordingStats
from dresscapture.session.writer import SessionWriter

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Op:
    func: Callable[[SessionWriter], None]


@dataclass(frozen=True)
class _Unjournaled:
    """A state that is not in the journal (its ring was full, or its rows cannot hold the state:
    another arm count, arrays of another shape or dtype): written like the others."""

    state: RobotState


_STOP = object()


#: Most control cycles per chunk (a chunk interval at 1 kHz holds more, and so does a writer
#: catching up after falling behind), so chunks stay within what the disk-full reserve covers
#: (:data:`dresscapture.session.writer._END_RESERVE`: about 130 kB uncompressed each).
CATCH_UP_CHUNK = 200


class Handoff:
    """Queue and counters between one capture thread and one writer thread."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.samples = 0
        """Cycles offered (written or dropped)."""
        self.dropped_queue = 0
        self.missing_cycles = 0
        self.first_time: float | None = None
        self.writer_cpu = 0.0
        """CPU seconds the writer thread has used so far."""
        self.unjournaled = 0
        """Cycles queued without a journal row: written, but lost to a kill before their chunk
        closes."""
        self.journal_cpu = 0.0
        """CPU seconds the capture thread has spent in :meth:`offer_all` (the journal's
        appends and the queueing): the share of writing the file paid on that thread."""
        self._last_seq: int | None = None
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._journal: StateJournal | None = None
        self._journaled = 0
        """Journal rows the writer has written (the queue's states that are in the journal)."""
        self._wake = threading.Event()

    @property
    def file_cpu(self) -> float:
        """CPU seconds writing the file has taken: the writer thread's and the journal's."""
        return self.writer_cpu + self.journal_cpu

    def attach(self, journal: StateJournal | None) -> None:
        """Append every offered state to ``journal`` (before the capture thread starts)."""
        self._journal = journal

    # -- capture side ------------------------------------------------------------------------

    def offer_all(self, states: list[RobotState]) -> None:
        """Count each drained cycle (and the cycles missing before it; a repeat or a cycle
        without a time is left out with a warning), queue it, or drop and count it when the
        queue is full; the journal's rows of all of them in one run. Timed
        (:attr:`journal_cpu`)."""
        start = time.thread_time()
        room = self.capacity - self._queue.qsize()
        taken: list[RobotState] = []
        last_seq = self._last_seq
        for state in states:  # inline: this runs every control cycle
            if not math.isfinite(state.time):
                _log.warning("backend cycle %d has the time %s; ignored", state.seq, state.time)
                continue
            if last_seq is not None:
                step = state.seq - last_seq
                if step <= 0:
                    _log.warning("backend repeated cycle %d; ignored", state.seq)
                    continue
                self.missing_cycles += step - 1
            else:
                self.first_time = state.time
            last_seq = state.seq
            self.samples += 1
            if len(taken) < room:
                taken.append(state)
            else:
                self.dropped_queue += 1
        self._last_seq = last_seq
        journal = self._journal
        stored = journal.append_run(taken) if journal is not None else len(taken)
        put = self._queue.put
        for state in taken[:stored]:
            put(state)
        for state in taken[stored:]:  # a full ring or a state its rows cannot hold
            self._queue_one(state)
        self.journal_cpu += time.thread_time() - start

    def _queue_one(self, state: RobotState) -> None:
        """Append a counted cycle to the journal and queue it."""
        journal = self._journal
        if journal is None:
            self._queue.put(state)
            return
        appended = journal.append(state)
        if appended is Appended.STORED:
            self._queue.put(state)
            return
        if not self.unjournaled:  # once per recording: it says the kill bound no longer holds
            why = (
                "the writer is held up and the journal is full"
                if appended is Appended.FULL
                else "the state does not fit the journal's rows"
            )
            _log.warning(
                "cycle %d is not in the state journal (%s): it is written, but a kill before "
                "its chunk closes loses it",
                state.seq,
                why,
            )
        self.unjournaled += 1
        self._queue.put(_Unjournaled(state))

    def put_op(self, func: Callable[[SessionWriter], None]) -> None:
        """Queue a record write and wake the writer (it closes the record into a chunk at
        once); never dropped."""
        self._queue.put(_Op(func))
        self._wake.set()

    def close(self) -> None:
        """No more items: the writer finishes what is queued, then returns."""
        self._queue.put(_STOP)
        self._wake.set()

    def stats(self, writer: SessionWriter, ended: EndReason, message: str) -> RecordingStats:
        """The end record: what the writer wrote and what this hand-off counted."""
        first, last = writer.first_time, writer.last_time
        return RecordingStats(
            ended=ended,
            message=message,
            samples=writer.samples,
            dropped_queue=self.dropped_queue,
            missing_cycles=self.missing_cycles,
            max_gap=writer.max_gap,
            duration=(last - first) if first is not None and last is not None else 0.0,
            writer_cpu=self.file_cpu,
            journal_cpu=self.journal_cpu,
        )

    # -- writer side -------------------------------------------------------------------------

    def run_writer(self, writer: SessionWriter, interval: float) -> DresscaptureError | None:
        """Write until :meth:`close`, closing a chunk every ``interval`` s and after every
        record that is not a state; returns the error that stopped it (a full disk, ...), or
        None."""
        cpu_start = time.thread_time()
        try:
            running = True
            deadline = time.monotonic()
            while running:
                items = self._take_queued()
                running = _STOP not in items
                self._write_items(writer, items)
                self._close_chunk(writer)
                self.writer_cpu = time.thread_time() - cpu_start
                now = time.monotonic()
                deadline = deadline + interval if deadline + interval > now else now + interval
                if running:
                    self._wake.wait(deadline - now)  # a record other than a state wakes it
                    self._wake.clear()
        except DresscaptureError as error:
            return error
        finally:
            self.writer_cpu = time.thread_time() - cpu_start
        return None

    def _take_queued(self) -> list[Any]:
        """Everything queued now, up to and including a stop."""
        get = self._queue.get_nowait
        items: list[Any] = []
        try:
            while True:
                item = get()
                items.append(item)
                if item is _STOP:
                    break
        except queue.Empty:
            pass
        return items

    def _write_items(self, writer: SessionWriter, items: list[Any]) -> None:
        """Write queued items in order: each run of journaled states serialized from its rows
        at once, in chunks of at most :data:`CATCH_UP_CHUNK` states, and each journaled state's
        slot released once its chunk is closed."""
        i, n = 0, len(items)
        while i < n:
            item = items[i]
            kind = type(item)
            if kind is _Op:
                item.func(writer)
                i += 1
                continue
            if kind is not RobotState and kind is not _Unjournaled:  # the stop
                i += 1
                continue
            j = i  # the run of states of one kind from i
            while j < n and type(items[j]) is kind:
                j += 1
            journaled = kind is RobotState
            run = items[i:j] if journaled else [u.state for u in items[i:j]]
            encoded = writer.serialize_rows(self._journaled, len(run)) if journaled else None
            for k in range(0, len(run), CATCH_UP_CHUNK):  # keep chunks small
                part = run[k : k + CATCH_UP_CHUNK]
                writer.write_states(
                    part, encoded=None if encoded is None else encoded[k : k + CATCH_UP_CHUNK]
                )
                if journaled:
                    self._journaled += len(part)
                if k + CATCH_UP_CHUNK < len(run):
                    self._close_chunk(writer)
            i = j

    def _close_chunk(self, writer: SessionWriter) -> None:
        writer.flush()
        if self._journal is not None:  # the rows are in the file now: their slots may be reused
            self._journal.durable = self._journaled
