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
    """High-pass a projection: remove its least-squares line ``l``, then ``q = (p - l) - G_sigma * (p - l)``.

    Removes the mean, sky gradients and vignetting, which would otherwise leave
    fixed patterns (not moving with the scene) that pull the correlation peak
    toward zero shift. The line goes first so that the reflecting ends of the
    Gaussian leave no bumps.
    """
    p = np.asarray(p, dtype=np.float64)
    n = len(p)
    k = np.arange(n, dtype=np.float64) - 0.5 * (n - 1)
    p = p - p.mean() - k * (float(k @ p) / float(k @ k))  # straight line first: no end effects
    if sigma_px <= 0:
        return p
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
                    *, max_shift_px: float, passes: int = 2, s0: float = 0.0,
                    w0: NDArray[np.float64] | None = None) -> tuple[float, float]:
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
        Most correlation passes; each moves the window on ``cur`` by the previous
        estimate; they stop once the estimate moves by less than 0.05 px.
    s0 : float
        Starting guess of the shift (the window of the first pass is moved by it).
    w0 : (N,) float64, optional
        ``raised_cosine(N, s0)`` when already at hand.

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
    s = float(s0)
    ncc = 0.0
    for it in range(max(1, passes)):
        if it == 0:
            w_s = window if s == 0.0 else (w0 if w0 is not None else raised_cosine(n, s))
        else:
            w_s = raised_cosine(n, s)
        s_prev = s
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
        if abs(s - s_prev) < 0.05:
            break
    return float(s), float(ncc)


