"""Image projection correlation (PrC), chapter section 10.4.2.2.

A frame is summarised by 1-D signals: the *row projection* (the sum of each
row, which moves with vertical motion) and the *column projection* (the sum of
each column, horizontal motion). The shift between a frame and the reference
is the peak of the cross-correlation of their projections.

Per signal (length N, pixel k)::

    p(k)   = mean over the strip of I(k, .)                  projection
    q(k)   = p(k) - (G_sigma * p)(k)                          detrend (high-pass)
    w(k)   = 1/2 (1 - cos(2 pi (k + 1/2) / N))                raised-cosine (Hann) window
    c(tau) = sum_k w(k) q_ref(k) * w(k - s) q_cur(k + tau)    cross-correlation
    s_hat  = argmax_tau c(tau)                                sub-pixel, see below

``q_cur(k) = q_ref(k - s)`` for a scene that moved by ``s`` pixels. Windowing
the current signal with the window moved by the previous estimate ``s`` makes
the windowed current signal an exact shifted copy of the windowed reference,
so the peak is not pulled toward zero by the window (two passes). The peak is
found on the integer lags, then refined by Newton's method on the band-limited
interpolant ``c(tau) = (1/n) sum_f X_f exp(2 pi i f tau / n)`` of the zero-padded
FFT cross-spectrum ``X = conj(FFT w q_ref) FFT(w_s q_cur)``, whose maximum lies
exactly at ``s`` for a band-limited shift (no parabola bias).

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

from ..frame import Frame
from .base import Estimator, Motion, texture_snr


def raised_cosine(n: int, shift: float = 0.0) -> NDArray[np.float64]:
    """Hann window of length ``n`` moved by ``shift`` samples (zero outside).

    ``w(k) = 1/2 (1 - cos(2 pi (k - shift + 1/2) / n))`` for
    ``0 <= k - shift + 1/2 <= n``, else 0.

    Examples
    --------
    >>> w = raised_cosine(4)
    >>> np.round(w, 4)
    array([0.1464, 0.8536, 0.8536, 0.1464])
    """
    k = np.arange(n, dtype=np.float64) - shift + 0.5
    w = 0.5 * (1.0 - np.cos(2.0 * np.pi * k / n))
    w[(k < 0) | (k > n)] = 0.0
    return w


def detrend(p: NDArray[np.floating], sigma_px: float) -> NDArray[np.float64]:
    """High-pass a projection: ``p - G_sigma * p`` (reflecting ends).

    Removes the mean, sky gradients and vignetting, which do not move with the
    scene and would pull the correlation peak toward zero shift.
    """
    p = np.asarray(p, dtype=np.float64)
    if sigma_px <= 0:
        return p - p.mean()
    sm = cv2.GaussianBlur(p.reshape(1, -1), (0, 0), sigmaX=sigma_px, sigmaY=0.0,
                          borderType=cv2.BORDER_REFLECT).ravel()
    return p - sm


def _next_pow2(n: int) -> int:
    return 1 << (max(1, n) - 1).bit_length()


def _newton_peak(X: NDArray[np.complex128], n: int, tau0: float, iters: int = 4) -> float:
    """Refine the maximum of ``c(tau) = irfft(X)(tau)`` near ``tau0`` (band-limited)."""
    f = np.arange(len(X), dtype=np.float64)
    wgt = np.full(len(X), 2.0)
    wgt[0] = 1.0
    if n % 2 == 0:
        wgt[-1] = 1.0
    Xw = X * wgt
    om = 2.0 * np.pi * f / n
    tau = tau0
    for _ in range(iters):
        e = np.exp(1j * om * tau)
        d1 = -np.sum((Xw * e).imag * om)      # d/dtau Re(X e^{i om tau}) = -om Im(...)
        d2 = -np.sum((Xw * e).real * om * om)
        if d2 >= 0:  # not a maximum: keep the last estimate
            break
        step = -d1 / d2
        if abs(step) > 1.0:
            break
        tau += step
        if abs(step) < 1e-6:
            break
    return tau


def correlate_shift(ref_w: NDArray[np.float64], cur: NDArray[np.float64], window: NDArray[np.float64],
                    *, max_shift_px: float, passes: int = 2) -> tuple[float, float]:
    """Shift ``s`` with ``cur(k) ~ ref(k - s)`` from windowed ``ref_w = w * ref``.

    Parameters
    ----------
    ref_w : (N,) float64
        Detrended, windowed reference projection.
    cur : (N,) float64
        Detrended current projection (not windowed).
    window : (N,) float64
        The window that made ``ref_w`` (centred).
    max_shift_px : float
        Largest shift searched (pixels).
    passes : int
        Correlation passes; from the second on the window on ``cur`` is moved by
        the previous estimate.

    Returns
    -------
    shift : float
        Sub-pixel shift (pixels); NaN when no peak lies inside the search range.
    ncc : float
        Normalised correlation at the peak (-1..1), the quality of the match.
    """
    n = len(ref_w)
    nfft = _next_pow2(2 * n)
    R = np.conj(np.fft.rfft(ref_w, nfft))
    m = int(min(max_shift_px, n - 1))
    s = 0.0
    ncc = 0.0
    for it in range(max(1, passes)):
        w_s = window if it == 0 else raised_cosine(n, s)
        g = cur * w_s
        X = R * np.fft.rfft(g, nfft)
        c = np.fft.irfft(X, nfft)
        lags = np.concatenate([c[nfft - m:], c[: m + 1]])  # tau = -m .. m
        i = int(np.argmax(lags))
        if i == 0 or i == len(lags) - 1:
            return float("nan"), 0.0
        tau0 = i - m
        ym, y0, yp = lags[i - 1], lags[i], lags[i + 1]
        den = ym - 2.0 * y0 + yp
        frac = 0.5 * (ym - yp) / den if den < 0 else 0.0
        s = _newton_peak(X, nfft, tau0 + frac)
        norm = math.sqrt(float(np.dot(ref_w, ref_w)) * float(np.dot(g, g)))
        ncc = y0 / norm if norm > 0 else 0.0
        if abs(s) > max_shift_px:
            return float("nan"), 0.0
    return float(s), float(ncc)


@dataclass(frozen=True)
class _Proj:
    rows: list[NDArray[np.float64]]  # per vertical strip: row projection (H,)
    cols: list[NDArray[np.float64]]  # per horizontal strip: column projection (W,)
    xk: NDArray[np.float64]          # vertical strip centres (x)
    yk: NDArray[np.float64]          # horizontal strip centres (y)


def projections(image: NDArray[np.uint8], *, n_strips: int = 1,
                detrend_sigma_px: float = 24.0) -> _Proj:
    """Detrended row projections of ``n_strips`` vertical strips and column projections
    of ``n_strips`` horizontal strips (means over the strip, float64)."""
    h, w = image.shape
    xe = np.linspace(0, w, n_strips + 1).round().astype(int)
    ye = np.linspace(0, h, n_strips + 1).round().astype(int)
    rows = []
    for a, b in zip(xe[:-1], xe[1:]):
        r = cv2.reduce(image[:, a:b], 1, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel()
        rows.append(detrend(r, detrend_sigma_px))
    cols = []
    for a, b in zip(ye[:-1], ye[1:]):
        c = cv2.reduce(image[a:b, :], 0, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel()
        cols.append(detrend(c, detrend_sigma_px))
    xk = 0.5 * (xe[:-1] + xe[1:]) - 0.5
    yk = 0.5 * (ye[:-1] + ye[1:]) - 0.5
    return _Proj(rows, cols, xk, yk)


def solve_strips(dy: NDArray[np.float64], wy: NDArray[np.float64], xk: NDArray[np.float64],
                 dx: NDArray[np.float64], wx: NDArray[np.float64], yk: NDArray[np.float64],
                 centre: tuple[float, float], rotation: bool) -> tuple[float, float, float]:
    """Weighted least squares of ``dy_k = ty + theta (x_k - cx)``, ``dx_k = tx - theta (y_k - cy)``."""
    cx, cy = centre
    if not rotation:
        return (float(np.sum(wx * dx) / np.sum(wx)), float(np.sum(wy * dy) / np.sum(wy)), 0.0)
    A = np.zeros((len(dy) + len(dx), 3))
    b = np.concatenate([dy, dx])
    A[: len(dy), 1] = 1.0
    A[: len(dy), 2] = xk - cx
    A[len(dy):, 0] = 1.0
    A[len(dy):, 2] = -(yk - cy)
    sw = np.sqrt(np.concatenate([wy, wx]))
    sol, *_ = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)
    return float(sol[0]), float(sol[1]), float(sol[2])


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
    min_ncc : float
        Normalised correlation at or below which a strip counts as unmatched.
    min_texture_snr : float
        Reference structure (:func:`~saa.stabilise.base.texture_snr`) at or below
        which the scene is called featureless (confidence 0).
    """

    name = "prc"

    def __init__(self, centre: tuple[float, float], *, rotation: bool = True, n_strips: int = 2,
                 max_shift_px: float = 64.0, detrend_sigma_px: float = 24.0, min_ncc: float = 0.5,
                 min_texture_snr: float = 2.0) -> None:
        self.centre = centre
        self.rotation = rotation
        self.n_strips = max(2, n_strips) if rotation else 1
        self.max_shift_px = max_shift_px
        self.detrend_sigma_px = detrend_sigma_px
        self.min_ncc = min_ncc
        self.min_texture_snr = min_texture_snr
        self.reset()

    def reset(self) -> None:
        self._ref: _Proj | None = None
        self._ref_w: tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]] | None = None
        self._wins: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self.texture = 0.0

    @property
    def has_reference(self) -> bool:
        return self._ref is not None

    def set_reference(self, frame: Frame) -> bool:
        img = frame.image
        self.texture = texture_snr(img)
        p = projections(img, n_strips=self.n_strips, detrend_sigma_px=self.detrend_sigma_px)
        h, w = img.shape
        wr, wc = raised_cosine(h), raised_cosine(w)
        self._ref = p
        self._wins = (wr, wc)
        self._ref_w = ([r * wr for r in p.rows], [c * wc for c in p.cols])
        return True

    def measure(self, frame: Frame) -> Motion:
        if self._ref is None or self._ref_w is None or self._wins is None:
            return Motion()
        cur = projections(frame.image, n_strips=self.n_strips, detrend_sigma_px=self.detrend_sigma_px)
        wr, wc = self._wins
        dy, qy, dx, qx = [], [], [], []
        for rw, r in zip(self._ref_w[0], cur.rows):
            s, q = correlate_shift(rw, r, wr, max_shift_px=self.max_shift_px)
            dy.append(s)
            qy.append(q)
        for cw, c in zip(self._ref_w[1], cur.cols):
            s, q = correlate_shift(cw, c, wc, max_shift_px=self.max_shift_px)
            dx.append(s)
            qx.append(q)
        dy_a, dx_a = np.asarray(dy), np.asarray(dx)
        qy_a, qx_a = np.nan_to_num(np.asarray(qy)), np.nan_to_num(np.asarray(qx))
        good_y = np.isfinite(dy_a) & (qy_a > self.min_ncc)
        good_x = np.isfinite(dx_a) & (qx_a > self.min_ncc)
        need = 2 if self.rotation else 1
        ncc = float(min(qy_a.min(), qx_a.min()))
        tex_conf = float(np.clip((self.texture - self.min_texture_snr) / (2.0 * self.min_texture_snr), 0.0, 1.0))
        if good_y.sum() < need or good_x.sum() < need:
            return Motion(confidence=0.0, ok=False)
        wy = (qy_a[good_y] - self.min_ncc) ** 2
        wx = (qx_a[good_x] - self.min_ncc) ** 2
        tx, ty, th = solve_strips(dy_a[good_y], wy, self._ref.xk[good_y], dx_a[good_x], wx,
                                  self._ref.yk[good_x], self.centre, self.rotation)
        ncc_conf = float(np.clip((ncc - self.min_ncc) / (1.0 - self.min_ncc), 0.0, 1.0))
        conf = ncc_conf * tex_conf
        return Motion(tx, ty, th, conf, ok=bool(conf > 0.0))
