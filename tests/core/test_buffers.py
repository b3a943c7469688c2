"""Reusable output arrays: reused once let go, never while a caller holds them or a view."""

from __future__ import annotations

import pickle

import numpy as np

from saa.core.buffers import Reusable


def _addr(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


def test_an_array_let_go_is_handed_out_again():
    r = Reusable(keep=1)
    a = r.get((8, 8))
    addr = _addr(a)
    del a
    assert _addr(r.get((8, 8))) == addr


def test_never_an_array_that_a_caller_or_a_view_holds():
    r = Reusable(keep=2)
    a = r.get((8, 8))
    a[...] = 1.0
    view = a[2:5, 1:]                         # a view of a view: its base is the array
    sub = view[1:]
    del a, view
    for _ in range(5):                        # every later array is another one
        b = r.get((8, 8))
        b[...] = 7.0
        assert not np.shares_memory(b, sub)
        del b
    assert (sub == 1.0).all()


def test_keep_two_serves_a_caller_that_keeps_the_last_output():
    """A caller holding only the last output (as the detector's peak cache does): the two
    arrays alternate, nothing new is made."""
    r = Reusable(keep=2)
    last = r.get((4, 4))
    addrs = {_addr(last)}
    for _ in range(6):
        nxt = r.get((4, 4))
        assert not np.shares_memory(nxt, last)
        last = nxt
        addrs.add(_addr(last))
    assert len(addrs) == 2


def test_all_held_makes_a_new_one_and_a_new_shape_starts_afresh():
    r = Reusable(keep=2)
    held = [r.get((4, 4)) for _ in range(3)]
    assert len({_addr(a) for a in held}) == 3
    c = r.get((5, 4))
    assert c.shape == (5, 4) and c.dtype == np.float32
    assert all(not np.shares_memory(c, a) for a in held)


def test_pickles_without_its_arrays():
    r = Reusable(keep=3)
    r.get((16, 16))
    s = pickle.loads(pickle.dumps(r))
    assert s.keep == 3 and s.get((2, 2)).shape == (2, 2)
