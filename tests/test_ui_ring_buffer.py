"""The live plots' ring buffer: newest rows, oldest first, across wrap-arounds and threads."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ui.widgets.ring_buffer import RingBuffer


def test_keeps_the_newest_rows_in_order_across_wraps():
    buf = RingBuffer(capacity=7, width=2)
    rng = np.random.default_rng(0)
    everything = []
    t = 0
    for n in rng.integers(0, 6, size=40):
        times = np.arange(t, t + n, dtype=float)
        values = np.column_stack([times * 2, -times])
        buf.extend(times, values)
        everything.extend(times.tolist())
        t += n
        got_t, got_v = buf.snapshot()
        want = np.array(everything[-7:])
        np.testing.assert_array_equal(got_t, want)
        np.testing.assert_array_equal(got_v, np.column_stack([want * 2, -want]))
    assert buf.total == t
    assert len(buf) == 7


def test_a_block_larger_than_the_capacity_keeps_its_tail():
    buf = RingBuffer(capacity=5, width=1)
    buf.extend(np.arange(12.0), np.arange(12.0)[:, None])
    times, _ = buf.snapshot()
    np.testing.assert_array_equal(times, np.arange(7.0, 12.0))


def test_clear_and_bad_shapes():
    buf = RingBuffer(capacity=3, width=2)
    buf.extend([0.0], [[1.0, 2.0]])
    buf.clear()
    times, values = buf.snapshot()
    assert times.shape == (0,) and values.shape == (0, 2) and buf.total == 0
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        buf.extend([0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(ValueError):
        RingBuffer(0, 1)


def test_concurrent_writer_never_tears_a_snapshot():
    buf = RingBuffer(capacity=500, width=1)
    stop = threading.Event()

    def write():
        t = 0.0
        while not stop.is_set():
            times = t + np.arange(17.0)
            buf.extend(times, times[:, None])
            t += 17.0

    writer = threading.Thread(target=write)
    writer.start()
    try:
        for _ in range(300):
            times, values = buf.snapshot()
            if times.size > 1:
                assert np.all(np.diff(times) == 1.0)
                np.testing.assert_array_equal(times, values[:, 0])
    finally:
        stop.set()
        writer.join()
