"""Image projection correlation (PrC), chapter section 10.4.2.2.

A frame is summarised by 1-D signals: the *row projection* (the sum of each
row, which moves with vertical motion) and the *column projection* (the sum of
each column, horizontal motion). The shift between a frame and the reference
is the peak of the cross-correlation of their projections.

Per signal (length N, pixel k)::

    p(k)   = mean over the strip of I(k, .)                  projection
    q(k)   = p(k) - (S_sigma * p)(k)                          detrend (high-pass, see detrend)
    w(k)   = 1/2 (1 - cos(2 pi (k + 1/2) / N))                raised-cosine (Hann) window
    c(tau) = sum_k w(k) q_ref(k) * w(k - s) q_cur(k + tau)    cross-correlation
    s_hat  = argmax_tau c(tau)                                sub-pixel, see below

``q_cur(k) = q_ref(k - s)`` for a scene that moved by ``s`` pixels. Windowing
the current signal with the window moved by the previous estimate ``s`` makes
the windowed current signal an exact shifted copy of the windowed reference,
so the peak is not pulled toward zero by the window (two passes). The peak is
found on the integer lags, then refined from the phase of the zero-padded FFT
cross-spectrum ``X = conj(FFT w q_ref) FFT(w_s q_cur)``: for a shifted copy
``X_f = |X_f| exp(-i w_f s)``, so ``s`` is the slope of a weighted least-squares
line through the phase (exact for a band-limited shift, no parabola bias).

Rotation (the modification the chapter cites, ref. [46]): the frame is cut into
``n`` vertical strips, each giving a row projection and hence a vertical shift
``dy_k``, and ``n`` horizontal strips giving horizontal shifts ``dx_k``. For a
small rotation ``theta`` about the centre ``(cx, cy)`` plus translation ``t``::

    dy_k = ty + theta (x_k - cx),      dx_k = tx - theta (y_k - cy)

with ``x_k``, ``y_k`` the strip centres; (tx, ty, theta) follow by weighted
least squares over the ``2n`` strip shifts.

References
----------
S. B. Balakirsky and R. Chellappa, "Performance characterization of image
stabilization algorithms", Real-Time Imaging 2(5), 1996 (projection matching).
Chapter: Lai, Ford, Mejias, O'Shea, Walker, "See and Avoid Using Onboard
Computer Vision", sec. 10.4.2.2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.frame import Frame
from .base import Estimator, Motion, texture_confidence, texture_snr


_TRIG: dict[int, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = {}


def raised_cosine(n: int, shift: float | NDArray[np.float64] = 0.0) -> NDArray[np.float64]:
    """Hann window of length ``n`` moved by ``shift`` samples (zero outside).

    ``w(k) = 1/2 (1 - cos(2 pi (k - shift + 1/2) / n))`` for
    ``0 <= k - shift + 1/2 <= n``, else 0. An array of ``K`` shifts gives ``(K, n)``.
    (Computed as ``1/2 (1 - cos a_k cos b - sin a_k sin b)`` from cached tables of
    ``a_k = 2 pi (k + 1/2) / n``, ``b = 2 pi shift / n``.)

    Examples
    --------
    >>> w = raised_cosine(4)
    >>> np.round(w, 4)
    array([0.1464, 0.8536, 0.8536, 0.1464])
    """
    if n not in _TRIG:
        a = 2.0 * np.pi * (np.arange(n, dtype=np.float64) + 0.5) / n
        _TRIG[n] = (np.cos(a), np.sin(a), np.arange(n, dtype=np.float64) + 0.5)
    ca, sa, kk = _TRIG[n]
    sh = np.asarray(shift, dtype=np.float64)
    b = (2.0 * np.pi / n) * sh[..., None]
    w = 0.5 * (1.0 - (ca * np.cos(b) + sa * np.sin(b)))
    k = kk - sh[..., None]
    w[(k < 0) | (k > n)] = 0.0
    return w


def detrend(p: NDArray[np.floating], sigma_px: float) -> NDArray[np.float64]:
    """High-pass projections: remove the least-squares line ``l``, then ``q = (p - l) - S * (p - l)``.

    ``S`` is a box filter of odd width ``b`` applied twice (a triangle, the same
    variance as a Gaussian of ``sigma_px``: ``b = round(sqrt(6 sigma^2 + 1))``),
    with reflecting ends; O(N) whatever the width. Removes the mean, sky
    gradients and vignetting, which would otherwise leave fixed patterns (not
    moving with the scene) that pull the correlation peak toward zero shift. The
    line goes first so that the reflecting ends leave no bumps. ``p`` is ``(N,)``
    or ``(K, N)`` (each row on its own).
    """
    p = np.asarray(p, dtype=np.float64)
    one = p.ndim == 1
    P = np.atleast_2d(p)
    n = P.shape[1]
    k = np.arange(n, dtype=np.float64) - 0.5 * (n - 1)
    P = P - P.mean(axis=1, keepdims=True) - np.outer(P @ k / float(k @ k), k)  # line first: no end effects
    if sigma_px > 0 and n > 2:
        b = int(round(math.sqrt(6.0 * sigma_px * sigma_px + 1.0))) | 1
        b = min(b, 2 * (n // 2) - 1)
        P = P - cv2.blur(cv2.blur(P, (b, 1), borderType=cv2.BORDER_REFLECT), (b, 1), borderType=cv2.BORDER_REFLECT)
    return P[0] if one else P


def _fast_len(n: int) -> int:
    """Smallest 2^a 3^b 5^c >= n (a fast FFT length)."""
    best = 1 << (max(1, n) - 1).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            v = p35
            while v < n:
                v *= 2
            best = min(best, v)
            p35 *= 3
        p5 *= 5
    return best


def _phase_peak(X: NDArray[np.complex128], n: int, tau0: NDArray[np.float64], iters: int = 1) -> NDArray[np.float64]:
    """Sub-pixel peaks of ``c(tau) = irfft(X)(tau)`` near the lags ``tau0`` (one per row of ``X``).

    For a shifted copy ``X_f = |X_f| exp(-i w_f s)`` (``w_f = 2 pi f / n``), so the
    phase left after removing ``tau`` is ``phi_f = -w_f (s - tau)``; the weighted
    least-squares line through it (weights ``|X_f|``, bins with ``w_f <= pi / 2`` so
    that the phase never wraps) gives ``s`` exactly for a pure shift.
    """
    nb = max(2, X.shape[1] // 2)
    om = 2.0 * np.pi * np.arange(1, nb) / n
    Xs = X[:, 1:nb]
    w = np.abs(Xs)
    den = (w * (om * om)).sum(axis=1)
    tau = np.asarray(tau0, dtype=np.float64).copy()
    ok = den > 0
    for _ in range(iters):
        phi = np.angle(Xs * np.exp(1j * om[None, :] * tau[:, None]))
        step = (w * om * phi).sum(axis=1) / np.where(ok, den, 1.0)
        tau = np.where(ok, tau - step, tau)
    return tau


def ref_spectrum(ref_w: NDArray[np.float64], max_shift_px: float) -> tuple[NDArray[np.complex128], int, NDArray[np.float64]]:
    """``(conj(FFT ref_w), nfft, ||ref_w||^2)`` for :func:`correlate_shifts` (once per reference).

    ``ref_w`` is ``(K, N)``: K windowed, detrended reference projections.
    """
    ref_w = np.atleast_2d(ref_w)
    n = ref_w.shape[1]
    m = int(min(max_shift_px, n - 1))
    nfft = _fast_len(n + m + 2)  # linear (not circular) correlation for |lag| <= m
    return np.conj(np.fft.rfft(ref_w, nfft, axis=1)), nfft, np.einsum("ij,ij->i", ref_w, ref_w)


def correlate_shifts(spectrum: tuple[NDArray[np.complex128], int, NDArray[np.float64]], cur: NDArray[np.float64],
                     *, max_shift_px: float, s0: NDArray[np.float64] | float = 0.0, passes: int = 2,
                     tol_px: float = 0.05) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Shifts ``s_i`` with ``cur_i(k) ~ ref_i(k - s_i)``, K signals at once.

    Parameters
    ----------
    spectrum : tuple
        :func:`ref_spectrum` of the windowed references ``w * ref_i``.
    cur : (K, N) float64
        Detrended current projections (not windowed).
    max_shift_px : float
        Largest shift searched (pixels).
    s0 : float or (K,) float64
        Starting guesses; the first pass windows ``cur_i`` with the window moved by them.
    passes : int
        Most passes; each moves the windows by the last estimates; they stop once
        no estimate moved by ``tol_px`` or more.

    Returns
    -------
    shift : (K,) float64
        Sub-pixel shifts (pixels); NaN where no peak lies inside the search range.
    ncc : (K,) float64
        Normalised correlation at the peak (-1..1), the quality of each match (0 for NaN).
    """
    R, nfft, e_ref = spectrum
    cur = np.atleast_2d(cur)
    k, n = cur.shape
    m = int(min(max_shift_px, n - 1))
    s = np.broadcast_to(np.asarray(s0, dtype=np.float64), (k,)).copy()
    ncc = np.zeros(k)
    bad = np.zeros(k, bool)
    for _ in range(max(1, passes)):
        g = cur * raised_cosine(n, s)
        X = R * np.fft.rfft(g, nfft, axis=1)
        s_new, ncc, bad = correlation_peak(X, g, e_ref, nfft, m, max_shift_px)
        moved = np.abs(s_new - s)
        s = np.where(bad, s, s_new)
        if not np.any(moved[~bad] >= tol_px):
            break
    return np.where(bad, np.nan, s), np.where(bad, 0.0, ncc)


