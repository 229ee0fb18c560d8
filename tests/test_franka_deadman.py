"""The watchdog process (:mod:`dresscapture.robots.franka.deadman`) on a program of its own.

Each case runs a small program that starts a :class:`Deadman` and then stops watching in one way
or another; the test watches that program's process state from outside (``/proc``), where a
frozen program shows as stopped (``T``).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dresscapture.robots.franka.deadman import Deadman

#: A program that starts the watchdog (timeout 0.2 s, freeze 0.3 s), beats it as told, then
#: holds the interpreter lock for 1 s (libc's usleep through ctypes.PyDLL: no Python thread
#: runs, as in a call that does not return), and reports what the watchdog told it.
PROGRAM = """
import ctypes, sys, threading, time
from dresscapture.robots.franka.deadman import Deadman

reports = []
deadman = Deadman(0.2, 0.3, reports.append)
deadman.start()
armed = sys.argv[1] == "armed"
deadman.beat(armed)
if sys.argv[2] == "beating":  # another thread keeps watching while the main one is stuck
    threading.Thread(
        target=lambda: [deadman.beat(armed) or time.sleep(0.05) for _ in range(40)], daemon=True
    ).start()
    time.sleep(1.0)
else:
    print("stuck", flush=True)
    ctypes.PyDLL(None).usleep(1_000_000)
time.sleep(0.3)  # the report thread's turn
print("fired", deadman.fired, reports, flush=True)
deadman.close()
"""


def run(*args: str) -> tuple[str, set[str]]:
    """Run :data:`PROGRAM` with ``args``; its output and every process state it was seen in."""
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(PROGRAM), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen: set[str] = set()
    stat = Path(f"/proc/{child.pid}/stat")
    while child.poll() is None:
        try:
            seen.add(stat.read_text().rsplit(")", 1)[1].split()[0])
        except (OSError, IndexError):
            break
        time.sleep(0.005)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    return out, seen


def test_an_armed_program_that_stops_running_is_frozen_then_told():
    out, seen = run("armed", "stuck")
    assert "T" in seen, f"never seen stopped: {sorted(seen)}"
    fired = out.split("fired ", 1)[1]
    assert int(fired.split()[0]) >= 1
    assert "did not watch its running motion for 0.2" in fired
    assert "the watchdog froze it for 0.30 s" in fired


@pytest.mark.parametrize("case", [("disarmed", "stuck"), ("armed", "beating")])
def test_a_program_that_moves_nothing_or_keeps_watching_is_left_alone(case):
    out, seen = run(*case)
    assert "T" not in seen
    assert out.strip().endswith("fired 0 []")


def test_the_watchdog_ends_with_the_program_however_it_ends():
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time\nfrom dresscapture.robots.franka.deadman import Deadman\n"
            "d = Deadman(5.0, 0.3, print)\nd.start()\nd.beat(True)\n"
            "print(d._process.pid, flush=True)\ntime.sleep(600)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    watchdog = int(child.stdout.readline())
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=30)
    deadline = time.monotonic() + 30.0
    while Path(f"/proc/{watchdog}").exists():
        stat = Path(f"/proc/{watchdog}/stat").read_text(errors="replace")
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            break  # exited, waiting to be reaped by init
        assert time.monotonic() < deadline, "the watchdog outlived its program"
        time.sleep(0.05)


def test_the_watchdog_refuses_a_timeout_that_is_not_positive():
    with pytest.raises(ValueError, match="positive"):
        Deadman(0.0, 0.3, print)
