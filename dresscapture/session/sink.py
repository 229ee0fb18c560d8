"""The file under a session writer: whole-record writes, truncation, a lock, space reserved
for the file's end, periodic fsync."""

from __future__ import annotations

import ctypes
import errno
import fcntl
import logging
import os
import resource
import threading
from collections.abc import Callable
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer, Metadata
from mcap.writer import MCAP0_MAGIC

_log = logging.getLogger(__name__)

_FALLOC_FL_KEEP_SIZE = 1
_UNSUPPORTED = (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL, errno.ENODEV)


def _load_fallocate() -> Callable[[int, int, int, int], int] | None:
    """``fallocate(2)`` from the C library (``os`` has no KEEP_SIZE flag), or None."""
    try:
        function = ctypes.CDLL(None, use_errno=True).fallocate
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong]
    function.restype = ctypes.c_int
    loaded: Callable[[int, int, int, int], int] = function
    return loaded


_fallocate = _load_fallocate()


class FileSink:
    """The file under the MCAP writer: an append-only byte sink that knows where the last
    complete record ends.

    The writer calls :meth:`mark_good` after each chunk or record it closed, so ``good`` is a
    record boundary; a failed write is undone by truncating back to it. The first failed write
    poisons the sink: every later write raises the same error, so a writer that still tries to
    finish the file after a failure (foxglove-sdk's closes itself when dropped) cannot append
    anything that the recovery code did not put there.

    Writes are collected and go to the file in one ``os.write`` at :meth:`flush`, which the MCAP
    writer calls at the end of every chunk it closes (and the engines after every other record):
    a chunk, its message indexes and the writer's other records of one flush cost one system
    call, not one each. Nothing is written between chunk closes, so what a kill loses is still
    the open chunk.
    """

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self.offset = 0
        """Bytes handed to the sink (those of :meth:`flush` included: the file's end once
        flushed)."""
        self.good = 0
        self._pending: list[bytes] = []
        self.failure: OSError | None = None
        """The write error that stopped the sink, if any."""
        self._can_reserve = _fallocate is not None
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        self._size_limit = None if soft == resource.RLIM_INFINITY else soft
        try:  # held while recording: readers tell "being recorded" from "killed"
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            _log.warning("could not lock %s; listing may not tell it is being recorded", path)

    def write(self, data: bytes | bytearray | memoryview) -> int:
        if self.failure is not None:
            raise self.failure
        self._pending.append(data if type(data) is bytes else bytes(data))
        self.offset += len(data)
        return len(data)

    def flush(self) -> None:
        """Write what was collected since the last flush to the file; raises the ``OSError``
        that stops the sink (a full disk ...)."""
        if not self._pending:
            return
        if self.failure is not None:
            raise self.failure
        pending = self._pending
        self._pending = []
        view = memoryview(pending[0] if len(pending) == 1 else b"".join(pending))
        try:
            while view:
                view = view[os.write(self.fd, view) :]
        except OSError as error:
            self.failure = error
            raise

    def refuse_writes(self) -> None:
        """Fail every later write (the writer is being dropped after a failure)."""
        if self.failure is None:
            self.failure = OSError(errno.EBADF, "the session writer was stopped after a failure")

    def mark_good(self) -> None:
        """Everything written so far ends at a record boundary (and is flushed to the file)."""
        self.flush()
        self.good = self.offset

    def tell(self) -> int:
        return self.offset

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        """Where the writer is (it only appends: any other position is refused)."""
        target = offset if whence == os.SEEK_SET else self.offset + offset  # CUR, END: the end
        if target != self.offset:
            raise OSError(errno.ESPIPE, f"a session file is only appended to (seek to {target})")
        return self.offset

    def truncate(self, offset: int) -> None:
        self._pending = []
        os.ftruncate(self.fd, offset)
        os.lseek(self.fd, offset, os.SEEK_SET)
        self.offset = self.good = offset

    def reserve(self, nbytes: int) -> None:
        """Have ``nbytes`` allocated beyond the end of the file (the size does not change).

        The writer keeps room for its end record and summary this way: a full disk (or a
        process file-size limit, ``RLIMIT_FSIZE``) shows up here, while the file can still be
        closed normally. Raises ``OSError`` (ENOSPC, EFBIG, ...); file systems without
        ``fallocate`` only get the size-limit check.
        """
        if self._size_limit is not None and self.offset + nbytes > self._size_limit:
            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))
        if not self._can_reserve or _fallocate is None:
            return
        if _fallocate(self.fd, _FALLOC_FL_KEEP_SIZE, self.offset, nbytes) != 0:
            code = ctypes.get_errno()
            if code in _UNSUPPORTED:
                self._can_reserve = False
                return
            raise OSError(code, os.strerror(code))

    def release_reserve(self) -> None:
        """Give back the space reserved beyond the end (a same-size truncate frees it)."""
        os.ftruncate(self.fd, self.offset)

    def end_after_error(self, name: str, metadata: dict[str, str]) -> None:
        """Cut a failed write off and end the file: a metadata record, data end, footer.

        The result is a valid MCAP file without summary section. Raises ``OSError`` when even
        that does not fit; the file then ends after its last complete record.
        """
        good = self.good
        self.truncate(good)
        self.failure = None  # the tail below is written by this method alone
        builder = RecordBuilder()
        Metadata(name=name, metadata=metadata).write(builder)
        DataEnd(data_section_crc=0).write(builder)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
        try:
            self.write(builder.end() + MCAP0_MAGIC)
            self.flush()
            os.fsync(self.fd)
        except OSError:
            self.truncate(good)
            raise
        finally:  # the file is ended: nothing may follow
            self.failure = OSError(errno.EBADF, "the session file was ended after a write error")


class Syncer:
    """fsyncs a file every ``interval`` seconds on its own thread.

    fsync can block for hundreds of milliseconds on a busy disk; done by the writer thread it
    would hold up chunk closes, and a kill meanwhile would lose all of that time.
    """

    def __init__(self, fd: int, interval: float) -> None:
        self.error: OSError | None = None
        self._fd = fd
        self._interval = interval
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dresscapture-fsync", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stopped.wait(self._interval):
            try:
                os.fsync(self._fd)
            except OSError as error:
                self.error = error
                return

    def stop(self) -> None:
        self._stopped.set()
        self._thread.join()


def fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