def correlation_peak(X: NDArray[np.complex128], g: NDArray[np.float64], e_ref: NDArray[np.float64] | float,
                     nfft: int, m: int, limit: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                             NDArray[np.bool_]]:
    """The peak of each row's cross-correlation spectrum ``X`` (of the windowed signal ``g``
    against a reference of energy ``e_ref``), searched over lags ``-m .. m``: the sub-pixel
    shift (parabola, then the phase, :func:`_phase_peak`), the normalised correlation at it, and
    ``bad`` where the peak is on the range's edge, not finite, or beyond ``limit``."""
    rows = np.arange(len(g))
    c = np.fft.irfft(X, nfft, axis=1)
    lags = np.concatenate([c[:, nfft - m:], c[:, : m + 1]], axis=1)  # tau = -m .. m
    i = np.argmax(lags, axis=1)
    bad = (i == 0) | (i == 2 * m)
    ic = np.clip(i, 1, 2 * m - 1)
    ym, y0, yp = lags[rows, ic - 1], lags[rows, ic], lags[rows, ic + 1]
    den = ym - 2.0 * y0 + yp
    frac = np.where(den < 0, 0.5 * (ym - yp) / np.where(den < 0, den, -1.0), 0.0)
    s_new = _phase_peak(X, nfft, (ic - m) + frac)
    norm = np.sqrt(e_ref * np.einsum("ij,ij->i", g, g))
    ncc = np.where(norm > 0, y0 / np.where(norm > 0, norm, 1.0), 0.0)
    bad |= ~np.isfinite(s_new) | (np.abs(s_new) > limit)
    return s_new, ncc, bad


