"""Stop every arm at once, from one realtime thread released by one call.

Each arm ends its motion with franky's stop motion (:meth:`FrankaArm.halt`): starting one is an
asynchronous hand-over to the arm's control thread (a tenth of a millisecond), so one thread
starts them all, one after the other, and then waits until every arm is at rest. The thread
waits blocked on an event at realtime priority where the system permits it, so a busy machine
does not delay its wake-up. :class:`StopReport` records when each arm's stop went out and when
it was at rest.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from dresscapture.errors import BackendError

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StopReport:
    """Timing of one stop, seconds on the monotonic clock."""

    requested: float
    sent: tuple[float, ...]
    """When each arm's stop went out (its stop motion handed to franky)."""
    acknowledged: tuple[float, ...]
    """When each arm's stop returned: its stop motion brought it to rest (or ``robot.stop()``
    ended the motion)."""

    @property
    def send_spread(self) -> float:
        """Time from the request until the *last* arm's stop went out, s."""
        return max(self.sent) - self.requested

    @property
    def latency(self) -> float:
        """Time from the request until every arm was at rest, s."""
        return max(self.acknowledged) - self.requested


#: What the stop thread runs: every arm's stop; returns when each went out, when each was at
#: rest (monotonic s) and the errors of the arms whose stop failed.
HaltAll = Callable[[], tuple[list[float], list[float], list[BackendError]]]


class StopThread:
    """A realtime thread that runs ``halt_all`` when :meth:`stop_all` releases it."""

    def __init__(
        self,
        halt_all: HaltAll,
        *,
        priority: int,
        raise_priority: Callable[[int], object],
        name: str = "franka-stop",
    ) -> None:
        self._halt_all = halt_all
        self._go = threading.Event()
        self._done = threading.Event()
        self._alive = True
        self._result: tuple[list[float], list[float], list[BackendError]] = ([], [], [])
        self._priority = priority
        self._raise = raise_priority
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self._raise(self._priority)
        while True:
            self._go.wait()
            self._go.clear()
            if not self._alive:
                return
            try:
                self._result = self._halt_all()
            except BackendError as error:  # pragma: no cover - halt_all collects its errors
                self._result = ([], [], [error])
            self._done.set()

    def stop_all(self, timeout: float) -> tuple[StopReport, list[BackendError]]:
        """Stop every arm now; wait up to ``timeout`` s until all are at rest."""
        requested = time.monotonic()
        self._done.clear()
        self._go.set()
        if not self._done.wait(timeout):
            raise BackendError(
                f"the arms did not come to rest within {timeout:.0f} s of the stop; press the "
                "emergency stop"
            )
        sent, acknowledged, errors = self._result
        report = StopReport(
            requested=requested,
            sent=tuple(sent) or (requested,),
            acknowledged=tuple(acknowledged) or (requested,),
        )
        return report, errors

    def close(self) -> None:
        self._alive = False
        self._go.set()
        self._thread.join(timeout=2.0)
