"""Peaks of the temporal filter's posterior: candidates, per-peak test, sub-pixel refinement.

A frame is declared to contain targets when the filter's test statistic
exceeds the threshold (``gamma_k > threshold``). The locations are the peaks of
the posterior (HMM belief, bank best branch's belief, or Viterbi ``max_r F``):

1. candidate peaks: the posterior is smoothed and halved (``cv2.pyrDown``, a
   5x5 Gaussian, so a peak's score reflects its local mass rather than one
   pixel) and the largest values are taken greedily, each suppressing a
   square of half-side ``min_separation_px`` around it; each candidate is then
   moved to the largest full-resolution posterior pixel within 2 px.
2. score of a peak = the posterior value at its pixel (HMM: probability of
   the target being in that pixel; Viterbi: the branch-combined ``F``).
3. per-peak test: the best peak is declared with the frame; every further
   peak is declared only if ``score_i >= relative_score * score_0`` (a second
   target must hold a comparable share of the belief), up to ``max_targets``.
4. sub-pixel refinement on the 3x3 neighbourhood, per axis (``refine``):
   ``"gaussian"`` (parabola through the log values: exact for a Gaussian blob)
   ``d = 0.5 (ln l - ln r) / (ln l - 2 ln c + ln r)``; ``"parabola"`` the same on
   the values; ``"centroid"`` the 3x3 centre of mass; ``"none"``. ``d`` is
   clipped to [-0.5, 0.5]; an axis at the image border is not refined.

Declarations of the tile-local filter and close pairs are thinned by
:func:`greedy_suppress` (strongest first, Chebyshev distance).

Coordinates are those of the filter image (stabilised reference); the
pipeline maps them to raw frame coordinates with ``Transform.to_raw``.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.validate import as_float32

__all__ = ["REFINE", "find_peaks", "greedy_suppress", "refine_peak"]

REFINE = ("gaussian", "parabola", "centroid", "none")


def refine_peak(P: NDArray, x: int, y: int, *, method: str = "gaussian") -> tuple[float, float]:
    """Sub-pixel position of the peak at integer pixel (x, y) of image ``P``.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:9, 0:9]
    >>> P = np.exp(-((xx - 4.3) ** 2 + (yy - 3.8) ** 2) / 2.0)
    >>> [round(v, 6) for v in refine_peak(P, 4, 4)]
    [4.3, 3.8]
    """
    H, W = P.shape
    if method == "none":
        return float(x), float(y)
    if method == "centroid":
        y0, y1, x0, x1 = max(y - 1, 0), min(y + 2, H), max(x - 1, 0), min(x + 2, W)
        w = np.asarray(P[y0:y1, x0:x1], dtype=np.float64)
        w = w - min(w.min(), 0.0)
        s = w.sum()
        if not s > 0:
            return float(x), float(y)
        gy, gx = np.mgrid[y0:y1, x0:x1]
        return float((w * gx).sum() / s), float((w * gy).sum() / s)
    return (x + _vertex(P, y, x, 0, 1, W, method), y + _vertex(P, y, x, 1, 0, H, method))


def _vertex(P: NDArray, y: int, x: int, dy: int, dx: int, n: int, method: str) -> float:
    i = x if dx else y
    if i <= 0 or i >= n - 1:
        return 0.0
    l, c, r = float(P[y - dy, x - dx]), float(P[y, x]), float(P[y + dy, x + dx])
    if method == "gaussian":
        if min(l, c, r) <= 0.0:
            method = "parabola"
        else:
            l, c, r = math.log(l), math.log(c), math.log(r)
    den = l - 2.0 * c + r
    if not den < 0.0:  # not a strict maximum along this axis
        return 0.0
    return float(np.clip(0.5 * (l - r) / den, -0.5, 0.5))


def find_peaks(
    posterior: NDArray,
    *,
    k: int = 5,
    min_separation_px: float = 8.0,
    refine: str = "gaussian",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ``k`` best separated peaks of a posterior image, regardless of any threshold.

    Parameters
    ----------
    posterior : (H, W) float32
        Filter output (not modified).
    k : int
        Number of peaks wanted (fewer when the image has fewer separated peaks).
    min_separation_px : float
        Suppression half-side around each chosen peak (px).
    refine : str
        Sub-pixel refinement (:func:`refine_peak`).

    Returns
    -------
    xy : (K, 2) float64
        Peak positions, x right, y down, best first.
    score : (K,) float64
        Posterior value at each peak's pixel.

    Examples
    --------
    >>> P = np.zeros((40, 40), np.float32); P[10, 5] = 1.0; P[30, 30] = 0.5
    >>> xy, s = find_peaks(P, k=2)
    >>> xy.tolist(), s.tolist()
    ([[5.0, 10.0], [30.0, 30.0]], [1.0, 0.5])
    """
    P = as_float32(posterior, name="posterior")
    H, W = P.shape
    small = min(H, W) < 16
    S = P.copy() if small else cv2.pyrDown(P)
    f = 1 if small else 2
    sh, sw = S.shape
    rad = max(1, int(math.ceil(min_separation_px / f)) - 1)
    xs, ys, scores = [], [], []
    for _ in range(k):
        _, vmax, _, (sx, sy) = cv2.minMaxLoc(S)
        if not math.isfinite(vmax):
            break
        # back to full resolution: the best pixel within 2 px of the candidate
        cx, cy = sx * f, sy * f
        x0, x1, y0, y1 = max(cx - 2, 0), min(cx + 3, W), max(cy - 2, 0), min(cy + 3, H)
        win = P[y0:y1, x0:x1]
        iy, ix = np.unravel_index(int(np.argmax(win)), win.shape)
        px, py = x0 + int(ix), y0 + int(iy)
        rx, ry = refine_peak(P, px, py, method=refine)
        xs.append(rx)
        ys.append(ry)
        scores.append(float(P[py, px]))
        S[max(sy - rad, 0):sy + rad + 1, max(sx - rad, 0):sx + rad + 1] = -np.inf
    xy = np.column_stack([xs, ys]).astype(np.float64) if xs else np.zeros((0, 2))
    return xy, np.asarray(scores, np.float64)


def greedy_suppress(xy: NDArray, order: Iterable[int], *, radius_px: float, max_keep: int,
                    allow: Callable[[int, int], bool] | None = None) -> list[int]:
    """Greedy suppression: the indices of ``order`` (strongest first) that are kept.

    ``i`` is kept unless a kept ``j`` lies within Chebyshev distance
    ``max |xy_i - xy_j| < radius_px`` and ``allow(i, j)`` is false (``allow`` None: a
    near kept point always suppresses); at most ``max_keep`` are kept.

    Examples
    --------
    >>> xy = np.array([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0]])
    >>> greedy_suppress(xy, [0, 1, 2], radius_px=5, max_keep=3)
    [0, 2]
    >>> greedy_suppress(xy, [0, 1, 2], radius_px=5, max_keep=3, allow=lambda i, j: i == 1)
    [0, 1, 2]
    """
    pts = np.asarray(xy)
    keep: list[int] = []
    for i in order:
        i = int(i)
        # Chebyshev distances to the kept points, all at once (the same values as one pair each)
        near = ([keep[k] for k in np.flatnonzero(np.abs(pts[keep] - pts[i]).max(axis=1) < radius_px).tolist()]
                if keep else [])
        if all(allow is not None and allow(i, j) for j in near):
            keep.append(i)
            if len(keep) >= max_keep:
                break
    return keep