def correlate_shift(ref_w: NDArray[np.float64], cur: NDArray[np.float64], *, max_shift_px: float,
                    passes: int = 2, s0: float = 0.0, tol_px: float = 0.05) -> tuple[float, float]:
    """One signal: shift ``s`` with ``cur(k) ~ ref(k - s)`` from the windowed ``ref_w = w * ref``.

    See :func:`correlate_shifts`; returns ``(shift, ncc)`` as floats.
    """
    sh, q = correlate_shifts(ref_spectrum(ref_w, max_shift_px), np.asarray(cur, float)[None, :],
                             max_shift_px=max_shift_px, s0=s0, passes=passes, tol_px=tol_px)
    return float(sh[0]), float(q[0])


@dataclass(frozen=True)
class _Proj:
    rows: NDArray[np.float64]  # (n, H): row projection of each vertical strip
    cols: NDArray[np.float64]  # (n, W): column projection of each horizontal strip
    xk: NDArray[np.float64]    # vertical strip centres (x)
    yk: NDArray[np.float64]    # horizontal strip centres (y)


def _range_mean(image: NDArray[np.uint8], axis: int, a: float, b: float) -> NDArray[np.float32]:
    """Mean over the continuous index range ``[a - 1/2, b - 1/2)`` along ``axis``.

    Integer ``a``, ``b``: the mean of pixels ``a .. b-1``. Fractional: the end
    pixels count with the fraction of them inside the range (box integration),
    so a range moved by a sub-pixel shift sums the same piece of scene.
    """
    n = image.shape[axis]
    a = min(max(a, 0.0), n - 1.0)
    b = min(max(b, a + 1.0), float(n))
    i0, j0 = int(math.floor(a)), int(math.floor(b))
    f0, f1 = a - i0, b - j0
    red = 1 if axis == 1 else 0
    sl = (slice(None), slice(i0 + 1, j0)) if axis == 1 else (slice(i0 + 1, j0), slice(None))
    total = cv2.reduce(image[sl], red, cv2.REDUCE_SUM, dtype=cv2.CV_32F).ravel() if j0 > i0 + 1 else 0.0
    first = (image[:, i0] if axis == 1 else image[i0, :]).astype(np.float32)
    total = total + (1.0 - f0) * first
    if f1 > 0 and j0 < n:
        total = total + f1 * (image[:, j0] if axis == 1 else image[j0, :]).astype(np.float32)
    return np.asarray(total, dtype=np.float32) / np.float32(b - a)


