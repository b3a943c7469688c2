"""The candidate classifier's inputs: patch stacks around candidate peaks and their features.

:func:`patch_stack` cuts, around each candidate (rounded to a pixel), a ``P x P`` patch
(``P = 40``, edge-replicated at the image border) from the stabilised frame and from the
frames ``LAGS`` = 1 and 3 frames ago (the same reference, so a static structure stays in
place). :func:`features` turns a stack into the rows of :data:`FEATURES`, batched over the
candidates (float32 NumPy on ``(N, P*P)`` arrays; the only loop over candidates is the
template match):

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
  ``MATCH_LAG`` = 3 also the displacement and normalised cross-correlation of the best match
  of the ``9 x 9`` centre of ``c`` within +-6 px in ``c_lag`` (``cv2.matchTemplate``,
  ``TM_CCOEFF_NORMED``). Missing history (the first frames, after a re-basing of the
  reference) gives -1.

Cost (``saa bench --only classifier``): 2.2-2.6 ms of CPU at least for 32 candidates on the
loaded 2-core development VM, about a fifth of it the 32 template matches
(``docs/classifier.md``); ``tests/detect`` holds a candidate-by-candidate reference of every
feature and a test that the two agree.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["FEATURES", "LAGS", "MATCH_LAG", "PATCH", "RINGS", "features", "patch_stack"]

#: Changes whenever :func:`features` computes anything differently (cached features are then recomputed).
VERSION = 3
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
    return {"xx": xx, "yy": yy, "rad": rad.astype(f32), "ring": np.flatnonzero(ring), "fit": fit.astype(f32),
            "basis": basis.astype(f32), "W": (W / W.sum(1, keepdims=True)).T.astype(f32),
            "moments": np.column_stack([np.ones(xx.size), xx, yy, xx * xx, yy * yy, xx * yy]).astype(f32),
            "c5": box(2), "c9": box(4), "c11": box(5), "in12": np.flatnonzero(rad <= R_IN), "rays": rays}


_G = _geometry()


def patch_stack(images: list[NDArray | None], xy: ArrayLike) -> NDArray[np.uint8]:
    """``(N, len(images), P, P)`` patches around the rounded ``xy`` in each image (all of
    one size; a ``None`` image gives zeros), edge-replicated at the border. Inside the
    image a patch is a slice copy (for 32 candidates and 3 frames faster than one gather
    through index arrays); at the border, a gather through clipped indices."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    ref = next(im for im in images if im is not None)
    H, W = ref.shape[:2]
    h = PATCH // 2
    out = np.zeros((len(xy), len(images), PATCH, PATCH), np.uint8)
    c = np.rint(xy).astype(np.intp)
    x0s = (np.clip(c[:, 0], 0, W - 1) - h).tolist()
    y0s = (np.clip(c[:, 1], 0, H - 1) - h).tolist()
    have = [(j, im) for j, im in enumerate(images) if im is not None]
    for i, (x0, y0) in enumerate(zip(x0s, y0s)):
        if x0 >= 0 and y0 >= 0 and x0 + PATCH <= W and y0 + PATCH <= H:
            for j, im in have:
                out[i, j] = im[y0:y0 + PATCH, x0:x0 + PATCH]
            continue
        ix = np.ix_(np.clip(np.arange(y0, y0 + PATCH), 0, H - 1), np.clip(np.arange(x0, x0 + PATCH), 0, W - 1))
        for j, im in have:
            out[i, j] = im[ix]
    return out


