"""Which program on this workstation holds an arm: a lock file per robot host.

A robot serves one libfranka client at a time: a second connect to an arm another program holds
is left unanswered until that program lets go (franky-sim), or refused (FCI in use), so
``dresscapture robot recover`` started beside the app would wait for the connect timeout and then
guess at why. Every dresscapture connection to an arm holds an exclusive ``flock`` on the host's
lock file, with the holder's process id and command line written into it, so the next one is
refused at once with who holds the arm and what to do. The kernel lets go of the lock when the
holder exits, however it ends (even killed), so a stale file never blocks.

The files are in ``$DRESSCAPTURE_LOCK_DIR``, else ``$XDG_RUNTIME_DIR/dresscapture``, else the
system's temporary directory (``dresscapture-<uid>``): per user, as the arms' network is.
Programs other than dresscapture do not take the lock; their hold still ends in the connect
timeout (:data:`~dresscapture.robots.franka.arm.CONNECT_TIMEOUT`).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

from dresscapture.errors import BackendError


class ArmInUse(BackendError):
    """Another dresscapture process holds the arm."""


def lock_dir() -> Path:
    """Where the lock files are (see the module's description)."""
    chosen = os.environ.get("DRESSCAPTURE_LOCK_DIR")
    if chosen:
        return Path(chosen)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return Path(runtime) / "dresscapture"
    return Path(tempfile.gettempdir()) / f"dresscapture-{os.getuid()}"


class HostLock:
    """The lock on one robot host, held from :meth:`acquire` to :meth:`release`."""

    def __init__(self, host: str) -> None:
        self.host = host
        self.path = lock_dir() / f"arm-{re.sub(r'[^A-Za-z0-9._-]', '_', host)}.lock"
        self._fd: int | None = None

    def acquire(self, label: str) -> None:
        """Take the lock for arm ``label``, or raise :class:`ArmInUse` naming its holder."""
        if self._fd is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise BackendError(
                f"cannot write the lock file {self.path} for {label}: {error.strerror}; set "
                "DRESSCAPTURE_LOCK_DIR to a writable directory"
            ) from error
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe(fd)
            os.close(fd)
            raise ArmInUse(
                f"{label} is held by another dresscapture program on this computer ({holder}); "
                "recover the arms in that program (the app: Recover arms), or close it, then "
                "retry"
            ) from None
        os.ftruncate(fd, 0)
        os.write(
            fd,
            json.dumps(
                {"pid": os.getpid(), "command": " ".join(sys.argv), "since": time.time()}
            ).encode(),
        )
        self._fd = fd

    def release(self) -> None:
        """Let go of the lock (closing the file ends the ``flock``). Safe to call twice."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)
            self._fd = None


def _describe(fd: int) -> str:
    """The holder written into a lock file: its process id, command line and since when."""
    try:
        holder = json.loads(os.pread(fd, 65536, 0) or b"{}")
        since = time.strftime("%H:%M:%S", time.localtime(float(holder["since"])))
        return f"process {int(holder['pid'])}, `{holder['command']}`, since {since}"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not written its name yet"
