"""Benchmarks behind ``saa bench`` (outside the flight core).

Each module in this package offers ``run(quick: bool) -> list[BenchRow]``;
:mod:`saa.cli.bench` prints them in one table. Times are medians of repeated
runs on synthetic 1024x768 frames, after a warm-up.
"""

from __future__ import annotations

import time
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


def time_ms(fn: Callable[[], object], *, repeat: int = 30, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1000.0)
