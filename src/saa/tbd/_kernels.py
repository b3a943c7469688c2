"""The discretised Gaussian of the transition kernels and of the matched measurement."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def gaussian_kernel(size_px: int, center: float, sigma: float) -> NDArray[np.float64]:
    """Discretised, normalised Gaussian ``k(o; center, sigma)`` on ``o = -h..h``.

    Examples
    --------
    >>> np.round(gaussian_kernel(3, 0.0, 1.0), 3)
    array([0.274, 0.452, 0.274])
    """
    h = size_px // 2
    o = np.arange(-h, h + 1, dtype=np.float64)
    k = np.exp(-0.5 * ((o - center) / sigma) ** 2)
    return k / k.sum()