def projections(image: NDArray[np.uint8], *, n_strips: int = 1, detrend_sigma_px: float = 24.0,
                margin_px: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0),
                n_strips_h: int | None = None) -> _Proj:
    """Detrended projections of a frame, strip by strip.

    Row projections (length H) of ``n_strips`` vertical strips and column
    projections (length W) of ``n_strips_h`` (default ``n_strips``) horizontal strips, each the mean
    across its strip. The strips leave ``margin_px`` at the outer edges and are
    moved across by ``offset_xy`` (the motion estimated so far), so that the
    same piece of scene is summed in the reference and the current frame:
    without that, scene entering and leaving across a strip's sides changes its
    projection by something that does not shift, and biases the peak.
    """
    h, w = image.shape
    ox, oy = offset_xy
    xe = np.linspace(margin_px, w - margin_px, n_strips + 1)
    ye = np.linspace(margin_px, h - margin_px, (n_strips if n_strips_h is None else n_strips_h) + 1)
    rows = detrend(np.stack([_range_mean(image, 1, a + ox, b + ox) for a, b in zip(xe[:-1], xe[1:])]),
                   detrend_sigma_px)
    cols = detrend(np.stack([_range_mean(image, 0, a + oy, b + oy) for a, b in zip(ye[:-1], ye[1:])]),
                   detrend_sigma_px)
    xk = 0.5 * (xe[:-1] + xe[1:]) - 0.5
    yk = 0.5 * (ye[:-1] + ye[1:]) - 0.5
    return _Proj(rows, cols, xk, yk)


