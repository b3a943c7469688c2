"""The benchmark timers: every frame once per pass, in order; the pipelined one in order too."""

from __future__ import annotations

import threading

from saa.bench import time_ahead, time_per_frame


def test_time_per_frame_visits_every_frame_in_order():
    seen: list[int] = []
    ms = time_per_frame(seen.append, 4, passes=3, warmup=1)
    assert seen == [0, 1, 2, 3] * 4 and ms >= 0.0


def test_time_ahead_runs_front_on_a_worker_and_back_in_order():
    fronts: list[tuple[int, str]] = []
    backs: list[int] = []

    def front(k: int) -> int:
        fronts.append((k, threading.current_thread().name))
        return 10 * k

    ms = time_ahead(front, backs.append, 5, passes=2, warmup=0)
    assert backs == [0, 10, 20, 30, 40] * 2 and ms >= 0.0
    assert [k for k, _ in fronts] == [0, 1, 2, 3, 4] * 2
    assert all(name.startswith("saa-bench") for _, name in fronts)


def test_time_ahead_pays_the_pipeline_fill_once():
    """One stream over the passes: a slow first front (the fill) falls in the warm-up pass."""
    import time

    calls = []

    def front(k: int) -> int:
        if not calls:
            time.sleep(0.2)                       # the fill: nothing to overlap it
        calls.append(k)
        return k

    ms = time_ahead(front, lambda x: None, 4, passes=3, warmup=1)
    assert len(calls) == 16 and ms < 0.2 * 1000 / 4 / 4   # far below the fill spread over a pass


def test_time_ahead_in_a_worker_process_returns_the_arrays_in_order():
    """``out`` given: the front runs in a forked process (as Pipeline.run), its array back
    through shared memory, up to ``lookahead`` frames queued ahead of the back."""
    import os

    import numpy as np

    from saa.pipeline.forked import available

    pid = os.getpid()
    backs: list[float] = []

    def front(k: int, dst: np.ndarray | None) -> np.ndarray:
        z = np.full((4, 6), 10.0 * k + (os.getpid() != pid), np.float32)
        if dst is None or k % 2:
            return z
        dst[...] = z                                  # written in place: no copy back
        return dst

    def back(z: np.ndarray) -> None:
        assert z.shape == (4, 6) and z.dtype == np.float32
        backs.append(float(z[0, 0]))

    for lookahead in (1, 2):
        backs.clear()
        ms = time_ahead(front, back, 5, passes=2, warmup=0, lookahead=lookahead,
                        out=((4, 6), np.float32))
        other = 1.0 if available() else 0.0           # computed in the worker process
        assert backs == [10.0 * k + other for k in range(5)] * 2 and ms >= 0.0
