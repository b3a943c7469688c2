"""Benchmarks behind ``saa bench`` (outside the flight core).

Each module in this package offers ``run(quick: bool) -> list[BenchRow]``;
:mod:`saa.cli.bench` prints them in one table. Times are medians of repeated
runs on synthetic 1024x768 frames, after a warm-up.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np

#: Modules listed by ``saa bench``, in order.
MODULES = ("core", "clutter", "stabilise", "sim", "tracking", "pipeline", "scale", "ground", "classifier")


@dataclass(frozen=True)
class BenchRow:
    """One line of the benchmark table."""

    group: str
    name: str
    ms_per_frame: float
    baseline_ms: float = float("nan")
    note: str = ""

    @property
    def fps(self) -> float:
        return 1000.0 / self.ms_per_frame if self.ms_per_frame > 0 else float("inf")

    @property
    def speedup(self) -> float:
        return self.baseline_ms / self.ms_per_frame if self.ms_per_frame > 0 else float("nan")


def _median_ms(run: Callable[[], object], *, repeat: int, warmup: int, per: int = 1) -> float:
    """Median wall time of ``run()`` over ``repeat`` timed calls after ``warmup`` untimed ones,
    in milliseconds per ``per`` (frames per call)."""
    for _ in range(warmup):
        run()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1000.0 / per)


def time_ms(fn: Callable[[], object], *, repeat: int = 30, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    return _median_ms(fn, repeat=repeat, warmup=warmup)


def time_per_frame(fn: Callable[[int], object], n: int, *, passes: int = 5, warmup: int = 1) -> float:
    """Mean milliseconds per frame of ``fn(k)`` over ``k = 0 .. n - 1``, median of ``passes``."""
    def one_pass() -> None:
        for k in range(n):
            fn(k)

    return _median_ms(one_pass, repeat=passes, warmup=warmup, per=n)


def time_ahead(front: Callable[[int], object], back: Callable[[object], object], n: int, *,
               passes: int = 5, warmup: int = 1, lookahead: int = 2,
               out: tuple[tuple[int, ...], object] | None = None) -> float:
    """Like :func:`time_per_frame` for a two-stage software pipeline, as
    :meth:`saa.pipeline.pipeline.Pipeline.iterate` runs one: up to ``lookahead`` calls of ``front`` queued
    ahead of ``back(front(k))``, which runs here, in order.

    ``out = (shape, dtype)``: ``front(k, dst)`` returns one array of that shape and dtype (it
    may write it into ``dst`` and return ``dst``) and runs in a forked worker process
    (:class:`saa.pipeline.forked.Forked`, where available; the array comes back through shared memory,
    as the pipeline's ``Y``); else ``front(k, None)`` runs on a worker thread.
    The passes are one stream of ``(warmup + passes) n`` frames (``front(j % n)``), as a long
    flight through ``Pipeline.run``: a pass is timed from the end of the previous pass's last
    ``back`` to the end of its own, so the pipeline's fill (the first ``front``, with nothing
    to overlap) is paid once, in the first pass, not once per pass."""
    from ..pipeline.forked import available

    total = (warmup + passes) * n
    if out is not None and available():
        stage: _ThreadAhead | _ProcessAhead = _ProcessAhead(front, out)
    elif out is not None:
        stage = _ThreadAhead(lambda k: front(k, None))
    else:
        stage = _ThreadAhead(front)
    try:
        marks = [time.perf_counter()]
        sent = 0
        for j in range(total):
            while sent < total and sent <= j + lookahead:     # queued before j's wait
                stage.submit(sent % n)
                sent += 1
            back(stage.result())
            if (j + 1) % n == 0:
                marks.append(time.perf_counter())
    finally:
        stage.close()
    ts = np.diff(marks)[warmup:]
    return float(np.median(ts) * 1000.0 / n)


class _ThreadAhead:
    """:func:`time_ahead`'s front stage on a worker thread: ``submit(k)``, ``result()`` in
    order, ``close()``."""

    def __init__(self, front: Callable[[int], object]) -> None:
        self._front = front
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="saa-bench")
        self._jobs: list = []

    def submit(self, k: int) -> None:
        self._jobs.append(self._pool.submit(self._front, k))

    def result(self) -> object:
        return self._jobs.pop(0).result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class _ProcessAhead:
    """:func:`time_ahead`'s front stage in a forked process (the same three methods)."""

    def __init__(self, front: Callable[[int], object], out: tuple[tuple[int, ...], object]) -> None:
        from ..pipeline.forked import Forked

        self._fk = Forked(lambda k, _, dst: (None, [front(k, dst[0])]), [], [out], name="saa-bench")

    def submit(self, k: int) -> None:
        self._fk.submit(k)

    def result(self) -> object:
        return self._fk.result()[1][0]

    def close(self) -> None:
        self._fk.close()
