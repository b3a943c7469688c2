"""The candidate classifier's inputs: patch stacks around candidate peaks and their features.

:func:`patch_stack` cuts, around each candidate (rounded to a pixel), a ``P x P`` patch
(``P = 40``, edge-replicated at the image border) from the stabilised frame and from the
frames ``LAGS`` = 1 and 3 frames ago (the same reference, so a static structure stays in
place). :func:`features` turns a stack into the rows of :data:`FEATURES`, batched over the
candidates (float32 NumPy on ``(N, P*P)`` arrays, no loop over candidates):

* background: the least-squares plane ``b = a0 + a1 x + a2 y`` through the patch's border ring
  ``R`` (3 px wide), residual ``r = I - b``; ``sigma = 1.4826 MAD(r_R)``; polarity
  ``s = sign(mean r)`` over the ``5 x 5`` centre, contrast ``c = s r``, amplitude ``A = max c``
  over that centre (>= 1);
* the rule gate's measurements, in this patch (:mod:`saa.detect.declare`): ``A``, ``A / sigma``,
  ring excess ``max_R |r| / A``, how far ``c >= A / 4`` reaches (its largest radius over
  ``P / 2``), its area within 12 px, edge steepness (largest central-difference gradient of
  ``c`` in the ``9 x 9`` centre, over ``A``), line support (32 rays, radii 12-19 px, each
  sample the largest ``|c|`` of three across the ray, the ray's 10th percentile over
  radii; the largest ray, over ``A``);
* shape: the mean of ``c / A`` on rings of radius 0-1.5-3-5-8-12-16-20 px, the fractions of
  the patch with ``c >= A / 2`` and with ``c <= -A / 2``, the second-moment elongation of
  ``{c >= A / 2}``, ``s``, the sky level ``a0`` and ``sigma`` over 255;
* the filter's evidence: ``log`` score, score over the frame's best, rank, ``log(1 + gamma)``;
* motion, per lag: the centre's contrast there over ``A`` (the old patch's own plane, the
  same ``s``) and the largest ``|c - c_lag|`` of the ``9 x 9`` centre over ``A``; for
  ``MATCH_LAG`` = 3 also where the old contrast ``c_lag`` peaks within +-6 px of the centre
  (the distance ``|d|`` of the first largest ``3 x 3`` sum of ``c_lag``, row-major) and the normalised
  cross-correlation of the ``9 x 9`` centre of ``c`` with the ``9 x 9`` window of ``c_lag``
  around that peak (0 when either is flat). Missing history (the first frames, after a
  re-basing of the reference) gives -1.

The lag patches' residuals are formed in their 21 x 21 centre only (the plane from the full
border ring), and the match is one argmax and one dot product per candidate: every feature
is a float32 array operation over all candidates at once. Cost: ``saa bench --only
classifier`` (``docs/classifier.md``); ``tests/detect`` holds a candidate-by-candidate
reference of every feature and a test that the two agree.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

__all__ = ["FEATURES", "LAGS", "MATCH_LAG", "PATCH", "RINGS", "features", "patch_stack"]

#: Changes whenever :func:`features` computes anything differently (cached features are then recomputed).
VERSION = 4
PATCH = 40
LAGS = (1, 3)
#: The lag whose patch is searched for the best match of the centre (shift, NCC).
MATCH_LAG = 3
RINGS = (0.0, 1.5, 3.0, 5.0, 8.0, 12.0, 16.0, 20.5)
RAYS = 32
R_IN = 12
SEARCH = 6
FEATURES = (
    ("logA", "snr", "ring_excess", "reach", "area12", "steepness", "line",
     "log_score", "score_rel", "rank", "log_stat")
    + tuple(f"ring{i}" for i in range(len(RINGS) - 1))
    + ("frac_pos", "frac_neg", "elongation", "polarity", "sky_level", "sky_noise")
    + tuple(f"{k}_lag{lag}" for lag in LAGS
            for k in (("centre", "diff", "shift", "ncc") if lag == MATCH_LAG else ("centre", "diff")))
)


def _geometry() -> dict[str, NDArray]:
    h = PATCH // 2
    yy, xx = (np.mgrid[0:PATCH, 0:PATCH].astype(np.float64) - h)
    yy, xx = yy.ravel(), xx.ravel()
    rad = np.hypot(xx, yy)
    ring = np.maximum(np.abs(xx), np.abs(yy)) >= h - 3          # border ring, 3 px wide
    D = np.column_stack([np.ones(ring.sum()), xx[ring], yy[ring]])
    fit, basis = np.linalg.pinv(D).T, np.stack([np.ones(xx.size), xx, yy])   # ring -> (a0, a1, a2) -> plane
    W = np.stack([(rad >= a) & (rad < b) for a, b in zip(RINGS[:-1], RINGS[1:])]).astype(np.float64)
    ang = 2 * np.pi * np.arange(RAYS) / RAYS
    radii = np.arange(R_IN, h)
    ux, uy = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
    across = np.array([-1.0, 0.0, 1.0])[None, None, :]
    px = np.rint(ux * radii[None, :, None] - uy * across).astype(int) + h
    py = np.rint(uy * radii[None, :, None] + ux * across).astype(int) + h
    rays = np.clip(py, 0, PATCH - 1) * PATCH + np.clip(px, 0, PATCH - 1)      # (RAYS, radii, 3)
    f32 = np.float32
    box = lambda k: np.flatnonzero((np.abs(xx) <= k) & (np.abs(yy) <= k))   # row-major centre indices
    # the lag patches are used in their (2 SEARCH + 9)-px centre only; indices into that centre
    L = 2 * SEARCH + 9
    ly, lx = np.divmod(np.arange(L * L), L)
    lbox = lambda k: np.flatnonzero((np.abs(lx - L // 2) <= k) & (np.abs(ly - L // 2) <= k))
    oy, ox = np.divmod(np.arange((2 * SEARCH + 1) ** 2), 2 * SEARCH + 1)       # shift (dy, dx) + SEARCH
    wy, wx = np.divmod(np.arange(81), 9)
    win = (oy[:, None] + wy[None, :]) * L + ox[:, None] + wx[None, :]          # shift -> its 9 x 9 window
    cl = box(L // 2)
    return {"rad": rad.astype(f32), "ring": np.flatnonzero(ring), "fit": fit.astype(f32),
            "basis": basis.astype(f32), "basis_ring": basis[:, ring].astype(f32), "basis_lag": basis[:, cl].astype(f32),
            "W": (W / W.sum(1, keepdims=True)).T.astype(f32),
            "moments": np.column_stack([rad <= R_IN, np.ones(xx.size), xx, yy, xx * xx, yy * yy, xx * yy]).astype(f32),
            "c5": box(2), "c9": box(4), "c11": box(5), "lag": cl, "l5": lbox(2), "l9": lbox(4),
            "win": win, "shift": np.hypot(ox - SEARCH, oy - SEARCH).astype(f32),
            "rays": rays}


_G = _geometry()
#: Features before the motion ones.
_N_STATIC = FEATURES.index(f"centre_lag{LAGS[0]}")


def patch_stack(images: list[NDArray | None], xy: ArrayLike) -> NDArray[np.uint8]:
    """``(N, len(images), P, P)`` patches around the rounded ``xy`` in each image (all of
    one size; a ``None`` image gives zeros), edge-replicated at the border. The patches inside
    the image are one fancy index per image into its ``P x P`` sliding-window view; at the
    border, a gather through clipped indices."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    ref = next(im for im in images if im is not None)
    H, W = ref.shape[:2]
    h = PATCH // 2
    out = np.zeros((len(xy), len(images), PATCH, PATCH), np.uint8)
    c = np.rint(xy).astype(np.intp)
    x0 = np.clip(c[:, 0], 0, W - 1) - h
    y0 = np.clip(c[:, 1], 0, H - 1) - h
    inside = (x0 >= 0) & (y0 >= 0) & (x0 + PATCH <= W) & (y0 + PATCH <= H)
    have = [(j, im) for j, im in enumerate(images) if im is not None]
    if inside.all():
        for j, im in have:
            out[:, j] = sliding_window_view(im, (PATCH, PATCH))[y0, x0]
        return out
    k = np.flatnonzero(inside)
    for j, im in have:
        out[k, j] = sliding_window_view(im, (PATCH, PATCH))[y0[k], x0[k]]
    for i in np.flatnonzero(~inside):
        ix = np.ix_(np.clip(np.arange(y0[i], y0[i] + PATCH), 0, H - 1), np.clip(np.arange(x0[i], x0[i] + PATCH), 0, W - 1))
        for j, im in have:
            out[i, j] = im[ix]
    return out


