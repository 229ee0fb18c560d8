"""Retraining in a process of its own, so that the window's interpreter lock stays free.

A fit, and more so the held-out evaluation, spends long stretches in compiled code that keeps
the interpreter lock (scipy's triangular solves, a few milliseconds each, back to back): run in
a thread of the app it froze the window for 40-110 ms at a time. :class:`TrainingProcess` keeps
one spawned worker process (started in the background when the window opens, with the learning
libraries loaded and the sweep's fit workers started in it) and runs a job there: a picklable
module-level function ``job(*args, progress=..., cancel=...)``. Progress reports come back
through a pipe, Cancel is forwarded as a process-shared event, the result or the exception is
sent back. The job is the core's own function (``dresscapture train``'s ``train_from_store``
for the app); nothing here trains anything.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import multiprocessing as mp
import os
import threading
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

from dresscapture.errors import DresscaptureError, SessionError
from dresscapture.policy import Demonstration
from dresscapture.session.reader import read_session
from dresscapture.session.store import SessionStore
from dresscapture.session.training import demonstration_from_session, train_from_store

_log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]

#: Nice levels the training process and its fit workers run below the window: three busy
#: processes on two cores otherwise keep the GUI thread off a core for 40-220 ms at a time
#: (measured here while retraining); less urgent, they only take what the window leaves.
TRAINING_NICE = 10


def _prepare(*, progress: Progress, cancel: Any) -> None:
    """In the worker: load what the first retrain would load, start the fit workers."""
    import statsmodels.nonparametric.smoothers_lowess  # noqa: F401 - loaded for its side effect

    from dresscapture.learning.sweep import default_workers, warm_up

    warm_up(default_workers())


def demonstrations_of(store: SessionStore, session_ids: Sequence[str]) -> list[Demonstration]:
    """The demonstrations of the named sessions that are still in the store (for plots)."""
    demos = []
    for session_id in session_ids:
        try:
            demos.append(demonstration_from_session(read_session(store.path_of(session_id))))
        except SessionError:
            continue  # moved out or broken since: the plots show the others
    return demos


def train_store(
    store_root: str,
    output: str,
    seed: int,
    held_out: bool,
    garment: str,
    *,
    progress: Progress,
    cancel: Any,
) -> tuple[str, tuple[str, ...], list[Demonstration]]:
    """The app's retrain, run in the worker: ``dresscapture train --garment``'s
    ``train_from_store`` on the store's demonstrations with ``garment`` into ``output``, its
    fits in the sweep's workers. Returns the saved file, the
    sessions trained on and their demonstrations (for the plots)."""
    from dresscapture.learning.sweep import default_workers

    store = SessionStore(store_root)
    run = train_from_store(
        store,
        output,
        seed=seed,
        garment=garment,
        on_session=lambda session_id: progress(f"read {session_id}", 0.0),
        progress=progress,
        cancel=cancel,
        held_out=held_out,
        workers=default_workers(),
    )
    return str(run.output), run.sessions, demonstrations_of(store, run.sessions)


def _serve(conn: Connection, cancel: Any) -> None:
    """The worker's main: serve jobs until told to stop, end the fit workers (the sweep's
    reusable executor would keep them idle for minutes, and a normal exit waits for them), and
    leave."""
    with contextlib.suppress(OSError, AttributeError):  # best effort; elsewhere it competes
        os.nice(TRAINING_NICE)  # before the fit workers start: they inherit it
    _serve_jobs(conn, cancel)
    conn.close()
    from joblib.externals.loky import get_reusable_executor

    get_reusable_executor(reuse=True).shutdown(wait=True, kill_workers=True)
    os._exit(0)


def _serve_jobs(conn: Connection, cancel: Any) -> None:
    """Run each job sent, answer with ``("progress", message, fraction)`` messages, then
    ``("done", result)`` or ``("error", exception)``; return on ``None`` or a closed pipe."""
    while True:
        try:
            request = conn.recv()
        except EOFError:
            return
        if request is None:
            return
        job, args = request

        def progress(message: str, fraction: float) -> None:
            conn.send(("progress", message, fraction))

        try:
            result = job(*args, progress=progress, cancel=cancel)
        except Exception as error:
            try:
                conn.send(("error", error))
            except Exception:  # an exception that cannot be pickled: send what it said
                conn.send(("error", DresscaptureError(f"{type(error).__name__}: {error}")))
        else:
            conn.send(("done", result))


class TrainingProcess:
    """One worker process for training jobs, started on first use (or by :meth:`start`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._context = mp.get_context("spawn")  # never fork a process that runs Qt
        self._process: Any = None
        self._conn: Connection | None = None
        self._cancel: Any = None
        self._at_exit = False

    def start(self) -> None:
        """Start the worker and prepare it (blocks until it is ready; call it off the GUI)."""
        with self._lock:
            self._ensure()
        self.run(_prepare)

    def _ensure(self) -> None:
        if self._process is not None and self._process.is_alive():
            return
        parent, child = self._context.Pipe()
        self._cancel = self._context.Event()
        process = self._context.Process(
            target=_serve, args=(child, self._cancel), name="dresscapture-training"
        )
        process.start()
        child.close()
        self._process, self._conn = process, parent
        if not self._at_exit:  # a worker left running would keep the interpreter from exiting
            atexit.register(self.close, 2.0)
            self._at_exit = True

    def run(
        self,
        job: Callable[..., Any],
        *args: Any,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> Any:
        """Run ``job(*args, progress=, cancel=)`` in the worker and return its result (or raise
        its exception). Blocks; one job at a time."""
        with self._lock:
            self._ensure()
            conn = self._conn
            assert conn is not None
            self._cancel.clear()
            conn.send((job, args))
            while True:
                if cancel is not None and cancel.is_set():
                    self._cancel.set()
                try:
                    ready = conn.poll(0.05)
                    message = conn.recv() if ready else None
                except (EOFError, OSError) as error:
                    self._process = None
                    raise DresscaptureError(
                        "the training process stopped unexpectedly; retrain (it starts again)"
                    ) from error
                if message is None:
                    continue
                if message[0] == "progress":
                    if progress is not None:
                        progress(message[1], message[2])
                    continue
                if message[0] == "error":
                    raise message[1]
                return message[1]

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the worker (its fit workers end with it); a job still running is ended."""
        locked = self._lock.acquire(timeout=timeout_s)
        try:
            process, conn = self._process, self._conn
            self._process = self._conn = None
        finally:
            if locked:
                self._lock.release()
        if process is None or conn is None:
            return
        with contextlib.suppress(OSError):  # already gone
            conn.send(None)
        process.join(timeout_s)
        if process.is_alive():
            _log.warning("the training process did not stop within %.0f s; ending it", timeout_s)
            process.terminate()
            process.join(timeout_s)
        conn.close()
