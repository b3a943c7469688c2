"""saa.pipeline.forked: a stage in a forked process, its arrays through shared memory."""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest

from saa.pipeline.forked import Forked, available

pytestmark = pytest.mark.skipif(not available(), reason="needs the fork start method")

SHAPE = (6, 8)


class Counter:
    """A stateful stage: ``y = x * k + calls`` (float32), its call count kept in the child."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, k: float, arrays: list, outs: list) -> tuple:
        (x,) = arrays
        if k < 0:
            raise ValueError(f"frame {self.calls}: negative factor {k}")
        self.calls += 1
        x[...] = 0                       # the child's own copy: the parent's input is untouched
        return (self.calls, os.getpid()), [(np.arange(x.size).reshape(x.shape) * k
                                            + self.calls).astype(np.float32)]


def test_results_come_back_in_order_through_the_slots() -> None:
    stage = Counter()
    x = np.ones(SHAPE, np.uint8)
    with Forked(stage, [(SHAPE, np.uint8)], [(SHAPE, np.float32)], final=lambda: stage.calls) as fk:
        outs = []
        for k in range(6):
            fk.submit(float(k), [x])
            if k >= 1:                                       # two calls in flight
                outs.append(fk.result())
        outs.append(fk.result())
        views = [y for _, (y,) in outs]
        assert [m[0] for m, _ in outs] == [1, 2, 3, 4, 5, 6]     # the child's state advances
        assert all(m[1] != os.getpid() for m, _ in outs)         # computed in another process
        # the last result's array stays valid: no call has been submitted after it
        want = (np.arange(48).reshape(SHAPE) * 5 + 6).astype(np.float32)
        assert np.array_equal(views[-1], want)
        assert np.array_equal(x, np.ones(SHAPE, np.uint8))       # the caller's input unchanged
        assert stage.calls == 0                                  # this process's copy untouched
        assert fk.close() == 6                                   # final() ran in the child
    assert not multiprocessing.active_children()


def test_arrays_that_do_not_fit_a_slot_are_pickled() -> None:
    def fn(meta, arrays, outs):
        return meta, [arrays[0].astype(np.float64) * 2]          # float64: not the slot's dtype

    with Forked(fn, [(SHAPE, np.uint8)], [(SHAPE, np.float32)]) as fk:
        big = np.full((3, 3), 7, np.uint8)                       # not the slot's shape
        fk.submit("m", [big])
        meta, (y,) = fk.result()
        assert meta == "m" and y.dtype == np.float64 and np.array_equal(y, np.full((3, 3), 14.0))
        assert fk.close() is None


def test_an_error_is_raised_by_its_own_result_and_the_stage_goes_on() -> None:
    stage = Counter()
    x = np.zeros(SHAPE, np.uint8)
    with Forked(stage, [(SHAPE, np.uint8)], [(SHAPE, np.float32)], final=lambda: stage.calls) as fk:
        fk.submit(1.0, [x])
        fk.submit(-1.0, [x])
        assert fk.result()[0][0] == 1
        with pytest.raises(ValueError, match="frame 1: negative factor -1.0"):
            fk.result()
        fk.submit(2.0, [x])
        assert fk.result()[0][0] == 2
        fk.submit(3.0, [x])                                      # in flight at close: dropped
        assert fk.close() == 3


def test_misuse_and_a_dead_worker_are_clear_errors() -> None:
    x = np.zeros(SHAPE, np.uint8)
    with Forked(Counter(), [(SHAPE, np.uint8)], [(SHAPE, np.float32)], slots=2) as fk:
        with pytest.raises(RuntimeError, match="no call in flight"):
            fk.result()
        fk.submit(1.0, [x])
        with pytest.raises(RuntimeError, match="at most 1 calls"):
            fk.submit(1.0, [x])
        fk.result()

    def die(meta, arrays, outs):
        os._exit(3)

    fk = Forked(die, [(SHAPE, np.uint8)], [])
    fk.submit(None, [x])
    with pytest.raises(RuntimeError, match="worker process ended"):
        fk.result()
    assert fk.close() is None
    assert not multiprocessing.active_children()


def test_not_available_in_a_daemonic_process() -> None:
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=lambda: q.put(available()), daemon=True)
    p.start()
    assert q.get(timeout=30) is False
    p.join()


def test_a_result_written_into_its_output_buffer_comes_back_without_a_copy() -> None:
    def fn(k, arrays, outs):
        outs[0][...] = k                                      # the call's own shared buffer
        return ("in place", outs[0] is not None), [outs[0]]

    with Forked(fn, [], [(SHAPE, np.float32)]) as fk:
        got = []
        for k in range(5):
            fk.submit(float(k))
            meta, (y,) = fk.result()
            got.append(float(y[0, 0]))
        assert meta == ("in place", True) and got == [0.0, 1.0, 2.0, 3.0, 4.0]
