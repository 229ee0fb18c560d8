"""A dead-man for the whole program: a replay that nothing in this process watches is stopped.

The backend's own checks (a reader that stops, an arm that goes silent) run in this process's
Python threads. When the whole process stalls — a call that holds the interpreter lock and does
not return, a deadlock, a machine so busy that no Python thread runs — none of them runs, while
franky's C++ control loops go on: a replay would run its path to the end with no guard watching.

:class:`Deadman` starts a small watchdog process of its own (this file, run by path with the
standard library only, so it starts in a few tens of milliseconds and shares nothing with the
program). The backend's state readers beat it every 10 ms — Python threads at realtime
priority where permitted, which run whenever anything in the program runs Python — and say
whether a motion that moves the arms by itself is running. Armed, and without a beat for
``timeout`` seconds, the watchdog freezes the program (``SIGSTOP``, every thread, franky's
control loops too) for ``freeze`` seconds, then lets it go on (``SIGCONT``) and reports.

Frozen, the program sends the robots no commands. An FR3 that misses its command for 20 cycles
in a row aborts the motion and stops (``communication_constraints_violation``, libfranka's
troubleshooting, "Motion stopped due to discontinuities or communication_constraints_violation"),
so each arm stops within 20 ms of the freeze, whatever the program was doing. When the program
runs again, its report thread records the stall as a fault: every arm is halted and the arms
refuse commands until recovered. The simulated FR3 (franky-sim) has no such reflex: its arm
holds the last command it got while the program is frozen.

The watchdog ignores the terminal's Ctrl-C (it runs in a session of its own) and exits when the
program closes its end of the beat pipe, however the program ends.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

#: Beats: armed (a motion moves the arms by itself), disarmed.
ARMED, DISARMED = b"A", b"D"
#: What the watchdog reports after it froze the program.
FIRED = b"F"


class Deadman:
    """The watchdog process and this program's ends of its pipes.

    ``on_fire(message)`` is called from a thread of this program once it runs again after a
    freeze.
    """

    def __init__(self, timeout: float, freeze: float, on_fire: Callable[[str], None]) -> None:
        if not (timeout > 0 and freeze > 0):
            raise ValueError("the watchdog's timeout and freeze must be positive")
        self.timeout = timeout
        self.freeze = freeze
        self._on_fire = on_fire
        self._beat_w: int | None = None
        self._beat_lock = threading.Lock()  # a beat never writes to a closed (reused) descriptor
        self._process: subprocess.Popen[bytes] | None = None
        self._reader: threading.Thread | None = None
        self.fired = 0
        """How many times the watchdog froze this program."""
        self.last_report = ""
        """What the watchdog said after it last froze this program."""

    def start(self) -> None:
        """Start the watchdog process (disarmed)."""
        beat_r, beat_w = os.pipe()
        report_r, report_w = os.pipe()
        os.set_blocking(beat_w, False)  # a full pipe drops a beat, never blocks the caller
        try:
            self._process = subprocess.Popen(
                [
                    sys.executable,
                    "-I",  # isolated: no user site, no PYTHON* variables, not this project
                    str(Path(__file__).resolve()),
                    str(os.getpid()),
                    repr(self.timeout),
                    repr(self.freeze),
                    str(beat_r),
                    str(report_w),
                ],
                pass_fds=(beat_r, report_w),
                start_new_session=True,
                stdin=subprocess.DEVNULL,
            )
        finally:
            os.close(beat_r)
            os.close(report_w)
        self._beat_w = beat_w
        self._reader = threading.Thread(
            target=self._read_reports, args=(report_r,), name="franka-deadman", daemon=True
        )
        self._reader.start()

    def beat(self, armed: bool) -> None:
        """This program is watching; ``armed``: a motion that moves the arms by itself runs."""
        with self._beat_lock:
            if self._beat_w is None:
                return
            with contextlib.suppress(BlockingIOError, BrokenPipeError):
                os.write(self._beat_w, ARMED if armed else DISARMED)

    def close(self) -> None:
        """End the watchdog (it exits once the beat pipe is closed). Safe to call twice."""
        with self._beat_lock:
            if self._beat_w is not None:
                os.close(self._beat_w)
                self._beat_w = None
        if self._process is not None:
            try:
                self._process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
            self._process = None
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=5.0)
            self._reader = None

    def _read_reports(self, report_r: int) -> None:
        with os.fdopen(report_r, "rb", buffering=0) as reports:
            while True:
                line = reports.readline()
                if not line:
                    return
                if line.startswith(FIRED):
                    self.fired += 1
                    self.last_report = line[len(FIRED) :].decode(errors="replace").strip()
                    self._on_fire(self.last_report)


def _watch(pid: int, timeout: float, freeze: float, beat_r: int, report_w: int) -> None:
    """The watchdog process: freeze ``pid`` for ``freeze`` s when armed and silent ``timeout`` s."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    armed = False
    last = time.monotonic()
    while True:
        wait = max(0.0, last + timeout - time.monotonic()) if armed else None
        ready, _, _ = select.select([beat_r], [], [], wait)
        if ready:
            data = os.read(beat_r, 4096)
            if not data:
                return  # the program closed the pipe or ended
            armed = data[-1:] == ARMED
            last = time.monotonic()
            continue
        silent = time.monotonic() - last
        try:
            os.kill(pid, signal.SIGSTOP)
        except ProcessLookupError:
            return
        time.sleep(freeze)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
        message = (
            f"the program driving the arms (process {pid}) did not watch its running motion for "
            f"{silent:.2f} s; the watchdog froze it for {freeze:.2f} s so that the robots stopped "
            "the motion (they stop when their commands stop)"
        )
        print(f"dresscapture watchdog: {message}", file=sys.stderr, flush=True)
        with contextlib.suppress(OSError):
            os.write(report_w, FIRED + message.encode() + b"\n")
        last = time.monotonic()  # the program's turn to beat again (or be frozen again)


if __name__ == "__main__":
    pid, timeout, freeze, beat_r, report_w = sys.argv[1:6]
    _watch(int(pid), float(timeout), float(freeze), int(beat_r), int(report_w))
