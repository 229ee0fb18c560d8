"""The state journal: a recording's newest robot states, in a file mapped into memory.

A session file is written in chunks, and what is in the open chunk is lost if the process is
killed. Closing a chunk every few tens of milliseconds bounds that loss, but waking a writer
thread that often costs more than writing the samples does. The journal keeps the bound
instead: the capture thread copies every control cycle's arrays into a ring of fixed-size rows
in ``<session>.mcap.journal``, a file mapped with ``MAP_SHARED``. What is stored in such a
mapping is in the kernel's page cache the moment it is stored, so a killed process (SIGKILL, a
crash) loses only the cycles it had not yet drained from the robot; the writer can then close
chunks rarely and serialize each batch at once (:func:`wire.encode_state_rows`).
:func:`dresscapture.session.recover.recover_session` adds the journal's rows that came after
the file's last complete chunk. A power loss is bounded by the session file's fsync interval, as
before: the journal is not fsynced.

Layout (little-endian)::

    header, 64 bytes: magic b"DCJRNL\\0\\0", version u32, arms u32, capacity u64,
                      count u64 (rows appended so far), 32 bytes zero
    rows, capacity x width float64 words (:func:`wire.row_layout`): seq (int64), time
                      (float64), then the state's ``/robot/state`` message body with its tags
                      in place, each arm's q, dq, tau, ee_pose (row-major) and gripper_width
                      copied in between them

Since a row is the message but for its head and the pose's order, the writer serializes a batch
of rows by slicing a copy of them (:func:`wire.encode_state_rows`). Version 1 journals (rows of
seq, time and per arm the 38 values, nothing between them) still read.

Row ``n`` (counting from 0) is in slot ``n % capacity``. A row is written before ``count``
says it exists, so a kill in the middle of a row leaves it uncounted. The writer says which rows
are in closed chunks (:attr:`StateJournal.durable`); a row is overwritten only after that, and a
full ring refuses the cycle (the recorder counts it dropped) instead.

The file is allocated in full when it is created, so a full disk shows up then and never as a
fault while writing into the mapping. The writer deletes it when it closes the session file.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import mmap
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dresscapture.errors import SessionError
from dresscapture.robots.base import ArmState, RobotState
from dresscapture.session.wire import row_layout, row_width, state_from_row, state_row, store_states

__all__ = [
    "Appended",
    "JournalRows",
    "StateJournal",
    "journal_path",
    "read_journal",
    "row_width",
    "state_from_row",
]

MAGIC = b"DCJRNL\0\0"
VERSION = 2
HEADER_BYTES = 64
_HEADER = struct.Struct("<8sIIQQ")
_COUNT_AT = 24
_COUNT = struct.Struct("<Q").pack_into
_FLOAT64 = np.dtype("<f8")
#: Version 1 rows: seq and time, then per arm q, dq, tau (7 each), ee_pose (16), gripper_width.
_V1_HEAD, _V1_ARM = 2, 38
_NO_FALLOCATE = (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)  # a file system without it
_POPULATE = getattr(mmap, "MAP_POPULATE", 0)


def journal_path(session_path: Path) -> Path:
    """Where the journal of the session file ``session_path`` is: ``<name>.mcap.journal``."""
    return session_path.with_name(session_path.name + ".journal")


class Appended(enum.Enum):
    """What :meth:`StateJournal.append` did with a state."""

    STORED = "stored"
    FULL = "full"
    """Every slot holds a row the writer has not closed into a chunk yet."""
    MISFIT = "misfit"
    """The state does not fit the row layout (another arm count, arrays of another shape or
    dtype, not contiguous): it has to be written by the writer as it is."""


class StateJournal:
    """The journal of one recording: appended to by one thread, read by another."""

    def __init__(self, path: Path, n_arms: int, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.path = path
        self.n_arms = n_arms
        self.capacity = capacity
        self._layout = layout = row_layout(n_arms)  # ValueError for more than 8 arms
        self.width = layout.width
        self._row_bytes = 8 * self.width
        size = HEADER_BYTES + capacity * self._row_bytes
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        try:
            try:  # allocate every block now: a full disk must not show up inside the mapping
                os.posix_fallocate(fd, 0, size)
            except OSError as error:
                if error.errno not in _NO_FALLOCATE:
                    raise
                os.ftruncate(fd, size)
            self._map = mmap.mmap(  # populated: no page faults while recording
                fd, size, mmap.MAP_SHARED | _POPULATE, mmap.PROT_READ | mmap.PROT_WRITE
            )
        except BaseException:
            os.close(fd)
            path.unlink(missing_ok=True)
            raise
        os.close(fd)  # the mapping keeps the file
        _HEADER.pack_into(self._map, 0, MAGIC, VERSION, n_arms, capacity, 0)
        self._rows = np.frombuffer(self._map, dtype=_FLOAT64, offset=HEADER_BYTES).reshape(
            capacity, self.width
        )
        self._rows.view(np.uint8)[:] = np.frombuffer(layout.template, dtype=np.uint8)
        self.count = 0
        """Rows appended (by the capture thread)."""
        self.durable = 0
        """Rows that are in closed chunks of the session file (set by the writer thread)."""

    # -- the capture thread --------------------------------------------------------------------

    def append(self, state: RobotState) -> Appended:
        """Copy one control cycle into the ring."""
        if self.count - self.durable >= self.capacity:
            return Appended.FULL
        return Appended.STORED if self.append_run([state]) else Appended.MISFIT

    def append_run(self, states: list[RobotState]) -> int:
        """Copy control cycles into the ring in order, up to the first one :meth:`append` would
        not store; returns how many were stored."""
        count, capacity, size = self.count, self.capacity, self._row_bytes
        room = min(len(states), capacity - (count - self.durable))
        bases = [HEADER_BYTES + (count + i) % capacity * size for i in range(room)]
        stored = store_states(self._map, states, bases, self._layout)
        if stored:
            self.count = count + stored
            _COUNT(self._map, _COUNT_AT, count + stored)
        return stored

    # -- the writer thread ---------------------------------------------------------------------

    def rows(self, start: int, stop: int) -> list[np.ndarray]:
        """Rows ``start`` (inclusive) to ``stop`` as views of the ring: one array, or two where
        the range wraps around."""
        if stop <= start:
            return []
        first, last = start % self.capacity, stop % self.capacity
        if stop - start <= self.capacity - first:
            return [self._rows[first : first + stop - start]]
        return [self._rows[first:], self._rows[:last]]

    def close(self, *, delete: bool) -> None:
        """Unmap the journal; ``delete`` removes the file (the session file holds every row)."""
        self._rows = np.empty((0, self.width))
        with contextlib.suppress(BufferError):  # a view of the rows is still alive: the
            self._map.close()  # mapping goes with the last view
        if delete:
            self.path.unlink(missing_ok=True)


@dataclass(frozen=True)
class JournalRows:
    """The rows a journal file holds, oldest first (:func:`read_journal`)."""

    n_arms: int
    rows: np.ndarray
    """(n, width) float64; column 0 holds each row's seq as int64 bits."""

    @property
    def seq(self) -> np.ndarray:
        return self.rows[:, 0].view(np.int64)


