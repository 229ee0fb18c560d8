"""Suite-wide hooks."""

from __future__ import annotations

import faulthandler
import gc
import os
import sys
from collections.abc import Iterator

import pytest

#: How long after its own pytest-timeout a test still running is ended by the hang guard, s.
HANG_MARGIN = 120.0


_stderr: dict[str, int] = {}


def pytest_configure(config: pytest.Config) -> None:
    # The terminal's stderr, taken while pytest's output capture is suspended (under a test
    # file descriptor 2 is captured, and a dump there would be lost with the process).
    _stderr["fd"] = os.dup(sys.stderr.fileno())


def pytest_unconfigure(config: pytest.Config) -> None:
    if "fd" in _stderr:
        os.close(_stderr.pop("fd"))


def _timeout(item: pytest.Item) -> float:
    marker = item.get_closest_marker("timeout")
    if marker is not None and marker.args:
        return float(marker.args[0])
    return float(item.config.getini("timeout") or 0.0)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Iterator[None]:
    """A hang guard behind pytest-timeout: a test still running :data:`HANG_MARGIN` s after its
    timeout gets every thread's stack dumped and the run ended.

    pytest-timeout's signal cannot end a test waiting inside C++ code (franky's calls let go of
    the interpreter lock and wait there), nor its thread one a test whose C++ holds the lock;
    faulthandler's watchdog is a C thread that needs neither.
    """
    limit = _timeout(item)
    if limit > 0:
        faulthandler.dump_traceback_later(limit + HANG_MARGIN, exit=True, file=_stderr["fd"])
    try:
        yield
    finally:
        if limit > 0:
            faulthandler.cancel_dump_traceback_later()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_teardown(item: pytest.Item) -> None:
    """Let go of a failed test's frames before the next test starts.

    pytest keeps the last failure's traceback in ``sys.last_traceback`` (for post-mortem
    debugging), and with it every local of the failed test: a franky ``Robot`` among them keeps
    its connection to a simulated FR3 that later tests share, and the robot takes one client at
    a time, so the next test's connect would be refused after ``CONNECT_TIMEOUT``.
    """
    for name in ("last_type", "last_value", "last_traceback", "last_exc"):
        if hasattr(sys, name):
            setattr(sys, name, None)
    if item.get_closest_marker("franky_sim") is not None:
        gc.collect()  # a connection held in a reference cycle closes now, not at some later test
