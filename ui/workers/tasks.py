"""Long work (training, replay, expert runs) off the GUI thread, reported back through signals.

A :class:`Task` runs ``work(report, cancel)`` in its own thread: ``report(fraction, message)``
moves the progress indicator, ``cancel`` is a :class:`threading.Event` the work polls. The result
arrives in :attr:`Task.done`, an error in :attr:`Task.failed` with a message meant for the
operator, a cancellation in :attr:`Task.cancelled`. Signals emitted from the worker thread are
queued to the GUI thread, so slots never run concurrently with the GUI.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from PySide6 import QtCore

from dresscapture.errors import DresscaptureError

_log = logging.getLogger(__name__)

Report = Callable[[float, str], None]
Work = Callable[[Report, threading.Event], Any]


def describe_error(error: BaseException) -> str:
    """The message an operator sees for ``error``.

    The project's own errors already say what to do; anything else is a bug or an environment
    problem, shown with its type so it can be reported.
    """
    if isinstance(error, DresscaptureError):
        return str(error)
    return f"Unexpected {type(error).__name__}: {error} (details are in the log)"


class Task(QtCore.QObject):
    """One run of ``work`` in a background thread."""

    progress = QtCore.Signal(float, str)
    done = QtCore.Signal(object)
    failed = QtCore.Signal(str)
    cancelled = QtCore.Signal()
    ended = QtCore.Signal()  # after any of done / failed / cancelled

    def __init__(self, name: str, work: Work, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.name = name
        self._work = work
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self.result: Any = None
        """The work's return value once it finished (also sent with :attr:`done`)."""

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError(f"task {self.name!r} was already started")
        self._thread = threading.Thread(target=self._run, name=f"task-{self.name}", daemon=True)
        self._thread.start()

    def cancel(self) -> None:
        """Ask the work to stop at its next check."""
        self._cancel.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the thread ended; True if it did (for shutdown and tests)."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _report(self, fraction: float, message: str) -> None:
        self.progress.emit(float(fraction), message)

    def _run(self) -> None:
        try:
            result = self._work(self._report, self._cancel)
        except Exception as error:
            if self._cancel.is_set():
                _log.info("task %s cancelled (%s)", self.name, error)
                self.cancelled.emit()
            else:
                if not isinstance(error, DresscaptureError):
                    _log.exception("task %s failed", self.name)
                self.failed.emit(describe_error(error))
        else:
            self.result = result
            if self._cancel.is_set():
                self.cancelled.emit()
            else:
                self.done.emit(result)
        finally:
            self.ended.emit()
