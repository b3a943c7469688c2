"""The candidate classifier's inputs: patch stacks around candidate peaks and their features.

:func:`patch_stack` cuts, around each candidate (rounded to a pixel), a ``P x P`` patch
(``P = 40``, edge-replicated at the image border) from the stabilised frame and from the
frames ``LAGS`` = 1 and 3 frames ago (the same reference, so a static structure stays in
place). :func:`features` turns a stack into the rows of :data:`FEATURES`, batched over the
candidates (NumPy on ``(N, P*P)`` arrays; no loop over candidates or pixels):

* background: the least-squares plane through the patch's border ring ``R`` (3 px wide),
  residual ``r = I - b``; ``sigma = 1.4826 MAD(r_R)``; polarity ``s = sign(mean r)`` over
  the ``5 x 5`` centre, contrast ``c = s r``, amplitude ``A = max c`` over that centre (>= 1);
* the rule gate's measurements, in this patch (:mod:`saa.detect.declare`): ``A``, ``A / sigma``,
  ring excess ``max_R |r| / A``, how far ``c >= A / 4`` reaches (its largest radius over
  ``P / 2``), its area within 12 px, edge steepness (largest central-difference gradient of
  ``c`` in the ``9 x 9`` centre, over ``A``), line support (32 rays, radii 12-19 px, each
  sample the largest ``|c|`` of three across the ray, the ray's 10th percentile over
  radii; the largest ray, over ``A``);
* shape: the mean of ``c / A`` on rings of radius 0-1.5-3-5-8-12-16-20 px, the fractions of
  the patch with ``c >= A / 2`` and with ``c <= -A / 2``, the second-moment elongation of
  ``{c >= A / 2}``, ``s``, the patch's median and ``sigma`` over 255;
* the filter's evidence: ``log`` score, score over the frame's best, rank, ``log(1 + gamma)``;
* motion, per lag: the centre's contrast there over ``A`` (the old patch's own plane, the
  same ``s``), the largest ``|c - c_lag|`` of the ``9 x 9`` centre over ``A``, and the
  displacement and normalised cross-correlation of the best match of the ``9 x 9`` centre
  of ``c`` within +-6 px in ``c_lag`` (``cv2.matchTemplate``, ``TM_CCOEFF_NORMED``; a flat
  patch scores 0). Missing history (the first frames, after a
  re-basing of the reference) gives -1.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["FEATURES", "LAGS", "PATCH", "RINGS", "features", "patch_stack"]

#: Changes whenever :func:`features` computes anything differently (cached features are then recomputed).
VERSION = 2
PATCH = 40
LAGS = (1, 3)
RINGS = (0.0, 1.5, 3.0, 5.0, 8.0, 12.0, 16.0, 20.5)
RAYS = 32
R_IN = 12
SEARCH = 6
FEATURES = (
    ("logA", "snr", "ring_excess", "reach", "area12", "steepness", "line",
     "log_score", "score_rel", "rank", "log_stat")
    + tuple(f"ring{i}" for i in range(len(RINGS) - 1))
    + ("frac_pos", "frac_neg", "elongation", "polarity", "sky_level", "sky_noise")
    + tuple(f"{k}_lag{lag}" for lag in LAGS for k in ("centre", "diff", "shift", "ncc"))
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
    return {"xx": xx, "yy": yy, "rad": rad, "ring": ring, "fit": fit, "basis": basis, "W": (W / W.sum(1, keepdims=True)).T,
            "c5": (np.abs(xx) <= 2) & (np.abs(yy) <= 2), "c9": (np.abs(xx) <= 4) & (np.abs(yy) <= 4),
            "rays": rays}


_G = _geometry()


def patch_stack(images: list[NDArray | None], xy: ArrayLike) -> NDArray[np.uint8]:
    """``(N, len(images), P, P)`` patches around the rounded ``xy`` in each image (all of
    one size; a ``None`` image gives zeros), edge-replicated at the border."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    ref = next(im for im in images if im is not None)
    H, W = ref.shape[:2]
    h = PATCH // 2
    out = np.zeros((len(xy), len(images), PATCH, PATCH), np.uint8)
    c = np.rint(xy).astype(np.intp)
    cx, cy = np.clip(c[:, 0], 0, W - 1), np.clip(c[:, 1], 0, H - 1)
    for i in range(len(xy)):                # slices: a few per candidate
        x0, y0 = int(cx[i]) - h, int(cy[i]) - h
        if x0 >= 0 and y0 >= 0 and x0 + PATCH <= W and y0 + PATCH <= H:
            for j, im in enumerate(images):
                if im is not None:
                    out[i, j] = im[y0:y0 + PATCH, x0:x0 + PATCH]
            continue
        ix = np.ix_(np.clip(np.arange(y0, y0 + PATCH), 0, H - 1), np.clip(np.arange(x0, x0 + PATCH), 0, W - 1))
        for j, im in enumerate(images):
            if im is not None:
                out[i, j] = im[ix]
    return out


