"""Censored cell-averaging CFAR of the clutter front end: ``z = m Y / max(s, s_floor)``.

The scale of ``Y`` is the root mean square over a ``W x W`` window minus a ``G x G`` guard
square around the cell (so the target does not set its own scale), over clear-sky pixels
only (censoring: cloud pixels do not inflate the scale of the clear sky beside them)::

    S_W(f)  = sum of f over the W x W window          (box filter)
    s^2(p)  = (S_W(m Y^2) - S_G(m Y^2)) / (S_W(m) - S_G(m))
    s(p)    = max(s(p), s_floor),   s_floor = floor_fraction * (global clear-sky RMS)
    z(p)    = m(p) Y(p) / s(p)

On clear sky ``z`` has unit root mean square whatever the noise level, so a fixed
measurement model applies (:mod:`saa.tbd.local`). The windows are evaluated on ``Y``
reduced by ``cfar_decimate`` (area average) and interpolated back. The front end computes
the gain ``g = m / max(s, s_floor)`` (:func:`cfar_gain`), so that ``z = g Y`` and the gates
``m`` of one frame can serve the next ones (:class:`saa.enhance.clutter.ClutterFilter`).

References: Finn & Johnson, RCA Review 1968 (cell-averaging CFAR); Rohling, IEEE TAES 1983
(censoring, guard cells).
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ...core.threads import in_two
from ...core.validate import as_float32
from .config import ClutterConfig

__all__ = ["cfar_gain", "cfar_normalise"]


def _ring_mean(f: NDArray[np.float32], window: int, guard: int,
               border: int = cv2.BORDER_CONSTANT) -> NDArray[np.float32]:
    """Sum of ``f`` over the ``window`` square minus the ``guard`` square (zero padded)."""
    kw = (window, window)
    kg = (guard, guard)
    sw = cv2.boxFilter(f, cv2.CV_32F, kw, normalize=False, borderType=border)
    sg = cv2.boxFilter(f, cv2.CV_32F, kg, normalize=False, borderType=border)
    return cv2.subtract(sw, sg)


def _cfar_windows(window_px: int, guard_px: int, d: int) -> tuple[int, int]:
    """The CFAR window and guard sides ``(wd, gd)`` (odd) on the grid reduced ``d`` times."""
    wd = max(3, (window_px // d) | 1)
    gd = max(1, (guard_px // d) | 1)
    return wd, (wd - 2 if gd >= wd else gd)


def cfar_gain(Y: NDArray, mask: NDArray | None = None, *, window_px: int = 33,
              guard_px: int = 9, decimate: int = 2, floor_fraction: float = 0.5
              ) -> NDArray[np.float32]:
    """The gain ``g = m / max(s, s_floor)`` of the censored CFAR, so that ``z = g Y``
    (:func:`cfar_normalise`; module docstring). Same parameters; ``window_px = 0``:
    ``g = m / s_global``."""
    Y = as_float32(Y, name="Y")
    H, W = Y.shape
    m = np.ones_like(Y) if mask is None else as_float32(mask, name="mask")
    if m.shape != Y.shape:
        raise ValueError(f"mask shape {m.shape} differs from Y shape {Y.shape}")
    Y2 = cv2.multiply(cv2.multiply(Y, m), Y)  # m Y^2 (m is 0/1 or a weight)
    if window_px == 0:
        tot_m = float(cv2.sumElems(m)[0])
        g_rms = float(np.sqrt(cv2.sumElems(Y2)[0] / tot_m)) if tot_m > 0 else 0.0
        return cv2.multiply(m, 1.0 / max(g_rms, 1e-6))
    d = max(1, int(decimate))
    if d > 1 and min(H, W) >= 4 * d:
        size = (max(1, W // d), max(1, H // d))
        y2s = cv2.resize(Y2, size, interpolation=cv2.INTER_AREA)
        ms = cv2.resize(m, size, interpolation=cv2.INTER_AREA)
        wd, gd = _cfar_windows(window_px, guard_px, d)
    else:
        y2s, ms, wd, gd = Y2, m, window_px, guard_px
    tot_m = float(cv2.sumElems(ms)[0])
    g_rms = float(np.sqrt(cv2.sumElems(y2s)[0] / tot_m)) if tot_m > 0 else 0.0
    floor = max(floor_fraction * g_rms, 1e-6)
    num = _ring_mean(y2s, wd, gd)
    den = _ring_mean(ms, wd, gd)
    cv2.max(den, 1e-3 * (wd * wd - gd * gd), dst=den)
    var = cv2.divide(num, den)
    cv2.max(var, floor * floor, dst=var)
    inv = cv2.pow(var, -0.5)
    if inv.shape != Y.shape:
        inv = cv2.resize(inv, (W, H), interpolation=cv2.INTER_LINEAR)
    return cv2.multiply(inv, m)


def cfar_normalise(Y: NDArray, mask: NDArray | None = None, *, window_px: int = 33,
                   guard_px: int = 9, decimate: int = 2, floor_fraction: float = 0.5
                   ) -> NDArray[np.float32]:
    """Censored cell-averaging CFAR: ``z = m Y / max(s, s_floor)`` (module docstring).

    Parameters
    ----------
    Y : (H, W) float
        Morphology output (not modified).
    mask : (H, W) float or None
        Clear-sky mask ``m`` (1 keep, 0 clutter); None keeps every pixel.
    window_px, guard_px : int
        Odd window and guard sides (full-res pixels); ``window_px = 0``: one
        global scale (the RMS of ``Y`` over the mask).
    decimate : int
        The ring sums are evaluated on area-reduced images (factor), then
        resized back bilinearly.
    floor_fraction : float
        ``s_floor = floor_fraction * sqrt(sum m Y^2 / sum m)``.

    Returns
    -------
    (H, W) float32, >= 0: ``Y`` times :func:`cfar_gain`

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> Y = np.abs(rng.normal(0, 2.0, (128, 128))).astype(np.float32)
    >>> z = cfar_normalise(Y, window_px=33, guard_px=9, decimate=1)
    >>> round(float(np.sqrt(np.mean(z[40:88, 40:88] ** 2))), 1)         # unit RMS
    1.0
    """
    g = cfar_gain(Y, mask, window_px=window_px, guard_px=guard_px, decimate=decimate,
                  floor_fraction=floor_fraction)
    return cv2.multiply(as_float32(Y, name="Y"), g, dst=g)


@dataclass(frozen=True)
class _Mask:
    """The gates of one level (edge, texture, border): ``m`` at half resolution with its
    quarter-resolution area average ``ms`` (``half``: the fast path of :func:`_gain_half` and
    :func:`_z_half`, made by :func:`saa.enhance.clutter.gates._level_mask`), or ``m`` at full
    resolution (the generic path). On the fast path also what the CFAR needs of the gates
    alone, made once per gate update: the clear-sky count ``tot_m = sum ms`` and the ring
    count ``den = max(ring(ms), 1e-3 (wd^2 - gd^2))``; and, made on first use, the (H/2, W)
    widening ``mh`` of ``m`` (:func:`_gain_half`) and its full-resolution 0/255 form ``m8``
    (:func:`_z_half`)."""

    half: bool
    m: NDArray[np.float32]
    ms: NDArray[np.float32] | None = None
    tot_m: float = 0.0
    den: NDArray[np.float32] | None = None

    @functools.cached_property
    def mh(self) -> NDArray[np.float32]:
        """``m`` widened to the full width (each value repeated over its 2 columns)."""
        h2, w2 = self.m.shape
        return cv2.resize(self.m, (2 * w2, h2), interpolation=cv2.INTER_NEAREST)

    @functools.cached_property
    def m8(self) -> NDArray[np.uint8]:
        """``255 m`` at full resolution, uint8 (each value repeated over its 2x2 block)."""
        h2, w2 = self.m.shape
        return cv2.resize(cv2.compare(self.m, 0.0, cv2.CMP_GT), (2 * w2, 2 * h2),
                          interpolation=cv2.INTER_NEAREST)


def _level_cfar(Y: NDArray, mask: _Mask, c: ClutterConfig, buf: dict | None,
                pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The gain ``g = m / max(s, s_floor)`` of one level given its gates (``z = g Y``)."""
    if not mask.half:
        return cfar_gain(Y, mask.m, window_px=c.cfar_window_px, guard_px=c.cfar_guard_px,
                         decimate=c.cfar_decimate, floor_fraction=c.floor_fraction)
    return _gain_half(Y, mask, c, buf, pool)


