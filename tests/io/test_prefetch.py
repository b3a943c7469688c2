"""saa.io.prefetch: the source's items, in order, read ahead on a thread."""

from __future__ import annotations

import threading
import time

import pytest

from saa.io.prefetch import prefetch


def test_items_come_in_order_and_reading_runs_ahead():
    read: list[int] = []

    def source():
        for k in range(20):
            read.append(k)
            yield k

    it = prefetch(source(), depth=3)
    assert next(it) == 0
    time.sleep(0.2)
    assert len(read) >= 3                          # read ahead while the caller works
    assert list(it) == list(range(1, 20))


def test_an_error_comes_after_the_items_read_before_it():
    def source():
        yield 1
        yield 2
        raise OSError("frame 3: corrupt")

    got = []
    with pytest.raises(OSError, match="frame 3"):
        for x in prefetch(source()):
            got.append(x)
    assert got == [1, 2]


def test_leaving_early_stops_the_worker():
    def source():
        k = 0
        while True:
            yield k
            k += 1

    it = prefetch(source(), depth=2)
    assert next(it) == 0
    it.close()
    assert not any(t.name == "saa-prefetch" and t.is_alive() for t in threading.enumerate())


def test_depth_must_be_positive():
    with pytest.raises(ValueError, match="depth"):
        list(prefetch([1], depth=0))