def _contrast(P: NDArray[np.float64], s: NDArray[np.float64] | None = None
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """``(c, s, r, sigma)`` of flattened patches ``P`` (N, P*P) (module docstring); with the
    polarity ``s`` given (a lag's patch), ``sigma`` is not needed and is None."""
    g = _G
    r = P - (P[:, g["ring"]] @ g["fit"]) @ g["basis"]
    sigma = None
    if s is None:
        rr = r[:, g["ring"]]
        sigma = 1.4826 * np.median(np.abs(rr - np.median(rr, axis=1, keepdims=True)), axis=1)
        s = np.where(r[:, g["c5"]].mean(axis=1) >= 0.0, 1.0, -1.0)
    return r * s[:, None], s, r, sigma


def features(stack: ArrayLike, score: ArrayLike, statistic: float) -> NDArray[np.float32]:
    """The ``(N, len(FEATURES))`` rows of a :func:`patch_stack` ``(N, 1 + len(LAGS), P, P)``
    (an all-zero lag patch: no history) with the filter's ``score`` (best first) and ``gamma``."""
    S = np.asarray(stack)
    N = S.shape[0]
    F = np.full((N, len(FEATURES)), -1.0)
    if N == 0:
        return F.astype(np.float32)
    g = _G
    P = S[:, 0].reshape(N, -1).astype(np.float64)
    c, s, r, sigma = _contrast(P)
    assert sigma is not None
    A = np.maximum(c[:, g["c5"]].max(axis=1), 1.0)
    An = A[:, None]
    score = np.asarray(score, np.float64).reshape(N)
    high = c >= An / 4
    F[:, 0] = np.log1p(A)
    F[:, 1] = np.minimum(A / np.maximum(sigma, 0.25), 200.0)
    F[:, 2] = np.minimum(np.abs(r[:, g["ring"]]).max(axis=1) / A, 20.0)
    F[:, 3] = np.where(high, g["rad"][None, :], 0.0).max(axis=1) / (PATCH / 2)
    F[:, 4] = (high & (g["rad"] <= R_IN)[None, :]).sum(axis=1)
    C2 = c.reshape(N, PATCH, PATCH)
    gx = np.zeros_like(C2)
    gy = np.zeros_like(C2)
    gx[:, :, 1:-1] = (C2[:, :, 2:] - C2[:, :, :-2]) / 2
    gy[:, 1:-1, :] = (C2[:, 2:, :] - C2[:, :-2, :]) / 2
    F[:, 5] = np.hypot(gx, gy).reshape(N, -1)[:, g["c9"]].max(axis=1) / A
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
    F[:, j] = pos.mean(axis=1)
    F[:, j + 1] = (c <= -An / 2).mean(axis=1)
    F[:, j + 2] = _elongation(pos)
    F[:, j + 3] = s
    F[:, j + 4] = np.median(P, axis=1) / 255.0
    F[:, j + 5] = sigma / 255.0
    j += 6
    for k in range(len(LAGS)):
        old = S[:, 1 + k].reshape(N, -1)
        have = old.any(axis=1)
        if have.any():
            F[have, j:j + 4] = _motion(c[have], s[have], A[have], old[have].astype(np.float64))
        j += 4
    return F.astype(np.float32)


def _tenth(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.percentile(v, 10, axis=-1)`` (linear) from the two smallest values only."""
    n = v.shape[-1]
    pos = 0.1 * (n - 1)
    k = int(np.floor(pos))
    part = np.partition(v, (k, k + 1) if k + 1 < n else (k,), axis=-1)
    a = part[..., k]
    if k + 1 >= n:
        return a
    b = part[..., k + 1]
    t = pos - k
    return b - (b - a) * (1.0 - t) if t >= 0.5 else a + (b - a) * t


def _elongation(mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """``sqrt((l1 + 1/4) / (l2 + 1/4))`` of the second moments ``l1 >= l2`` of each mask."""
    g = _G
    w = mask.astype(np.float64)
    m = np.maximum(w.sum(axis=1), 1.0)
    mx, my = (w @ g["xx"]) / m, (w @ g["yy"]) / m
    sxx = (w @ g["xx"] ** 2) / m - mx ** 2
    syy = (w @ g["yy"] ** 2) / m - my ** 2
    sxy = (w @ (g["xx"] * g["yy"])) / m - mx * my
    tr, det = sxx + syy, sxx * syy - sxy ** 2
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    return np.sqrt((tr / 2 + disc + 0.25) / (np.maximum(tr / 2 - disc, 0.0) + 0.25))


def _motion(c: NDArray[np.float64], s: NDArray[np.float64], A: NDArray[np.float64], old: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    """Centre ratio, centre difference, match shift and match NCC per candidate (module docstring)."""
    g = _G
    N = len(c)
    co, _, _, _ = _contrast(old, s)
    out = np.empty((N, 4))
    out[:, 0] = co[:, g["c5"]].max(axis=1) / A
    out[:, 1] = np.abs(c[:, g["c9"]] - co[:, g["c9"]]).max(axis=1) / A
    h = PATCH // 2
    C = c.reshape(N, PATCH, PATCH).astype(np.float32)
    O = co.reshape(N, PATCH, PATCH).astype(np.float32)
    for i in range(N):                          # OpenCV's NCC: a few microseconds each
        res = cv2.matchTemplate(O[i, h - 4 - SEARCH:h + 5 + SEARCH, h - 4 - SEARCH:h + 5 + SEARCH],
                                C[i, h - 4:h + 5, h - 4:h + 5], cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(res)
        ok = np.isfinite(best)
        out[i, 2] = np.hypot(bx - SEARCH, by - SEARCH) if ok else 0.0
        out[i, 3] = best if ok else 0.0
    return out