def _solve_eqs(eqs: list[tuple[bool, float, float, float]], rotation: bool) -> tuple[float, float, float]:
    """Weighted least squares of strip equations ``(is_y, d, w, lever)``:
    ``d = ty + theta lever`` (row projections) or ``d = tx + theta lever`` (columns)."""
    Wx = Wy = Sxb = Sya = Sa2 = Rx = Ry = Rt = 0.0
    for is_y, d, w, lev in eqs:
        if is_y:
            Wy += w; Sya += w * lev; Ry += w * d
        else:
            Wx += w; Sxb += w * lev; Rx += w * d
        Sa2 += w * lev * lev
        Rt += w * lev * d
    if not rotation:
        return Rx / Wx, Ry / Wy, 0.0
    # normal equations [[Wx, 0, Sxb], [0, Wy, Sya], [Sxb, Sya, Sa2]] (tx, ty, th) = (Rx, Ry, Rt):
    # eliminate tx and ty
    den = Sa2 - Sxb * Sxb / Wx - Sya * Sya / Wy
    if abs(den) < 1e-12 * max(Sa2, 1e-300):
        return Rx / Wx, Ry / Wy, 0.0
    th = (Rt - Sxb * Rx / Wx - Sya * Ry / Wy) / den
    return (Rx - Sxb * th) / Wx, (Ry - Sya * th) / Wy, th


def solve_strips(dy: NDArray[np.float64], wy: NDArray[np.float64], xk: NDArray[np.float64],
                 dx: NDArray[np.float64], wx: NDArray[np.float64], yk: NDArray[np.float64],
                 centre: tuple[float, float], rotation: bool) -> tuple[float, float, float]:
    """Weighted least squares of ``dy_k = ty + theta (x_k - cx)``, ``dx_k = tx - theta (y_k - cy)``.

    The 3x3 normal equations with ``a_k = x_k - cx`` and ``b_k = -(y_k - cy)``,
    unknowns ``(tx, ty, theta)``::

        [sum wx      0         sum wx b           ] [tx]      [sum wx dx              ]
        [0           sum wy    sum wy a           ] [ty]   =  [sum wy dy              ]
        [sum wx b    sum wy a  sum wy a^2 + wx b^2] [th]      [sum wy a dy + wx b dx  ]

    solved by eliminating ``tx`` and ``ty`` (a handful of numbers: plain Python).
    """
    cx, cy = centre
    eqs = [(True, d, w, x - cx) for d, w, x in zip(np.asarray(dy, float).tolist(), np.asarray(wy, float).tolist(),
                                                    np.asarray(xk, float).tolist())]
    eqs += [(False, d, w, -(y - cy)) for d, w, y in zip(np.asarray(dx, float).tolist(),
                                                        np.asarray(wx, float).tolist(), np.asarray(yk, float).tolist())]
    return _solve_eqs(eqs, rotation)


