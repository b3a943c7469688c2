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
