"""Photometry of detected features: contrast and apparent size (flight core).

The temporal filter's score says how sure it is, not how big or how dark the
target is. Threat assessment needs the latter (a closing intruder *looms*: its
contrast and, once resolved, its size grow), so the pipeline measures each
declared detection in the stabilised image:

- background ``b``: median of the ring of pixels on the border of a
  ``window_px`` square around the detection;
- signed contrast image ``c = s * (I - b)`` with ``s = -1`` for a feature darker
  than its background (the chapter's usual case) and ``+1`` otherwise, the sign
  taken from the 3x3 mean at the centre;
- amplitude ``A = max c`` over the 3x3 centre (grey levels);
- size: the equivalent width ``sqrt(n)`` of the ``n`` window pixels with
  ``c >= A / 2`` connected to the centre (a resolved silhouette's half-contrast
  area; ~1-2 px for an unresolved point spread function).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray


def blob_photometry(image: NDArray[np.uint8], xy: ArrayLike, *, window_px: int = 31
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Contrast (grey levels) and equivalent width (px) of the features at ``xy``.

    Parameters
    ----------
    image : (H, W) uint8
        The image the positions refer to.
    xy : (N, 2) float
        Feature positions (x right, y down).
    window_px : int
        Odd side of the measurement window.

    Returns
    -------
    amplitude, size_px : (N,) float64
        NaN where the window does not fit in the image.

    Examples
    --------
    >>> img = np.full((40, 40), 150, np.uint8)
    >>> img[18:23, 17:24] = 100           # a 7 x 5 dark silhouette
    >>> a, s = blob_photometry(img, [[20.0, 20.0]], window_px=21)
    >>> float(a[0]), round(float(s[0]) ** 2)
    (50.0, 35)
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    h, w = image.shape
    r = window_px // 2
    amp = np.full(len(pts), np.nan)
    size = np.full(len(pts), np.nan)
    for i, (x, y) in enumerate(pts):
        cx, cy = int(round(x)), int(round(y))
        if not (r <= cx < w - r and r <= cy < h - r):
            continue
        win = image[cy - r:cy + r + 1, cx - r:cx + r + 1].astype(np.float32)
        ring = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
        b = float(np.median(ring))
        centre = win[r - 1:r + 2, r - 1:r + 2]
        s = -1.0 if float(centre.mean()) < b else 1.0
        c = s * (win - b)
        a = float(c[r - 1:r + 2, r - 1:r + 2].max())
        if a <= 0:
            amp[i], size[i] = 0.0, 0.0
            continue
        mask = (c >= a / 2).astype(np.uint8)
        n, labels = cv2.connectedComponents(mask, connectivity=8)
        lab = labels[r - 1:r + 2, r - 1:r + 2]
        lab = lab[lab > 0]
        area = int(np.count_nonzero(labels == np.bincount(lab).argmax())) if lab.size else 0
        amp[i], size[i] = a, float(np.sqrt(area))
    return amp, size
