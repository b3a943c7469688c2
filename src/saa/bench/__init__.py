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
MODULES = ("core", "clutter", "stabilise", "sim", "tracking", "pipeline")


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
               passes: int = 5, warmup: int = 1) -> float:
    """Like :func:`time_per_frame` for a two-stage software pipeline: ``front(k + 1)`` on a
    worker thread while ``back(front(k))`` runs here (:meth:`saa.pipeline.Pipeline.iterate`)."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="saa-bench") as pool:
        def one_pass() -> None:
            job = pool.submit(front, 0)
            for k in range(n):
                x = job.result()
                if k + 1 < n:
                    job = pool.submit(front, k + 1)
                back(x)

        return _median_ms(one_pass, repeat=passes, warmup=warmup, per=n)
