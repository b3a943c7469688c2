"""Projection correlation under the rotation model, on a reduced, pre-aligned frame.

The frame is reduced ``level`` times by 2 (2x2 area mean, :func:`decimate`: ``d = 2^level``), the
small image warped by the rotation estimated so far (``S H S^-1``, ``H = K R^T K^-1``,
:func:`small_homography`) and its strip projections correlated with the reference's, as
:mod:`.prc` does on the full frame (whole-pixel strips, detrend, Hann window, integer peak,
parabola, phase slope; :class:`ProjectionOperator`, :func:`lag_shifts`), and fitted by
:func:`saa.stabilise.prc.fit_strips`. The rigid residual ``(d t_s, theta)`` of the small image
becomes the rotation ``R <- R rotation_from_rigid(d t_s, theta)``; the frame is measured again
(at most ``passes`` times) while a pass moves the estimate by ``tol_px`` or more. The start is the
previous frame's rotation, or in ``auto`` the verified IMU's (:class:`~saa.stabilise.Stabiliser`),
so that a pass only sees a residual of a fraction of a pixel, which projections measure well
(roll and perspective of a large motion smear them).

Why reduce: the warp that pre-aligns is the cost of the full-frame method (one full-frame
``cv2.warpPerspective`` per pass, ``prc_level = 0``); on the half frame it costs a quarter,
and the projections, FFTs and strips shrink with it. The price is accuracy: shifts are
measured in small pixels (``d`` full pixels each), so errors that are fixed in small pixels
(interpolation of the warp, aliasing of the reduction) grow with ``d``. On the walk flight of
``saa stabilisation`` (RMS over the whole frame): about 0.06 px on the full frame, 0.08 px at
level 1 (the default), 0.14 px at level 2 (docs/stabilisation.md).

Pixel centres: area reduction by 2 averages full pixels ``2i, 2i + 1``, so small pixel ``x_s``
is centred on ``x = d (x_s + 1/2) - 1/2``.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.frame import Frame
from .base import Estimator, Motion, texture_confidence, texture_snr
from .prc import _fast_len, correlation_peak, detrend, fit_strips, raised_cosine
from .rotation import rigid_of_rotation, rotation_from_rigid, rotvec

_EYE = np.eye(3)


def decimate(image: NDArray[np.uint8], level: int) -> NDArray[np.uint8]:
    """The image reduced ``level`` times by 2 (2x2 area mean, rounded; an odd last row or
    column is left out): ``out[i, j] = (sum of the 2x2 block + 2) // 4`` per level."""
    out = image
    for _ in range(level):
        h, w = out.shape
        out = cv2.resize(out[: h - h % 2, : w - w % 2], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return out


def small_homography(H: NDArray[np.float64], d: int) -> NDArray[np.float64]:
    """``S H S^-1``: the full-resolution map ``H`` in the pixels of the image reduced by ``d``
    (``x_s = (x + 1/2) / d - 1/2``)."""
    c = 0.5 / d - 0.5
    S = np.array([[1.0 / d, 0.0, c], [0.0, 1.0 / d, c], [0.0, 0.0, 1.0]])
    Si = np.array([[float(d), 0.0, -c * d], [0.0, float(d), -c * d], [0.0, 0.0, 1.0]])
    Hs = S @ H @ Si
    return Hs / Hs[2, 2]


def strip_edges(n_px: int, n: int, margin_px: float) -> NDArray[np.int64]:
    """``n + 1`` whole-pixel edges of ``n`` strips of (nearly) equal width, ``margin_px`` from the ends."""
    return np.rint(np.linspace(margin_px, n_px - margin_px, n + 1)).astype(np.int64)


class ProjectionOperator:
    """Detrended strip projections of an ``(h, w)`` image (:func:`saa.stabilise.prc.projections` on
    whole-pixel strips, without strip offsets: the image is already aligned).

    Row projections of the vertical strips between ``xe`` (``rows[k, y]``: the mean of
    ``I[y, xe[k]:xe[k + 1]]``) and column projections of the horizontal strips between ``ye``,
    each detrended (:func:`saa.stabilise.prc.detrend`). ``xk``, ``yk``: strip centres.
    """

    def __init__(self, shape: tuple[int, int], n_strips: int, n_strips_h: int, margin_px: float,
                 detrend_sigma_px: float) -> None:
        self.shape = shape
        h, w = shape
        self.xe = strip_edges(w, n_strips, margin_px)
        self.ye = strip_edges(h, n_strips_h, margin_px)
        self.xk = 0.5 * (self.xe[:-1] + self.xe[1:]) - 0.5
        self.yk = 0.5 * (self.ye[:-1] + self.ye[1:]) - 0.5
        self.sigma = detrend_sigma_px
        self._xs = [(int(a), int(b)) for a, b in zip(self.xe[:-1], self.xe[1:])]
        self._ys = [(int(a), int(b)) for a, b in zip(self.ye[:-1], self.ye[1:])]
        self._inv_w = (1.0 / np.diff(self.xe))[:, None]
        self._inv_h = (1.0 / np.diff(self.ye))[:, None]

    def __call__(self, image: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(rows ``(n, h)``, cols ``(n_h, w)``): detrended projections, one per row."""
        rows = np.stack([cv2.reduce(image[:, a:b], 1, cv2.REDUCE_SUM, dtype=cv2.CV_32F).ravel()
                         for a, b in self._xs]) * self._inv_w
        cols = np.stack([cv2.reduce(image[a:b], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32F).ravel()
                         for a, b in self._ys]) * self._inv_h
        return detrend(rows, self.sigma), detrend(cols, self.sigma)


def windows(lengths: list[int], shifts: NDArray[np.float64], nfft: int) -> NDArray[np.float64]:
    """``(K, nfft)``: row ``i`` the Hann window of length ``lengths[i]`` moved by ``shifts[i]``
    (:func:`saa.stabilise.prc.raised_cosine`), zero beyond its length."""
    out = np.zeros((len(lengths), nfft))
    i = 0
    for n in sorted(set(lengths), key=lengths.index):
        j = i + lengths.count(n)
        out[i:j, :n] = raised_cosine(n, shifts[i:j])
        i = j
    return out


def lag_shifts(ref_spec: NDArray[np.complex128], e_ref: NDArray[np.float64], cur: NDArray[np.float64],
               lengths: list[int], nfft: int, m: int, *, passes: int = 2, tol: float = 0.02,
               w0: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Shifts ``s_i`` with ``cur_i(k) ~ ref_i(k - s_i)`` and their normalised correlations.

    ``cur`` ``(K, nfft)``: detrended signals of ``lengths[i]`` samples, zero-padded;
    ``ref_spec = conj(rfft(w ref, nfft))`` and ``e_ref = |w ref|^2`` of the windowed references.
    Per pass: ``g = w_s cur`` (the windows moved by the last shifts, first by 0), the integer peak
    of the linear cross-correlation over lags ``-m .. m``, a parabola through it, then the phase
    slope (:func:`saa.stabilise.prc._phase_peak`); a second pass when a shift moved by ``tol``
    or more (the algorithm of :func:`saa.stabilise.prc.correlate_shifts`, all signals in one batch).
    ``w0``: the unmoved windows (``windows(lengths, 0, nfft)``), when the caller keeps them.
    NaN (ncc 0) where the peak is on the edge of the range.
    """
    k = len(cur)
    s = np.zeros(k)
    bad = np.zeros(k, bool)
    ncc = np.zeros(k)
    for p in range(max(1, passes)):
        g = cur * (w0 if p == 0 and w0 is not None else windows(lengths, s, nfft))
        X = ref_spec * np.fft.rfft(g, axis=1)
        s_new, ncc, bad = correlation_peak(X, g, e_ref, nfft, m, m)
        moved = np.abs(s_new - s)
        s = np.where(bad, s, s_new)
        if not np.any(moved[~bad] >= tol):
            break
    return np.where(bad, np.nan, s), np.where(bad, 0.0, ncc)


class AlignedPRC(Estimator):
    """Projection correlation of the reduced frame, pre-aligned by a rotation (module docstring).

    Parameters
    ----------
    K : (3, 3) float64
        Camera intrinsics (full resolution).
    level : int
        Reductions by 2 before measuring (``d = 2^level``).
    n_strips, max_shift_px, detrend_sigma_px, margin_px, min_ncc, min_texture_snr, consistency_px
        As :class:`saa.stabilise.prc.PRCEstimator`, in full-resolution pixels.
    passes : int
        Most warps and measurements per frame.
    tol_px : float
        Another pass follows while the estimate moved by this much or more from the rotation the
        pass started from (full-resolution px at the principal point). The strip fit reads a
        residual rotation ``a`` as the shift ``f a (1 + var(x) / f^2)`` (the perspective across
        a Hann-weighted strip, ``var(x) = 0.033 W^2``): about 3 % too large at 51 deg, so a pass
        that moved the estimate by under 1 px leaves a few hundredths of a pixel.
    """

    name = "prc"

    def __init__(self, K: NDArray[np.float64], *, level: int = 2, n_strips: int = 3, max_shift_px: float = 64.0,
                 detrend_sigma_px: float = 24.0, margin_px: float = 24.0, min_ncc: float = 0.5,
                 min_texture_snr: float = 2.0, consistency_px: float = 0.5, passes: int = 2,
                 tol_px: float = 1.0) -> None:
        self.K = np.asarray(K, dtype=np.float64)
        self.Kinv = np.linalg.inv(self.K)
        self.level = level
        self.d = 2 ** level
        self.n_strips = max(2, n_strips)
        self.max_shift_px = max_shift_px
        self.detrend_sigma_px = detrend_sigma_px
        self.margin_px = margin_px
        self.min_ncc = min_ncc
        self.min_texture_snr = min_texture_snr
        self.consistency_px = consistency_px
        self.passes = passes
        self.tol_px = tol_px
        self._op: ProjectionOperator | None = None
        self.reset()

    def reset(self) -> None:
        self._spec: NDArray[np.complex128] | None = None
        self.texture = 0.0
        self.passes_used = 0

    @property
    def has_reference(self) -> bool:
        return self._spec is not None

    def _operator(self, shape: tuple[int, int]) -> ProjectionOperator:
        if self._op is None or self._op.shape != shape:
            h, w = shape
            d = self.d
            self._m = int(min(max(1.0, self.max_shift_px / d), min(h, w) - 1))
            self._nfft = _fast_len(max(h, w) + self._m + 2)
            self._op = ProjectionOperator(shape, self.n_strips, self.n_strips,
                                          float(min(self.margin_px / d, 0.2 * min(h, w))), self.detrend_sigma_px / d)
            self._lengths = [h] * self.n_strips + [w] * self.n_strips
            cs = ((self.K[0, 2] + 0.5) / d - 0.5, (self.K[1, 2] + 0.5) / d - 0.5)
            self._centre_s = cs
        return self._op

    def _projections(self, small: NDArray[np.uint8]) -> NDArray[np.float64]:
        rows, cols = self._operator(small.shape)(small)
        out = np.zeros((len(rows) + len(cols), self._nfft))
        out[: len(rows), : rows.shape[1]] = rows
        out[len(rows):, : cols.shape[1]] = cols
        return out

    def set_reference(self, frame: Frame) -> bool:
        self.texture = texture_snr(frame.image)
        q = self._projections(decimate(frame.image, self.level))
        self._w0 = windows(self._lengths, np.zeros(len(q)), self._nfft)
        g = q * self._w0
        self._spec = np.conj(np.fft.rfft(g, axis=1))
        self._e_ref = np.einsum("ij,ij->i", g, g)
        return True

    def _once(self, small: NDArray[np.uint8], tex_conf: float) -> Motion:
        assert self._spec is not None and self._op is not None
        # the windows move only for a shift of half a small pixel or more: below, the bias of a centred
        # Hann window is under 0.001 px per px of shift (tests/stabilise/test_prc_aligned.py)
        s, q = lag_shifts(self._spec, self._e_ref, self._projections(small), self._lengths, self._nfft, self._m,
                          tol=0.5, w0=self._w0)
        n = self.n_strips
        m = fit_strips(s[:n], q[:n], self._op.xk, s[n:], q[n:], self._op.yk, self._centre_s, rotation=True,
                       min_ncc=self.min_ncc, consistency_px=self.consistency_px / self.d, texture_conf=tex_conf)
        return Motion(m.tx * self.d, m.ty * self.d, m.theta, m.confidence, m.ok) if m.ok else m

    def _small_map(self, R: NDArray[np.float64]) -> NDArray[np.float64]:
        """``S K R^T K^-1 S^-1``, the raw -> reference map of ``R`` on the small image."""
        return small_homography(self.K @ R.T @ self.Kinv, self.d)

    def measure_rotation(self, image: NDArray[np.uint8], R0: NDArray[np.float64]) -> Motion:
        """Rotation ``R`` (``Motion.R``, reference -> raw) of a full-resolution frame, starting from ``R0``."""
        self.passes_used = 0
        if self._spec is None:
            return Motion()
        tex_conf = texture_confidence(self.texture, self.min_texture_snr)
        if tex_conf <= 0.0:  # featureless: the measurement could not be trusted anyway
            return Motion(confidence=0.0, ok=False)
        small = decimate(image, self.level)
        hw = small.shape[::-1]
        R = R0
        m = Motion(confidence=0.0, ok=False)
        f = self.K[0, 0]
        for k in range(self.passes):
            H = self._small_map(R)
            aligned = small if np.array_equal(R, _EYE) else cv2.warpPerspective(
                small, H, hw, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            mk = self._once(aligned, tex_conf)
            self.passes_used = k + 1
            if not mk.ok:
                if k == 0:
                    return mk
                break
            m = mk
            R_new = R @ rotation_from_rigid(mk.tx, mk.ty, mk.theta, self.K)  # raw = R (aligned), aligned = Rm (ref)
            moved = f * float(np.linalg.norm(rotvec(R.T @ R_new)))
            R = R_new
            if moved < self.tol_px:
                break
        tx, ty, th = rigid_of_rotation(R, self.K)
        return Motion(tx, ty, th, m.confidence, True, R=R)

    def measure(self, frame: Frame) -> Motion:
        return self.measure_rotation(frame.image, np.eye(3))