def _median_rows(v: NDArray[np.float32]) -> NDArray[np.float32]:
    """``np.median(v, axis=1)``, by sorting (faster than a partition for rows this short)."""
    q = np.sort(v, axis=1)
    n = q.shape[1]
    return q[:, n // 2] if n % 2 else (q[:, n // 2 - 1] + q[:, n // 2]) * np.float32(0.5)


def _plane(P: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(r, a)``: the residual from the border ring's least-squares plane and the plane's
    coefficients ``(a0, a1, a2)`` (``a0`` its level at the centre)."""
    a = P[:, _G["ring"]] @ _G["fit"]
    return P - a @ _G["basis"], a


def _contrast(P: NDArray[np.float32]) -> tuple[NDArray[np.float32], ...]:
    """``(c, s, r, sigma, level)`` of flattened patches ``P`` (N, P*P) (module docstring)."""
    r, a = _plane(P)
    rr = r[:, _G["ring"]]
    sigma = np.float32(1.4826) * _median_rows(np.abs(rr - _median_rows(rr)[:, None]))
    s = np.where(r[:, _G["c5"]].mean(axis=1) >= 0.0, np.float32(1.0), np.float32(-1.0))
    return r * s[:, None], s, r, sigma, a[:, 0]


def features(stack: ArrayLike, score: ArrayLike, statistic: float) -> NDArray[np.float32]:
    """The ``(N, len(FEATURES))`` rows of a :func:`patch_stack` ``(N, 1 + len(LAGS), P, P)``
    (an all-zero lag patch: no history) with the filter's ``score`` (best first) and ``gamma``."""
    S = np.asarray(stack)
    N = S.shape[0]
    F = np.full((N, len(FEATURES)), -1.0, np.float32)
    if N == 0:
        return F
    g = _G
    P = S[:, 0].reshape(N, -1).astype(np.float32)
    c, s, r, sigma, level = _contrast(P)
    A = np.maximum(c[:, g["c5"]].max(axis=1), 1.0)
    An = A[:, None]
    score = np.asarray(score, np.float64).reshape(N)
    high = c >= An / 4
    F[:, 0] = np.log1p(A)
    F[:, 1] = np.minimum(A / np.maximum(sigma, 0.25), 200.0)
    F[:, 2] = np.minimum(np.abs(r[:, g["ring"]]).max(axis=1) / A, 20.0)
    F[:, 3] = (high * g["rad"]).max(axis=1) / (PATCH / 2)
    F[:, 4] = np.count_nonzero(high[:, g["in12"]], axis=1)
    C11 = c[:, g["c11"]].reshape(N, 11, 11)                       # the 9 x 9 centre and its neighbours
    gx = (C11[:, 1:-1, 2:] - C11[:, 1:-1, :-2]) / 2
    gy = (C11[:, 2:, 1:-1] - C11[:, :-2, 1:-1]) / 2
    F[:, 5] = np.sqrt((gx * gx + gy * gy).reshape(N, -1).max(axis=1)) / A
    samp = np.abs(c)[:, g["rays"]].max(axis=3)                    # (N, RAYS, radii)
    F[:, 6] = _tenth(samp).max(axis=1) / A
    F[:, 7] = np.log(np.maximum(score, 1e-300))
    F[:, 8] = score / max(float(score.max()), 1e-300)
    F[:, 9] = np.arange(N)
    F[:, 10] = np.log1p(max(float(statistic), 0.0))
    j = 11
    F[:, j:j + len(RINGS) - 1] = (c @ g["W"]) / An
    j += len(RINGS) - 1
    pos = c >= An / 2
    F[:, j] = np.count_nonzero(pos, axis=1) / c.shape[1]
    F[:, j + 1] = np.count_nonzero(c <= -An / 2, axis=1) / c.shape[1]
    F[:, j + 2] = _elongation(pos)
    F[:, j + 3] = s
    F[:, j + 4] = level / 255.0
    F[:, j + 5] = sigma / 255.0
    j += 6
    for k, lag in enumerate(LAGS):
        old = S[:, 1 + k].reshape(N, -1)
        have = old.any(axis=1)
        m = lag == MATCH_LAG
        w = 4 if m else 2
        if have.all():
            F[:, j:j + w] = _motion(c, s, A, old.astype(np.float32), m)
        elif have.any():
            F[have, j:j + w] = _motion(c[have], s[have], A[have], old[have].astype(np.float32), m)
        j += w
    return F


def _tenth(v: NDArray[np.float32]) -> NDArray[np.float32]:
    """``np.percentile(v, 10, axis=-1)`` (linear interpolation) for rows of 2 to 10 values:
    the 10th percentile lies between the two smallest, ``a + 0.1 (n - 1) (b - a)``."""
    n = v.shape[-1]
    if not 2 <= n <= 10:
        raise ValueError(f"_tenth: rows of 2 to 10 values, got {n}")
    a = v.min(axis=-1)
    at_min = v == a[..., None]
    b = np.where(at_min, np.inf, v).min(axis=-1)
    b = np.where(at_min.sum(axis=-1) >= 2, a, b)            # a repeated minimum: b = a
    return a + np.float32(0.1 * (n - 1)) * (b - a)


def _elongation(mask: NDArray[np.bool_]) -> NDArray[np.float32]:
    """``sqrt((l1 + 1/4) / (l2 + 1/4))`` of the second moments ``l1 >= l2`` of each mask."""
    m0, sx, sy, sxx, syy, sxy = (mask.astype(np.float32) @ _G["moments"]).astype(np.float64).T
    m = np.maximum(m0, 1.0)
    mx, my = sx / m, sy / m
    vxx, vyy, vxy = sxx / m - mx ** 2, syy / m - my ** 2, sxy / m - mx * my
    tr, det = vxx + vyy, vxx * vyy - vxy ** 2
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    return np.sqrt((tr / 2 + disc + 0.25) / (np.maximum(tr / 2 - disc, 0.0) + 0.25))


def _motion(c: NDArray[np.float32], s: NDArray[np.float32], A: NDArray[np.float32], old: NDArray[np.float32],
            match: bool) -> NDArray[np.float32]:
    """Centre ratio, centre difference and (``match``) match shift and NCC per candidate
    (module docstring)."""
    g = _G
    N = len(c)
    co = _plane(old)[0] * s[:, None]
    out = np.empty((N, 4 if match else 2), np.float32)
    out[:, 0] = co[:, g["c5"]].max(axis=1) / A
    out[:, 1] = np.abs(c[:, g["c9"]] - co[:, g["c9"]]).max(axis=1) / A
    if not match:
        return out
    h = PATCH // 2
    C = c.reshape(N, PATCH, PATCH)
    O = co.reshape(N, PATCH, PATCH)
    for i in range(N):                          # OpenCV's NCC: about 15 us each
        res = cv2.matchTemplate(O[i, h - 4 - SEARCH:h + 5 + SEARCH, h - 4 - SEARCH:h + 5 + SEARCH],
                                C[i, h - 4:h + 5, h - 4:h + 5], cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(res)
        ok = np.isfinite(best)
        out[i, 2] = np.hypot(bx - SEARCH, by - SEARCH) if ok else 0.0
        out[i, 3] = best if ok else 0.0
    return out
