"""Element-wise work split between the calling thread and one worker thread.

The pipeline's stages (:mod:`saa.enhance.clutter`, :mod:`saa.tbd.local`) use this for passes
whose output rows depend only on the same input rows, so the result is the same to the
bit whether the work is split or not; only the time differs.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

__all__ = ["in_two"]


def in_two(pool: ThreadPoolExecutor | None, n: int, fn: Callable[[int, int], object], *,
           align: int = 1) -> None:
    """``fn(0, n)``; with ``pool``, ``fn(0, h)`` here and ``fn(h, n)`` on the pool's thread.

    ``h`` is ``n // 2`` rounded down to a multiple of ``align``; when that is 0 the work
    is not split. Waits for the worker's half (also when the caller's half raises).

    Examples
    --------
    >>> seen = []
    >>> in_two(None, 5, lambda a, e: seen.append((a, e)))
    >>> with ThreadPoolExecutor(1) as pool:
    ...     in_two(pool, 10, lambda a, e: seen.append((a, e)), align=4)
    >>> sorted(seen)
    [(0, 4), (0, 5), (4, 10)]
    """
    h = (n // 2) // align * align
    if pool is None or h == 0:
        fn(0, n)
        return
    job = pool.submit(fn, h, n)
    try:
        fn(0, h)
    finally:
        job.result()
