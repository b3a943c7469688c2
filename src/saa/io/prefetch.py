"""Decoding on its own thread: a source's next frames read while the pipeline works.

``prefetch(source, depth)`` iterates ``source`` on a worker thread and hands its items over in
order through a queue of ``depth`` slots, so decoding (PNG inflate, video decode: OpenCV
releases the interpreter lock while it works) overlaps the pipeline's back stages on the
calling thread instead of adding to them. The items, their order and any exception are those
of the source: an exception is raised when its turn comes, after the items read before it.
Closing the iterator (or leaving a ``for`` loop early) stops the worker.
"""

from __future__ import annotations

import queue
import threading
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")

__all__ = ["prefetch"]

_END = object()


def prefetch(items: Iterable[T], depth: int = 3) -> Iterator[T]:
    """Yield the items of ``items`` in order, read ahead by up to ``depth`` on a worker thread.

    Examples
    --------
    >>> list(prefetch(iter(range(5)), depth=2))
    [0, 1, 2, 3, 4]
    """
    if depth < 1:
        raise ValueError(f"depth: must be at least 1, got {depth}")
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(x: object) -> bool:
        while not stop.is_set():
            try:
                q.put(x, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for x in items:
                if not put((x, None)):
                    return
        except BaseException as exc:          # handed over in its turn
            put((_END, exc))
            return
        put((_END, None))

    t = threading.Thread(target=work, name="saa-prefetch", daemon=True)
    t.start()
    try:
        while True:
            x, exc = q.get()
            if x is _END:
                if exc is not None:
                    raise exc
                return
            yield x
    finally:
        stop.set()
        t.join(timeout=5.0)
