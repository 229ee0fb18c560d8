"""Pair the states of two arms that run on two independent robot clocks.

Each FR3 stamps its states with its own millisecond clock, and the reader threads receive them
with a few milliseconds of jitter. :class:`ClockPairing` keeps a short history of the other arm's
states and, for each state of the reference arm (arm 0), picks the one whose own clock matches:
``ms_other ≈ ms_ref + offset``, with the offset between the clocks tracked by a slow low-pass
filter. Arrival jitter therefore does not show in the paired states, while a slow drift between
the clocks (simulated arms on a loaded machine) is followed.
"""

from __future__ import annotations

import bisect
import collections

from dresscapture.robots.base import ArmState

#: States of the other arm kept for pairing (about a quarter second at 1 kHz).
HISTORY = 256
#: Weight of each new offset observation (a time constant of about 100 cycles).
RATE = 0.01


class ClockPairing:
    """Picks the other arm's state of the same instant as each reference state."""

    def __init__(self, history: int = HISTORY, rate: float = RATE) -> None:
        self._ms: collections.deque[int] = collections.deque(maxlen=history)
        self._states: collections.deque[ArmState] = collections.deque(maxlen=history)
        self._rate = rate
        self._offset: float | None = None

    def add(self, ms: int, state: ArmState) -> None:
        """A new state of the other arm, stamped ``ms`` by its own clock."""
        if self._ms and ms <= self._ms[-1]:
            return
        self._ms.append(ms)
        self._states.append(state)

    def pick(self, ref_ms: int) -> ArmState | None:
        """The other arm's state matching the reference arm's clock reading ``ref_ms``."""
        if not self._ms:
            return None
        observed = float(self._ms[-1] - ref_ms)
        if self._offset is None:
            self._offset = observed
        else:
            self._offset += self._rate * (observed - self._offset)
        target = ref_ms + self._offset
        if target >= self._ms[-1]:
            return self._states[-1]
        ms = list(self._ms)
        k = bisect.bisect_left(ms, target)
        if k == 0:
            return self._states[0]
        before, after = ms[k - 1], ms[k]
        return self._states[k] if after - target < target - before else self._states[k - 1]
