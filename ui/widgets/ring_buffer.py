"""A fixed-size, thread-safe buffer of the newest samples, read as one contiguous window.

The recording thread appends control-cycle samples at up to 1 kHz; the GUI thread reads the
newest ``capacity`` of them 60 times a second to redraw the live curves. Each row is stored
twice, at ``i`` and ``i + capacity``, so the newest window is always a contiguous slice and a
read is one copy without any wrap-around concatenation.
"""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class RingBuffer:
    """The newest ``capacity`` rows of ``(time, values...)`` samples.

    Parameters
    ----------
    capacity : int
        Rows kept; older rows are overwritten.
    width : int
        Values per row (not counting the time column).
    """

    def __init__(self, capacity: int, width: int) -> None:
        if capacity < 1 or width < 1:
            raise ValueError(f"capacity and width must be positive, got {capacity} and {width}")
        self._capacity = capacity
        self._width = width
        self._data = np.full((2 * capacity, width + 1), np.nan)
        self._head = 0  # next row to write, in [0, capacity)
        self._size = 0
        self._total = 0  # rows ever appended, also the version the reader compares
        self._lock = threading.Lock()

    @property
    def capacity(self) -> int:
        return self._capacity

    @property
    def width(self) -> int:
        return self._width

    @property
    def total(self) -> int:
        """Rows appended since construction or the last :meth:`clear`; grows with every push."""
        return self._total

    def __len__(self) -> int:
        return self._size

    def clear(self) -> None:
        with self._lock:
            self._data.fill(np.nan)
            self._head = 0
            self._size = 0
            self._total = 0

    def extend(self, times: ArrayLike, values: ArrayLike) -> None:
        """Append rows.

        Parameters
        ----------
        times : array-like, shape (N,)
            Sample times, seconds.
        values : array-like, shape (N, width)
        """
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        v = np.asarray(values, dtype=np.float64)
        if v.ndim == 1 and t.size == 1:
            v = v[None, :]
        if v.shape != (t.size, self._width):
            raise ValueError(f"values must have shape ({t.size}, {self._width}), got {v.shape}")
        rows = np.column_stack([t, v])
        if rows.shape[0] > self._capacity:
            rows = rows[-self._capacity :]
        n = rows.shape[0]
        if n == 0:
            return
        with self._lock:
            cap = self._capacity
            first = min(n, cap - self._head)
            for offset, chunk in ((0, rows[:first]), (first, rows[first:])):
                if chunk.shape[0] == 0:
                    continue
                start = (self._head + offset) % cap
                stop = start + chunk.shape[0]
                self._data[start:stop] = chunk
                self._data[start + cap : stop + cap] = chunk
            self._head = (self._head + n) % cap
            self._size = min(self._size + n, cap)
            self._total += n

    def snapshot(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the buffered rows, oldest first: ``times (M,)`` and ``values (M, width)``."""
        with self._lock:
            stop = self._head + self._capacity
            window = self._data[stop - self._size : stop].copy()
        return window[:, 0], window[:, 1:]
