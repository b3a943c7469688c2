"""Aligned scratch buffers (OpenCV sums are bit-reproducible only at equal alignment)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def aligned_empty(shape: tuple[int, ...]) -> NDArray[np.float32]:
    """An uninitialised float32 array whose data start on a 64-byte boundary.

    OpenCV's SIMD reductions (``cv2.sumElems``, ``cv2.meanStdDev``) add in an
    order that depends on the address alignment; aligned buffers make ``N_k``
    and the noise scale bit-identical between filter instances and runs.
    """
    n = int(np.prod(shape))
    raw = np.empty(n + 16, np.float32)
    off = (-raw.ctypes.data % 64) // 4
    return raw[off:off + n].reshape(shape)


class ConstRows:
    """A record of which rows of some buffers may differ from one constant ``value``.

    The tile-local filter holds the rows outside its propagated band at the prior
    (:mod:`saa.tbd.local`, "Empty tile rows"); its belief buffers rotate, so each buffer (by
    ``id``) keeps the rows ``[lo, hi)`` written since it last held the constant there, and only
    those are filled again. A buffer without a record may differ anywhere. The record is not
    pickled (ids change): an unpickled one starts with none, which is safe.

    Examples
    --------
    >>> u = np.zeros((6, 2), np.float32); rec = ConstRows(6, 1.0)
    >>> rec.hold(u, 2, 4); u[:, 0].tolist()           # no record: every row outside [2, 4) filled
    [1.0, 1.0, 0.0, 0.0, 1.0, 1.0]
    >>> u[0:3] = 5.0; rec.written(u, 0, 3); rec.hold(u, 1, 2); u[:, 0].tolist()   # rows 0, 2, 3 again
    [1.0, 5.0, 1.0, 1.0, 1.0, 1.0]
    """

    def __init__(self, n_rows: int, value: float) -> None:
        self.n_rows, self.value = int(n_rows), np.float32(value)
        self._rows: dict[int, tuple[int, int]] = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_rows"] = {}
        return state

    def clear(self) -> None:
        """Forget every record (each buffer may differ anywhere)."""
        self._rows.clear()

    def hold(self, u: NDArray[np.float32], a: int, e: int) -> None:
        """Rows of ``u`` outside ``[a, e)`` set to the constant (those the record names);
        ``u`` is then recorded as differing within ``[a, e)`` at most."""
        lo, hi = self._rows.get(id(u), (0, self.n_rows))
        if lo < min(a, hi):
            u[lo:min(a, hi)] = self.value
        if max(e, lo) < hi:
            u[max(e, lo):hi] = self.value
        lo, hi = max(lo, a), min(hi, e)
        self._rows[id(u)] = (lo, hi) if lo < hi else (0, 0)

    def written(self, u: NDArray[np.float32], a: int, e: int) -> None:
        """Record that rows ``[a, e)`` of ``u`` were written (they may differ from the constant)."""
        lo, hi = self._rows.get(id(u), (0, self.n_rows))
        self._rows[id(u)] = (a, e) if lo >= hi else (min(lo, a), max(hi, e))