@dataclass(frozen=True)
class _Proj:
    rows: list[NDArray[np.float64]]  # per vertical strip: row projection (H,)
    cols: list[NDArray[np.float64]]  # per horizontal strip: column projection (W,)
    xk: NDArray[np.float64]          # vertical strip centres (x)
    yk: NDArray[np.float64]          # horizontal strip centres (y)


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
                margin_px: float = 0.0, offset_xy: tuple[float, float] = (0.0, 0.0)) -> _Proj:
    """Detrended projections of a frame, strip by strip.

    Row projections (length H) of ``n_strips`` vertical strips and column
    projections (length W) of ``n_strips`` horizontal strips, each the mean
    across its strip. The strips leave ``margin_px`` at the outer edges and are
    moved across by ``offset_xy`` (the motion estimated so far), so that the
    same piece of scene is summed in the reference and the current frame:
    without that, scene entering and leaving across a strip's sides changes its
    projection by something that does not shift, and biases the peak.
    """
    h, w = image.shape
    ox, oy = offset_xy
    xe = np.linspace(margin_px, w - margin_px, n_strips + 1)
    ye = np.linspace(margin_px, h - margin_px, n_strips + 1)
    rows = [detrend(_range_mean(image, 1, a + ox, b + ox), detrend_sigma_px) for a, b in zip(xe[:-1], xe[1:])]
    cols = [detrend(_range_mean(image, 0, a + oy, b + oy), detrend_sigma_px) for a, b in zip(ye[:-1], ye[1:])]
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
    estimate when that differs by more than ``refine_px``.
    """

    name = "prc"

    def __init__(self, centre: tuple[float, float], *, rotation: bool = True, n_strips: int = 3,
                 max_shift_px: float = 64.0, detrend_sigma_px: float = 24.0, margin_px: float = 24.0,
                 min_ncc: float = 0.5, min_texture_snr: float = 2.0, refine_px: float = 0.3,
                 consistency_px: float = 0.5) -> None:
        self.centre = centre
        self.rotation = rotation
        self.n_strips = max(2, n_strips) if rotation else 1
        self.max_shift_px = max_shift_px
        self.detrend_sigma_px = detrend_sigma_px
        self.margin_px = margin_px
        self.min_ncc = min_ncc
        self.min_texture_snr = min_texture_snr
        self.refine_px = refine_px
        self.consistency_px = consistency_px
        self.reset()

    def reset(self) -> None:
        self._ref: _Proj | None = None
        self._ref_w: tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]] | None = None
        self._wins: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._last = (0.0, 0.0)
        self.texture = 0.0

    @property
    def has_reference(self) -> bool:
        return self._ref is not None

    def _margin(self, image: NDArray[np.uint8]) -> float:
        return float(min(self.margin_px, 0.2 * min(image.shape)))

    def set_reference(self, frame: Frame) -> bool:
        img = frame.image
        self.texture = texture_snr(img)
        p = projections(img, n_strips=self.n_strips, detrend_sigma_px=self.detrend_sigma_px,
                        margin_px=self._margin(img))
        h, w = img.shape
        wr, wc = raised_cosine(h), raised_cosine(w)
        self._ref = p
        self._wins = (wr, wc)
        self._ref_w = ([r * wr for r in p.rows], [c * wc for c in p.cols])
        self._last = (0.0, 0.0)
        return True

    def _once(self, image: NDArray[np.uint8], off: tuple[float, float]) -> Motion:
        assert self._ref is not None and self._ref_w is not None and self._wins is not None
        cur = projections(image, n_strips=self.n_strips, detrend_sigma_px=self.detrend_sigma_px,
                          margin_px=self._margin(image), offset_xy=off)
        wr, wc = self._wins
        h, w = image.shape
        wr_s, wc_s = raised_cosine(h, off[1]), raised_cosine(w, off[0])
        dy, qy, dx, qx = [], [], [], []
        for rw, r in zip(self._ref_w[0], cur.rows):
            s, q = correlate_shift(rw, r, wr, max_shift_px=self.max_shift_px, s0=off[1], w0=wr_s)
            dy.append(s)
            qy.append(q)
        for cw, c in zip(self._ref_w[1], cur.cols):
            s, q = correlate_shift(cw, c, wc, max_shift_px=self.max_shift_px, s0=off[0], w0=wc_s)
            dx.append(s)
            qx.append(q)
        dy_a, dx_a = np.asarray(dy), np.asarray(dx)
        qy_a, qx_a = np.nan_to_num(np.asarray(qy)), np.nan_to_num(np.asarray(qx))
        good_y = np.isfinite(dy_a) & (qy_a > self.min_ncc)
        good_x = np.isfinite(dx_a) & (qx_a > self.min_ncc)
        q = np.concatenate([qy_a, qx_a])
        ncc_conf = float(np.mean(np.clip((q - self.min_ncc) / (1.0 - self.min_ncc), 0.0, 1.0)))
        # drop the worst strip while the strips disagree and there is redundancy to spare
        while True:
            ny, nx = int(good_y.sum()), int(good_x.sum())
            if ny < 1 or nx < 1:
                return Motion(confidence=0.0, ok=False)
            # rotation needs two strips on one axis and one on the other; else translation only
            rot = self.rotation and max(ny, nx) >= 2
            wy = (qy_a[good_y] - self.min_ncc) ** 2
            wx = (qx_a[good_x] - self.min_ncc) ** 2
            tx, ty, th = solve_strips(dy_a[good_y], wy, self._ref.xk[good_y], dx_a[good_x], wx,
                                      self._ref.yk[good_x], self.centre, rot)
            ry = dy_a - (ty + th * (self._ref.xk - self.centre[0]))
            rx = dx_a - (tx - th * (self._ref.yk - self.centre[1]))
            res = np.abs(np.concatenate([np.where(good_y, ry, 0.0), np.where(good_x, rx, 0.0)]))
            n_eq, n_par = ny + nx, (3 if rot else 2)
            if res.max() <= self.consistency_px or n_eq <= n_par:
                break
            worst = int(np.argmax(res))
            if worst < len(good_y):
                good_y[worst] = False
            else:
                good_x[worst - len(good_y)] = False
            ncc_conf *= 0.8
        if self.rotation and n_eq <= n_par:  # nothing checks the estimate
            ncc_conf *= 0.5
        if self.rotation and not rot:
            ncc_conf *= 0.5
        tex_conf = float(np.clip((self.texture - self.min_texture_snr) / (2.0 * self.min_texture_snr), 0.0, 1.0))
        conf = ncc_conf * tex_conf
        return Motion(tx, ty, th, conf, ok=bool(conf > 0.0))

    def measure(self, frame: Frame) -> Motion:
        if self._ref is None:
            return Motion()
        off = self._last
        m = self._once(frame.image, off)
        if m.ok and max(abs(m.tx - off[0]), abs(m.ty - off[1])) > self.refine_px:
            m2 = self._once(frame.image, (m.tx, m.ty))
            m = m2 if m2.ok else m
        if not m.ok and off != (0.0, 0.0):
            m = self._once(frame.image, (0.0, 0.0))
        if m.ok:
            self._last = (m.tx, m.ty)
        return m
