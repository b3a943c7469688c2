"""Output arrays reused from frame to frame once no caller holds them (:class:`Reusable`)."""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import NDArray

__all__ = ["Reusable"]


class Reusable:
    """Output arrays handed out frame after frame: one that no caller holds any more is handed
    out again, so a filter's output image costs no allocation (a fresh multi-megabyte array is
    a page fault per 4 KiB on its first write), and nothing a caller kept is ever overwritten.

    Up to ``keep`` arrays are kept (two by default: a caller that keeps the last output, as
    :class:`saa.detect.detector.Detector` keeps its peak cache, then still lets the one before
    go); when all of them are held a new one replaces the oldest (its holder keeps it).
    Whether a caller holds an array is read from its reference count, compared with the count
    of the array alone, measured on the same path when it is made (every view of an array
    holds a reference to it).

    Examples
    --------
    >>> r = Reusable(keep=1)
    >>> a = r.get((4, 4))
    >>> r.get((4, 4)) is a                 # ``a`` is still held here: a new array
    False
    >>> del a
    >>> b = r.get((4, 4)); b_id = id(b); del b
    >>> id(r.get((4, 4))) == b_id          # nothing held it: the same array again
    True
    """

    __slots__ = ("_arrays", "_free", "keep")

    def __init__(self, keep: int = 2) -> None:
        self.keep = int(keep)
        self._arrays: list[NDArray[np.float32]] = []
        self._free = 0

    def _count(self, i: int) -> int:
        return sys.getrefcount(self._arrays[i])

    def get(self, shape: tuple[int, ...]) -> NDArray[np.float32]:
        """A float32 array of ``shape`` (uninitialised) that no earlier caller holds."""
        arrays = self._arrays
        if arrays and arrays[0].shape != shape:
            arrays.clear()
        for i in range(len(arrays)):
            if self._count(i) <= self._free:
                arrays.append(arrays.pop(i))          # the most recently handed out last
                return arrays[-1]
        if len(arrays) >= self.keep:
            arrays.pop(0)
        arrays.append(np.empty(shape, np.float32))
        self._free = self._count(len(arrays) - 1)
        return arrays[-1]

    def __getstate__(self) -> dict:
        return {"keep": self.keep}            # the arrays are scratch: made again on first use

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["keep"])           # type: ignore[misc]