def _median_rows(v: NDArray[np.float32]) -> NDArray[np.float32]:
    """``np.median(v, axis=1)``, by sorting (faster than a partition for rows this short)."""
    q = np.sort(v, axis=1)
    n = q.shape[1]
    return q[:, n // 2] if n % 2 else (q[:, n // 2 - 1] + q[:, n // 2]) * np.float32(0.5)


def _contrast(P: NDArray[np.float32]) -> tuple[NDArray[np.float32], ...]:
    """``(c, s, r_R, sigma, level)`` of flattened patches ``P`` (N, P*P) (module docstring):
    ``r_R`` the residual on the border ring."""
    g = _G
    pr = P[:, g["ring"]]
    a = pr @ g["fit"]                                     # the ring's plane (a0, a1, a2)
    rr = pr - a @ g["basis_ring"]
    sigma = np.float32(1.4826) * _median_rows(np.abs(rr - _median_rows(rr)[:, None]))
    r = P - a @ g["basis"]
    s = np.where(r[:, g["c5"]].sum(axis=1) >= 0.0, np.float32(1.0), np.float32(-1.0))
    r *= s[:, None]
    return r, s, rr, sigma, a[:, 0]


def features(stack: ArrayLike, score: ArrayLike, statistic: float) -> NDArray[np.float32]:
    """The ``(N, len(FEATURES))`` rows of a :func:`patch_stack` ``(N, 1 + len(LAGS), P, P)``
    (an all-zero lag patch: no history) with the filter's ``score`` (best first) and ``gamma``."""
    S = np.asarray(stack)
    N = S.shape[0]
    F = np.full((N, len(FEATURES)), -1.0, np.float32)
    if N == 0:
        return F
    g = _G
    c, s, rr, sigma, level = _contrast(S[:, 0].reshape(N, -1).astype(np.float32))
    A = np.maximum(c[:, g["c5"]].max(axis=1), np.float32(1.0))
    An = A[:, None]
    score = np.asarray(score, np.float64).reshape(N)
    masks = np.concatenate([c >= An / 4, c >= An / 2, c <= -An / 2]).astype(np.float32)   # high, pos, neg
    sums = masks @ g["moments"]                        # (3N, 7): in 12 px, count, moments
    F[:, 0] = np.log1p(A)
    F[:, 1] = np.minimum(A / np.maximum(sigma, 0.25), 200.0)
    F[:, 2] = np.minimum(np.abs(rr).max(axis=1) / A, 20.0)
    F[:, 3] = (masks[:N] * g["rad"]).max(axis=1) / (PATCH / 2)
    F[:, 4] = sums[:N, 0]
    C11 = c[:, g["c11"]].reshape(N, 11, 11)                       # the 9 x 9 centre and its neighbours
    gx = C11[:, 1:-1, 2:] - C11[:, 1:-1, :-2]
    gy = C11[:, 2:, 1:-1] - C11[:, :-2, 1:-1]
    F[:, 5] = np.sqrt((gx * gx + gy * gy).reshape(N, -1).max(axis=1)) / (2 * A)
    samp = np.abs(c[:, g["rays"]]).max(axis=3)                    # (N, RAYS, radii)
    F[:, 6] = _tenth(samp).max(axis=1) / A
    F[:, 7] = np.log(np.maximum(score, 1e-300))
    F[:, 8] = score / max(float(score.max()), 1e-300)
    F[:, 9] = np.arange(N)
    F[:, 10] = np.log1p(max(float(statistic), 0.0))
    j = 11
    F[:, j:j + len(RINGS) - 1] = (c @ g["W"]) / An
    j += len(RINGS) - 1
    F[:, j] = sums[N:2 * N, 1] / c.shape[1]
    F[:, j + 1] = sums[2 * N:, 1] / c.shape[1]
    F[:, j + 2] = _elongation(sums[N:2 * N, 1:])
    F[:, j + 3] = s
    F[:, j + 4] = level / 255.0
    F[:, j + 5] = sigma / 255.0
    j += 6
    F[:, j:] = _motion(c, s, A, S[:, 1:].reshape(N, len(LAGS), -1))
    return F


def _tenth(v: NDArray[np.float32]) -> NDArray[np.float32]:
    """``np.percentile(v, 10, axis=-1)`` (linear interpolation) for rows of 2 to 10 values:
    the 10th percentile lies between the two smallest, ``a + 0.1 (n - 1) (b - a)``."""
    n = v.shape[-1]
    if not 2 <= n <= 10:
        raise ValueError(f"_tenth: rows of 2 to 10 values, got {n}")
    q = np.partition(v, 1, axis=-1)
    return q[..., 0] + np.float32(0.1 * (n - 1)) * (q[..., 1] - q[..., 0])


def _elongation(mom: NDArray[np.float32]) -> NDArray[np.float64]:
    """``sqrt((l1 + 1/4) / (l2 + 1/4))`` of the second moments ``l1 >= l2`` of each mask,
    from its sums ``(m0, sx, sy, sxx, syy, sxy)``."""
    m0, sx, sy, sxx, syy, sxy = mom.astype(np.float64).T
    m = np.maximum(m0, 1.0)
    mx, my = sx / m, sy / m
    vxx, vyy, vxy = sxx / m - mx ** 2, syy / m - my ** 2, sxy / m - mx * my
    tr, det = vxx + vyy, vxx * vyy - vxy ** 2
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    return np.sqrt((tr / 2 + disc + 0.25) / (np.maximum(tr / 2 - disc, 0.0) + 0.25))


def _motion(c: NDArray[np.float32], s: NDArray[np.float32], A: NDArray[np.float32],
            old: NDArray[np.uint8]) -> NDArray[np.float32]:
    """Per lag (``old``: ``(N, len(LAGS), P*P)``), the centre ratio and centre difference, and
    for ``MATCH_LAG`` the shift of the old contrast's peak and the NCC there (module
    docstring); -1 where the lag patch is all zero (no history). Only the lag patches'
    ``(2 SEARCH + 9)``-px centre is used: their residuals are formed there alone."""
    g = _G
    N, nl = old.shape[:2]
    flat = old.reshape(N * nl, -1)
    a = flat[:, g["ring"]].astype(np.float32) @ g["fit"]                      # (N lags, 3)
    co = ((flat[:, g["lag"]].astype(np.float32) - a @ g["basis_lag"]).reshape(N, nl, -1)) * s[:, None, None]
    t = c[:, g["c9"]]
    cols = [co[:, :, g["l5"]].max(axis=2) / A[:, None], np.abs(t[:, None] - co[:, :, g["l9"]]).max(axis=2) / A[:, None]]
    m = LAGS.index(MATCH_LAG)
    L = 2 * SEARCH + 9
    C3 = co[:, m].reshape(N, L, L)
    rows = C3[:, 3:L - 5] + C3[:, 4:L - 4] + C3[:, 5:L - 3]                  # 3 x 3 sums, separably
    box = rows[:, :, 3:L - 5] + rows[:, :, 4:L - 4] + rows[:, :, 5:L - 3]
    k = box.reshape(N, -1).argmax(axis=1)                                   # the old contrast's peak
    w = np.take_along_axis(co[:, m], g["win"][k], axis=1)                  # the 9 x 9 window around it
    t = t - t.mean(axis=1, keepdims=True)
    w -= w.mean(axis=1, keepdims=True)
    den = np.sqrt((t * t).sum(axis=1) * (w * w).sum(axis=1))
    ncc = np.where(den > 0, (t * w).sum(axis=1) / np.where(den > 0, den, 1.0), 0.0)
    out = np.empty((N, len(FEATURES) - _N_STATIC), np.float32)
    j = 0
    for i, lag in enumerate(LAGS):
        out[:, j], out[:, j + 1] = cols[0][:, i], cols[1][:, i]
        if lag == MATCH_LAG:
            out[:, j + 2], out[:, j + 3] = g["shift"][k], ncc
        out[~old[:, i].any(axis=1), j:j + (4 if lag == MATCH_LAG else 2)] = -1.0
        j += 4 if lag == MATCH_LAG else 2
    return out