def fit_strips(dy: NDArray[np.float64], qy: NDArray[np.float64], xk: NDArray[np.float64],
               dx: NDArray[np.float64], qx: NDArray[np.float64], yk: NDArray[np.float64],
               centre: tuple[float, float], *, rotation: bool, min_ncc: float, consistency_px: float,
               texture_conf: float) -> Motion:
    """The motion of strip shifts ``dy`` (row projections, strips at ``xk``) and ``dx`` (columns,
    strips at ``yk``) with normalised correlations ``qy``, ``qx``: :func:`solve_strips` with weights
    ``(ncc - min_ncc)^2``, dropping the worst strip while one is further than ``consistency_px``
    from the fit and more strips remain than unknowns; confidence as in :class:`PRCEstimator`.
    """
    # a handful of numbers from here on: plain Python is faster than numpy
    mn = min_ncc
    cx, cy = centre
    # equations: (is_y, shift, weight, lever) with dy = ty + theta a, dx = tx + theta b
    eqs = []
    qsum = 0.0
    for is_y, ds, qs, pos, c0, sign in ((True, dy, qy, xk, cx, 1.0), (False, dx, qx, yk, cy, -1.0)):
        for d, q, x in zip(ds.tolist(), qs.tolist(), pos.tolist()):
            q = q if q == q else 0.0  # NaN -> 0
            qsum += min(1.0, max(0.0, (q - mn) / (1.0 - mn)))
            if d == d and q > mn:
                eqs.append((is_y, d, (q - mn) ** 2, sign * (x - c0)))
    ncc_conf = qsum / (len(dy) + len(dx))
    # drop the worst strip while the strips disagree and there is redundancy to spare
    while True:
        ny = sum(1 for e in eqs if e[0])
        nx = len(eqs) - ny
        if ny < 1 or nx < 1:
            return Motion(confidence=0.0, ok=False)
        # rotation needs two strips on one axis and one on the other; else translation only
        rot = rotation and max(ny, nx) >= 2
        tx, ty, th = _solve_eqs(eqs, rot)
        res = [abs(d - ((ty if y else tx) + th * lev)) for y, d, _, lev in eqs]
        n_par = 3 if rot else 2
        worst = max(range(len(res)), key=res.__getitem__)
        if res[worst] <= consistency_px or len(eqs) <= n_par:
            break
        del eqs[worst]
        ncc_conf *= 0.8
    if rotation and len(eqs) <= n_par:  # nothing checks the estimate
        ncc_conf *= 0.5
    if rotation and not rot:
        ncc_conf *= 0.5
    conf = ncc_conf * texture_conf
    return Motion(tx, ty, th, conf, ok=bool(conf > 0.0))