def read_journal(path: Path) -> JournalRows:
    """The counted rows of a journal file, oldest first.

    Raises :class:`SessionError` for a file that is not a journal or is cut short.
    """
    try:
        data = path.read_bytes()
    except OSError as error:
        raise SessionError(f"cannot read the journal {path}: {error}") from error
    if len(data) < HEADER_BYTES or data[:8] != MAGIC:
        raise SessionError(f"{path} is not a dresscapture state journal")
    _, version, n_arms, capacity, count = _HEADER.unpack_from(data, 0)
    if version not in (1, VERSION):
        raise SessionError(f"{path} is a journal of version {version}; this reads 1 and {VERSION}")
    try:
        width = row_width(n_arms) if version == VERSION else _V1_HEAD + _V1_ARM * n_arms
    except ValueError as error:
        raise SessionError(f"{path} is not a readable journal: {error}") from error
    if capacity < 1 or len(data) < HEADER_BYTES + capacity * width * 8:
        raise SessionError(f"{path} is cut short: its header promises {capacity} rows")
    ring = np.frombuffer(data, dtype=_FLOAT64, offset=HEADER_BYTES, count=capacity * width)
    ring = ring.reshape(capacity, width)
    held = min(count, capacity)
    order = (np.arange(count - held, count) % capacity) if held else np.zeros(0, dtype=int)
    rows = ring[order].copy()
    if version == 1:
        rows = np.array([state_row(_v1_state(row)) for row in rows]).reshape(-1, row_width(n_arms))
    return JournalRows(n_arms=n_arms, rows=rows)


def _v1_state(row: np.ndarray) -> RobotState:
    """The state a version 1 row holds."""
    arms = []
    for k in range((row.shape[0] - _V1_HEAD) // _V1_ARM):
        b = _V1_HEAD + _V1_ARM * k
        arms.append(
            ArmState(
                q=row[b : b + 7].copy(),
                dq=row[b + 7 : b + 14].copy(),
                tau=row[b + 14 : b + 21].copy(),
                ee_pose=row[b + 21 : b + 37].reshape(4, 4).copy(),
                gripper_width=float(row[b + 37]),
            )
        )
    seq = int(row[:1].view(np.int64)[0])
    return RobotState(seq=seq, time=float(row[1]), arms=tuple(arms))
