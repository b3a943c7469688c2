"""Measurement model B of the track-before-detect filters.

The HMM filters need, for every pixel ``(i, j)``, the likelihood ratio of the morphology output
``y = Y_k(i, j)`` under "target in this pixel" versus "noise only". The default is the Gaussian
mean-shift model::

    z(i, j) = (y(i, j) - m) / sigma                      (standardised output)
    b(i, j) = p(y | target) / p(y | noise) = exp(mu z - mu^2 / 2)      (N(mu, 1) vs N(0, 1))

with ``mu`` the design SNR (default 3) and ``m``, ``sigma`` the frame's sigma-clipped mean and
standard deviation on a strided subsample (``stride_px``)::

    m_0, sigma_0 = mean(Y), std(Y)
    m_{t+1}, sigma_{t+1} = mean, std of {y : |y - m_t| <= c sigma_t}   (t = 0, 1; c = 4)

(median and MAD are not usable: a bottom-hat with the line elements is exactly 0 on more than
half of a noise-only frame). With ``scale="local"`` the pair is taken per tile of about
``tile_px`` and bilinearly interpolated, so a cloudy half of the image does not share the clear
half's scale. The morphology output of sensor noise is not Gaussian (>= 0, heavier right tail),
so ``b`` is a model: the thresholds are calibrated on target-free frames (:mod:`saa.eval.calibrate`).

The exponent is clipped::

    ln b = min(max(mu z - mu^2 / 2, -clip), llr_max)       (clip = 40, llr_max = 9)

``clip`` is a numerical guard (no float32 overflow nor exact zero; products with the belief,
>= mixing / (H W), stay far above 1.2e-38). ``llr_max`` makes the ratio robust (a censored
likelihood ratio, after Huber): one 7-sigma noise pixel would otherwise claim ``e^17`` and
dominate ``N_k``; capped at 9 (z = 4.5 for mu = 3) one pixel counts at most as a solid
4.5-sigma return, and a real target wins by persisting (effect: ``docs/evaluation.md``).

With ``matched_px > 0`` the tile-local filter first correlates ``Y`` with a Gaussian kernel matched
to a point target's image (:func:`matched_output`), so ``b`` weighs the target's energy over its
2-4 pixels rather than its peak pixel alone (``docs/clutter.md``, "Dim point targets").

This module also gives the standardised output ``Y / sigma`` used as the Viterbi filter's input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from ..core.validate import check_choice, check_range, note_allowed
from ._buffers import aligned_empty as _aligned_empty
from ._kernels import gaussian_kernel

__all__ = ["Measurement", "MeasurementConfig", "likelihood_ratio", "matched_kernel", "matched_output", "robust_scale"]

_MAD_TO_SIGMA = 1.4826
#: Floor on the noise scale, as a fraction of the frame's dynamic range, and absolute.
_SIGMA_FLOOR = 1e-6


@dataclass(frozen=True)
class MeasurementConfig:
    """Settings of the measurement model B.

    Attributes
    ----------
    model : {"gaussian"}
        The mean-shift Gaussian likelihood ratio (module docstring).
    snr : float
        ``mu``: target amplitude in the standardised morphology output.
    scale : {"global", "local"}
        One robust (median, MAD) pair per frame, or one per tile, interpolated.
    tile_px : int
        Tile side for ``scale="local"`` (pixels).
    stride_px : int
        Subsampling stride of the robust statistics (1 = every pixel).
    clip : float
        Numerical clip of the log likelihood ratio ``mu z - mu^2/2`` to ``[-clip, clip]``.
    llr_max : float
        Robust upper cap of the log likelihood ratio (module docstring).
    center : bool
        Subtract the robust location ``m`` (True) or use ``z = y / sigma``.
    clip_sigma : float
        Outlier clip ``c`` of the robust scale (in sigmas).
    sigma_floor : float
        Absolute floor on the noise scale, in the units of ``Y`` (grey levels for
        8-bit frames). Compressed video smooths the sky until the morphology output
        is exactly 0 on most pixels; without a floor the scale collapses and the
        faintest speck becomes a many-sigma event. 0.5 grey levels is above the
        quantisation noise of 8-bit frames (1/sqrt(12) = 0.29).
    matched_px : float
        ``filter="local"``: standard deviation (px) of the Gaussian kernel matched to a
        point target's image that smooths ``Y`` before the model (:func:`matched_output`);
        0: none, the model sees single pixels.
    """

    model: str = "gaussian"
    snr: float = 3.0
    scale: str = "global"
    tile_px: int = 128
    stride_px: int = 4
    clip: float = 40.0
    center: bool = True
    clip_sigma: float = 4.0
    llr_max: float = 9.0
    sigma_floor: float = 0.5
    matched_px: float = 0.0

    def __post_init__(self) -> None:
        check_choice("model", self.model, ("gaussian",))
        check_range("snr", self.snr, 0, 20, lo_open=True)
        check_choice("scale", self.scale, ("global", "local"))
        check_range("tile_px", self.tile_px, 8, 4096, integer=True)
        check_range("stride_px", self.stride_px, 1, 64, integer=True)
        check_range("clip", self.clip, 1, 80)
        check_choice("center", self.center, (True, False))
        check_range("clip_sigma", self.clip_sigma, 1.5, 100)
        check_range("llr_max", self.llr_max, 0, 80, lo_open=True)
        check_range("sigma_floor", self.sigma_floor, 0, 1e6)
        note_allowed("matched_px", "0 or in [0.3, 3]")
        check_range("matched_px", self.matched_px, 0, 3)
        if self.matched_px != 0 and not 0.3 <= self.matched_px:
            raise ConfigError(f"matched_px: must be 0 or in [0.3, 3], got {self.matched_px!r}")


def robust_scale(Y: NDArray, *, stride_px: int = 4, clip_sigma: float = 4.0,
                 iterations: int = 2) -> tuple[float, float]:
    """Sigma-clipped mean and standard deviation of ``Y[::s, ::s]``.

    Returns ``(m, sigma)``; ``sigma`` is floored at ``1e-6 * max(1, |m|)`` so a
    flat frame does not divide by zero.

    Examples
    --------
    >>> Y = np.zeros((10, 10), np.float32); Y[::2] = 2.0; Y[5, 5] = 1000.0
    >>> m, sd = robust_scale(Y, stride_px=1)      # the outlier is clipped away
    >>> round(m, 2), round(sd, 2)
    (1.01, 1.0)
    """
    sub = Y[::stride_px, ::stride_px]
    s = _aligned_empty(sub.shape)  # aligned: OpenCV's sums are then bit-reproducible
    s[...] = sub
    mean, sd = cv2.meanStdDev(s)
    m, sd = float(mean[0, 0]), float(sd[0, 0])
    for _ in range(iterations):
        if not (math.isfinite(m) and math.isfinite(sd)):
            break
        mask = cv2.inRange(s, m - clip_sigma * sd, m + clip_sigma * sd)
        if cv2.countNonZero(mask) < 2:
            break
        mean, sdv = cv2.meanStdDev(s, mask=mask)
        m, sd = float(mean[0, 0]), float(sdv[0, 0])
    return m, max(sd, _SIGMA_FLOOR * max(1.0, abs(m)))


def matched_kernel(sigma_px: float) -> NDArray[np.float32]:
    """The 1-D kernel of :func:`matched_output`: ``k(o) = exp(-o^2 / (2 s^2)) / sum``, ``|o| <= ceil(2 s)``."""
    return gaussian_kernel(2 * max(1, math.ceil(2.0 * sigma_px)) + 1, 0.0, sigma_px).astype(np.float32)


def matched_output(Y: NDArray[np.float32], sigma_px: float,
                   out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    """``Y`` correlated with the separable Gaussian ``k(a) k(b)`` of :func:`matched_kernel`
    (zero outside the image): ``Y_m(p) = sum_{a,b} k(a) k(b) Y(p + (a, b))``.

    A point target's energy is spread over 2-4 pixels (optical blur, pixel integration, the
    stabiliser's bilinear warp) in proportions set by its sub-pixel position; one pixel holds
    31 % of a centred target's light and 19 % of one on a pixel corner (PSF sigma 0.65 px).
    The kernel matched to that image sums the neighbours' evidence, so the model sees the
    target's whole energy, nearly independent of its pixel phase.

    Examples
    --------
    >>> Y = np.zeros((5, 5), np.float32); Y[2, 2] = 1.0
    >>> m = matched_output(Y, 0.7)
    >>> round(float(m.sum()), 6), bool(m[2, 2] == m.max())
    (1.0, True)
    """
    k = matched_kernel(sigma_px)
    return cv2.sepFilter2D(Y, cv2.CV_32F, k, k, dst=out, borderType=cv2.BORDER_CONSTANT)


def _local_maps(Y: NDArray, tile_px: int, stride_px: int, clip_sigma: float) -> tuple[NDArray, NDArray]:
    """Per-tile median and scale, bilinearly interpolated to (H, W) float32 maps."""
    H, W = Y.shape
    ty = max(1, int(round(H / tile_px)))
    tx = max(1, int(round(W / tile_px)))
    med = np.empty((ty, tx), np.float32)
    sig = np.empty((ty, tx), np.float32)
    ys = np.linspace(0, H, ty + 1).astype(int)
    xs = np.linspace(0, W, tx + 1).astype(int)
    for a in range(ty):
        for b in range(tx):
            m, s = robust_scale(Y[ys[a]:ys[a + 1], xs[b]:xs[b + 1]], stride_px=stride_px,
                                clip_sigma=clip_sigma)
            med[a, b], sig[a, b] = m, s
    # Tile centres map to pixel centres; INTER_LINEAR resize does exactly this.
    med_map = cv2.resize(med, (W, H), interpolation=cv2.INTER_LINEAR)
    sig_map = cv2.resize(sig, (W, H), interpolation=cv2.INTER_LINEAR)
    return med_map, sig_map


def likelihood_ratio(
    Y: NDArray,
    *,
    snr: float = 3.0,
    scale: str = "global",
    tile_px: int = 128,
    stride_px: int = 4,
    clip: float = 40.0,
    center: bool = True,
    clip_sigma: float = 4.0,
    llr_max: float = 9.0,
    sigma_floor: float = 0.0,
    out: NDArray[np.float32] | None = None,
) -> tuple[NDArray[np.float32], float]:
    """Per-pixel likelihood ratio ``b = exp(clip(mu z - mu^2/2, -clip, llr_max))``.

    Parameters
    ----------
    Y : (H, W) float32
        Morphology output (>= 0, target bright).
    snr : float
        ``mu``, the target amplitude in noise standard deviations.
    scale : {"global", "local"}
        Robust scale per frame or per tile (see module docstring).
    tile_px, stride_px, clip, center, clip_sigma, llr_max, sigma_floor
        As :class:`MeasurementConfig`.
    out : (H, W) float32, optional
        Buffer to write into.

    Returns
    -------
    b : (H, W) float32, > 0
        Likelihood ratio per pixel.
    sigma : float
        The frame's global robust scale (median of the local ones for "local").

    Raises
    ------
    ValueError
        When ``Y`` contains inf. A NaN pixel gives NaN in ``b`` (the filters
        detect it in ``N_k`` and raise).

    Examples
    --------
    >>> Y = np.zeros((4, 4), np.float32); Y[::2] = 1.0   # mean 0.5, std 0.5
    >>> b, s = likelihood_ratio(Y, snr=2.0, stride_px=1)
    >>> s, round(float(b[0, 0]), 4)                      # z = 1: exp(2 - 2) = 1
    (0.5, 1.0)
    """
    Y = np.asarray(Y)
    if Y.dtype != np.float32:
        Y = Y.astype(np.float32)
    if out is None:
        out = np.empty(Y.shape, np.float32)
    ymin, ymax, _, _ = cv2.minMaxLoc(Y)  # skips NaN, which propagates into b instead
    if not (math.isfinite(ymin) and math.isfinite(ymax)):
        raise ValueError("Y contains NaN or inf")
    mu = float(snr)
    hi = min(float(clip), float(llr_max))
    need_hi = need_lo = True
    if scale == "global":
        m, sigma = robust_scale(Y, stride_px=stride_px, clip_sigma=clip_sigma)
        sigma = max(sigma, float(sigma_floor))
        if not center:
            m = 0.0
        # mu*z - mu^2/2 = (mu/sigma) * Y + (-mu*m/sigma - mu^2/2)
        a = mu / sigma
        c = -mu * m / sigma - 0.5 * mu * mu
        cv2.addWeighted(Y, a, Y, 0.0, c, dst=out)
        # the exponent is affine in Y: skip a clipping pass when it cannot bind
        need_hi = a * ymax + c > hi
        need_lo = a * ymin + c < -clip
    else:
        med_map, sig_map = _local_maps(Y, tile_px, stride_px, clip_sigma)
        if sigma_floor > 0:
            cv2.max(sig_map, float(sigma_floor), dst=sig_map)
        if not center:
            med_map[...] = 0.0
        cv2.subtract(Y, med_map, dst=out)
        cv2.divide(out, sig_map, dst=out, scale=mu)
        cv2.subtract(out, 0.5 * mu * mu, dst=out)
        sigma = float(np.median(sig_map[::stride_px, ::stride_px]))
    if need_hi:
        cv2.min(out, hi, dst=out)
    if need_lo:
        cv2.max(out, -clip, dst=out)
    cv2.exp(out, dst=out)
    return out, sigma


class Measurement:
    """Configured measurement model with a preallocated output buffer."""

    def __init__(self, cfg: MeasurementConfig | None = None) -> None:
        self.cfg = cfg or MeasurementConfig()
        self._buf: NDArray[np.float32] | None = None
        self.sigma = float("nan")

    def __call__(self, Y: NDArray[np.float32]) -> NDArray[np.float32]:
        """``b`` for this frame; the buffer is reused on the next call (copy to keep)."""
        if self._buf is None or self._buf.shape != Y.shape:
            self._buf = np.empty(Y.shape, np.float32)
        c = self.cfg
        b, self.sigma = likelihood_ratio(
            Y, snr=c.snr, scale=c.scale, tile_px=c.tile_px, stride_px=c.stride_px,
            clip=c.clip, center=c.center, clip_sigma=c.clip_sigma, llr_max=c.llr_max,
            sigma_floor=c.sigma_floor, out=self._buf)
        return b