class PRCEstimator(Estimator):
    """Projection-correlation motion estimate against a stored reference.

    Parameters
    ----------
    centre : (float, float)
        Rotation centre (the principal point), pixels.
    rotation : bool
        Estimate rotation from strip shifts (``n_strips`` per axis, >= 2).
    n_strips : int
        Strips per axis when ``rotation``.
    max_shift_px : float
        Search range of the correlation.
    detrend_sigma_px : float
        Gaussian scale of the high-pass applied to every projection.
    margin_px : float
        Border left out across the strips, room for them to follow the motion.
    min_ncc : float
        Normalised correlation at or below which a strip counts as unmatched.
    min_texture_snr : float
        Reference structure (:func:`~saa.stabilise.base.texture_snr`) at or below
        which the scene is called featureless (confidence 0).
    consistency_px : float
        Strip shifts further than this from the fitted motion are dropped one at a
        time (worst first) while more strips remain than unknowns.

    Notes
    -----
    Confidence: the mean over the strips of ``(ncc - min_ncc) / (1 - min_ncc)``
    (clipped to 0..1), times 0.8 per dropped strip, times 0.5 when no strip is
    left to check the fit (or rotation had to be given up), times the texture
    factor ``clip((snr - min_snr) / (2 min_snr), 0, 1)``.

    Each frame starts from the previous frame's estimate (the strips and the
    correlation windows are moved by it) and is measured again from its own
    estimate when that differs by more than ``refine_px``; a strip's window is
    moved again when its shift differs from the window's by ``window_tol_px``
    (a window off by 1 px biases the peak by about 0.01 px at 1024x768). The
    first frame after a reference is measured with tight tolerances (0.3 and
    0.05 px) since nothing is known of its motion yet.
    """

    name = "prc"

    def __init__(self, centre: tuple[float, float], *, rotation: bool = True, n_strips: int = 3,
                 n_strips_h: int | None = None,
                 max_shift_px: float = 64.0, detrend_sigma_px: float = 24.0, margin_px: float = 24.0,
                 min_ncc: float = 0.5, min_texture_snr: float = 2.0, refine_px: float = 2.0,
                 consistency_px: float = 0.5, window_tol_px: float = 1.0) -> None:
        self.centre = centre
        self.rotation = rotation
        self.n_strips = max(2, n_strips) if rotation else 1
        self.n_strips_h = self.n_strips if n_strips_h is None else (max(1, n_strips_h) if rotation else 1)
        self.max_shift_px = max_shift_px
        self.detrend_sigma_px = detrend_sigma_px
        self.margin_px = margin_px
        self.min_ncc = min_ncc
        self.min_texture_snr = min_texture_snr
        self.refine_px = refine_px
        self.consistency_px = consistency_px
        self.window_tol_px = window_tol_px
        self.reset()

    def reset(self) -> None:
        self._ref: _Proj | None = None
        self._spec: tuple[tuple[NDArray[np.complex128], int, NDArray[np.float64]], ...] | None = None
        self._last = (0.0, 0.0)
        self._cold = True
        self.texture = 0.0

    @property
    def has_reference(self) -> bool:
        return self._ref is not None

    def _margin(self, image: NDArray[np.uint8]) -> float:
        return float(min(self.margin_px, 0.2 * min(image.shape)))

    def set_reference(self, frame: Frame) -> bool:
        img = frame.image
        self.texture = texture_snr(img)
        p = projections(img, n_strips=self.n_strips, n_strips_h=self.n_strips_h, detrend_sigma_px=self.detrend_sigma_px,
                        margin_px=self._margin(img))
        h, w = img.shape
        self._ref = p
        self._spec = (ref_spectrum(p.rows * raised_cosine(h), self.max_shift_px),
                      ref_spectrum(p.cols * raised_cosine(w), self.max_shift_px))
        self._last = (0.0, 0.0)
        self._cold = True
        return True

    def _once(self, image: NDArray[np.uint8], off: tuple[float, float], tol: float) -> Motion:
        assert self._ref is not None and self._spec is not None
        cur = projections(image, n_strips=self.n_strips, n_strips_h=self.n_strips_h,
                          detrend_sigma_px=self.detrend_sigma_px,
                          margin_px=self._margin(image), offset_xy=off)
        dy_a, qy = correlate_shifts(self._spec[0], cur.rows, max_shift_px=self.max_shift_px, s0=off[1],
                                    tol_px=tol)
        dx_a, qx = correlate_shifts(self._spec[1], cur.cols, max_shift_px=self.max_shift_px, s0=off[0],
                                    tol_px=tol)
        tex_conf = texture_confidence(self.texture, self.min_texture_snr)
        return fit_strips(dy_a, qy, self._ref.xk, dx_a, qx, self._ref.yk, self.centre, rotation=self.rotation,
                          min_ncc=self.min_ncc, consistency_px=self.consistency_px, texture_conf=tex_conf)

    def measure_aligned(self, image: NDArray[np.uint8]) -> Motion:
        """Motion of an image already warped close to the reference (a small residual), measured
        from zero with the tight tolerances; the estimator's frame-to-frame state is left alone."""
        if self._ref is None:
            return Motion()
        if self.texture <= self.min_texture_snr:  # featureless: confidence 0 whatever the match
            return Motion(confidence=0.0, ok=False)
        m = self._once(image, (0.0, 0.0), 0.05)
        if m.ok and max(abs(m.tx), abs(m.ty)) > 0.3:
            m2 = self._once(image, (m.tx, m.ty), 0.05)
            m = m2 if m2.ok else m
        return m

    def measure(self, frame: Frame) -> Motion:
        if self._ref is None:
            return Motion()
        if self.texture <= self.min_texture_snr:  # featureless: confidence 0 whatever the match
            return Motion(confidence=0.0, ok=False)
        off = self._last
        cold = self._cold  # first frame after the reference: no motion known yet, be thorough
        tol, refine = (0.05, 0.3) if cold else (self.window_tol_px, self.refine_px)
        m = self._once(frame.image, off, tol)
        if m.ok and max(abs(m.tx - off[0]), abs(m.ty - off[1])) > refine:
            m2 = self._once(frame.image, (m.tx, m.ty), tol)
            m = m2 if m2.ok else m
        if not m.ok and off != (0.0, 0.0):
            m = self._once(frame.image, (0.0, 0.0), tol)
        if m.ok:
            self._last = (m.tx, m.ty)
            self._cold = False
        return m