def _buffer(buf: dict, name: str, shape: tuple[int, ...], dtype: type) -> NDArray:
    """The scratch array ``buf[name]`` of that shape and dtype (made when missing or stale)."""
    a = buf.get(name)
    if a is None or a.shape != shape or a.dtype != dtype:
        a = buf[name] = np.empty(shape, dtype)
    return a


def _inv_scale(y2s: NDArray[np.float32], mask: _Mask, c: ClutterConfig, size: tuple[int, int],
               dst: NDArray[np.float32]) -> NDArray[np.float32]:
    """``1 / max(s, s_floor)`` at full resolution ``size = (W, H)`` into ``dst``, from
    ``area(m Y^2)`` at half resolution ``y2s`` and the gates' counts (the fast path)."""
    W, H = size
    if c.cfar_decimate == 4:
        y2s = cv2.resize(y2s, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
    tot_m = mask.tot_m
    g_rms = float(np.sqrt(cv2.sumElems(y2s)[0] / tot_m)) if tot_m > 0 else 0.0
    floor = max(c.floor_fraction * g_rms, 1e-6)
    wd, gd = _cfar_windows(c.cfar_window_px, c.cfar_guard_px, c.cfar_decimate)
    num = _ring_mean(y2s, wd, gd)
    var = cv2.divide(num, mask.den)
    cv2.max(var, floor * floor, dst=var)
    return cv2.resize(cv2.pow(var, -0.5), (W, H), dst=dst, interpolation=cv2.INTER_LINEAR)


def _gain_half(Y: NDArray, mask: _Mask, c: ClutterConfig,
               buf: dict[str, NDArray] | None = None,
               pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The censored CFAR gain with the gates kept at half resolution (same result as the
    generic path, fewer full-resolution passes): valid when the gates' grids nest exactly in
    the half-res grid (:func:`saa.enhance.clutter.gates._fast_path`: image sides divisible by ``2^levels`` and the CFAR
    factor, even border, ``cfar_decimate`` 2 or 4)."""
    H, W = Y.shape
    mh = mask.mh
    buf = {} if buf is None else buf
    Y2 = _buffer(buf, "y2", Y.shape, np.float32)
    # a uint8 Y (the enhancer's morphology of a uint8 frame): its squares are exact in float32
    in_two(pool, H, lambda a, e: cv2.multiply(Y[a:e], Y[a:e], dst=Y2[a:e], dtype=cv2.CV_32F),
           align=2)
    y2s = cv2.resize(Y2, (W // 2, H // 2), interpolation=cv2.INTER_AREA)
    cv2.multiply(y2s, mask.m, dst=y2s)       # = area(m_full Y^2): m_full is constant on 2x2 blocks
    inv = _inv_scale(y2s, mask, c, (W, H), _buffer(buf, "inv", Y.shape, np.float32))
    # inv *= m_full: m is constant on 2x2 blocks, so it is widened only (h2, W) and broadcast
    # over each row pair (the same products as with the full-resolution mask, one pass less)

    def gate(a: int, e: int) -> None:        # rows a..e-1 (a, e even): g = inv m_full
        i3 = inv[a:e].reshape(-1, 2, W)
        np.multiply(i3, mh[a // 2:e // 2, None, :], out=i3)

    in_two(pool, H, gate, align=2)
    return inv


def _z_half(Y: NDArray[np.uint8], mask: _Mask, c: ClutterConfig, buf: dict,
            pool: ThreadPoolExecutor | None, z: NDArray[np.float32]) -> NDArray[np.float32]:
    """``z = g Y`` of a uint8 ``Y`` on the fast path, into ``z``: :func:`_gain_half` and the
    product fused, to the bit the same values with two full-resolution float passes fewer.

    With the gates ``m`` in {0, 1} and ``Y_m = min(Y, 255 m)`` (``Y`` on clear sky, 0 in
    clutter): ``area(m Y^2) = area(Y_m^2)`` at half resolution (``m`` is constant on 2x2
    blocks, and the sums of four squares of 8-bit values are exact in float32), and
    ``Y (inv m) = inv Y_m`` (both ``inv Y`` where ``m = 1`` and +0 where ``m = 0``; ``inv``
    is finite and positive), so the gain image ``inv m`` is never made."""
    H, W = Y.shape
    m8 = mask.m8
    Ym = _buffer(buf, "ym", Y.shape, np.uint8)
    Y2 = _buffer(buf, "y2", Y.shape, np.float32)

    def sky(a: int, e: int) -> None:          # rows a..e-1: Y_m and its squares
        cv2.min(Y[a:e], m8[a:e], dst=Ym[a:e])
        cv2.multiply(Ym[a:e], Ym[a:e], dst=Y2[a:e], dtype=cv2.CV_32F)

    in_two(pool, H, sky, align=2)
    y2s = cv2.resize(Y2, (W // 2, H // 2), interpolation=cv2.INTER_AREA)
    _inv_scale(y2s, mask, c, (W, H), z)
    in_two(pool, H, lambda a, e: cv2.multiply(z[a:e], Ym[a:e], dst=z[a:e], dtype=cv2.CV_32F),
           align=2)
    return z
