"""The gates of the clutter front end: clear-sky masks (1.0 keep, 0.0 clutter).

**Edge gate** (large-scale structure). A point target hardly changes the *low-pass* image,
while a cloud edge is a 30-80 grey step. With ``q`` the image reduced ``levels`` times by
``cv2.pyrDown`` (Gaussian 5x5 blur and halving, so the blur is about ``2^levels`` px)::

    G(p)   = |grad q|(p) / 2^levels               (grey levels per full-res pixel)
    G_d    = max of G over a (2 r + 1)^2 square    (r = gate_radius_px / 2^levels)
    m(p)   = [G_d(p) < g_0]                        (1 = clear sky, 0 = clutter)

``grad`` is the 3x3 Sobel pair divided by 8. For Gaussian sky noise of ``sigma`` grey
levels and ``levels = 2``, ``G`` stays near ``0.1 sigma``; a faint dot gives about 0.2
grey/px, a cloud edge 2-10 grey/px; the default ``g_0 = 1`` grey/px lies between them
(``docs/clutter.md``). A guard (cells within ``guard_px`` left out of the square, as the
guard cells of a CFAR) keeps a compact object from gating itself, while an edge that
reaches beyond the guard (a cloud edge or corner) still gates.

**Texture gate**. ``m_T = [T < k_T T_ref]``, ``T`` the root mean square of the
half-resolution Laplacian-pyramid band over a ring (window minus guard), ``T_ref`` its 25th
percentile over the edge gate's clear sky (a reference that holds while up to about three
quarters of the sky is cloud).

:func:`_level_mask` makes the gates of one pyramid level with the border guard, in the form
the CFAR takes them (:class:`saa.enhance.clutter.cfar._Mask`).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from numpy.typing import NDArray

from ...core.validate import as_float32
from .cfar import _cfar_windows, _Mask, _ring_mean
from .config import ClutterConfig

__all__ = ["edge_gate", "edge_strength", "texture_energy", "texture_gate"]


def edge_strength(img: NDArray, *, levels: int = 2) -> NDArray[np.float32]:
    """Blurred gradient magnitude ``G`` at ``1 / 2^levels`` resolution (grey levels per px).

    ``G = |(Sobel_x q, Sobel_y q)| / (8 * 2^levels)`` with ``q`` the image reduced
    ``levels`` times by ``cv2.pyrDown``; the result has the reduced shape.

    Examples
    --------
    >>> ramp = np.tile(np.arange(64, dtype=np.float32) * 0.5, (64, 1))   # 0.5 grey / px
    >>> G = edge_strength(ramp, levels=2)
    >>> G.shape, round(float(np.median(G)), 3)
    ((16, 16), 0.5)
    """
    q = as_float32(img)
    for _ in range(levels):
        q = cv2.pyrDown(q)
    gx = cv2.Sobel(q, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(q, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    G = cv2.magnitude(gx, gy)
    cv2.multiply(G, 1.0 / (8.0 * 2 ** levels), dst=G)
    return G


@functools.lru_cache(maxsize=32)
def _ring_kernel(r: int, g: int) -> NDArray[np.uint8]:
    """``(2 r + 1)^2`` square of ones with a zero ``(2 g + 1)^2`` guard square in the middle
    (``g = 0``: no guard): the offsets ``d`` with ``max(|d_x|, |d_y|) > g`` (all when ``g = 0``)."""
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    if g > 0:
        k[r - g:r + g + 1, r - g:r + g + 1] = 0
    k.flags.writeable = False                # cached: shared between calls
    return k


def _gate_max(G: NDArray[np.float32], radius_px: int, guard_px: int, levels: int) -> NDArray[np.float32]:
    """Max of ``G`` (at ``1 / 2^levels`` resolution) over the gate's square minus its guard."""
    r = int(np.ceil(radius_px / 2 ** levels))
    g = int(np.ceil(guard_px / 2 ** levels)) if guard_px > 0 else 0
    if r <= 0:
        return G
    return cv2.dilate(G, _ring_kernel(r, min(g, r - 1)), borderType=cv2.BORDER_REPLICATE)


def edge_gate(img: NDArray, *, levels: int = 2, grad_thr_grey_px: float = 1.0,
              gate_radius_px: int = 8, guard_px: int = 0) -> NDArray[np.float32]:
    """Clear-sky mask ``m`` (1.0 = keep, 0.0 = clutter) at full resolution.

    ``m = [max(G over the square of half-side r minus the guard) < g_0]`` with ``r =
    gate_radius_px / 2^levels`` and the guard half-side ``g = guard_px / 2^levels``
    rounded up (cells ``d`` with ``max(|d_x|, |d_y|) <= g`` are left out; ``guard_px = 0``:
    the plain square), resized to the image by nearest neighbour. With a guard, a
    compact object (its own gradient within ``g`` cells) does not gate itself, while an
    edge that reaches beyond the guard (a cloud edge, a corner of a cloud) still gates.

    Examples
    --------
    >>> img = np.full((64, 64), 150, np.uint8); img[:, 40:] = 220     # a cloud edge at x = 40
    >>> m = edge_gate(img)
    >>> float(m[32, 10]), float(m[32, 40]), float(m[32, 63])
    (1.0, 0.0, 1.0)
    """
    arr = np.asarray(img)
    H, W = arr.shape[:2]
    G = _gate_max(edge_strength(arr, levels=levels), gate_radius_px, guard_px, levels)
    m = (G < grad_thr_grey_px).astype(np.float32)
    return cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST)


def texture_energy(img: NDArray, *, window_px: int = 31, guard_px: int = 9) -> NDArray[np.float32]:
    """Local RMS of the half-resolution Laplacian-pyramid band (a ring), at half resolution.

    ``q_1 = pyrDown(img)``, ``L = q_1 - pyrUp(pyrDown(q_1))`` (features of 2-8
    full-res pixels: cloud texture, edges; sensor noise is halved by the
    reduction), ``T`` the root mean square of ``L`` over a ``window_px / 2``
    half-res square minus a ``guard_px / 2`` guard square (the cell's own
    feature, e.g. the target, does not count).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> flat = (150 + rng.normal(0, 2, (64, 64))).astype(np.float32)
    >>> tex = flat + 6 * (cv2.resize(rng.random((16, 16), dtype=np.float32), (64, 64)) - 0.5)
    >>> bool(texture_energy(tex)[16, 16] > 1.3 * texture_energy(flat)[16, 16])
    True
    """
    return _texture_from_half(cv2.pyrDown(as_float32(img)), window_px, guard_px)


def _texture_from_half(q1: NDArray[np.float32], window_px: int, guard_px: int,
                       q2: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    if q2 is None:
        q2 = cv2.pyrDown(q1)
    L = cv2.subtract(q1, cv2.pyrUp(q2, dstsize=(q1.shape[1], q1.shape[0])))
    cv2.multiply(L, L, dst=L)
    k = max(3, (window_px // 2) | 1)
    g = max(1, (guard_px // 2) | 1)
    T = _ring_mean(L, k, g, border=cv2.BORDER_REFLECT)
    cv2.max(T, 0.0, dst=T)
    cv2.multiply(T, 1.0 / (k * k - g * g), dst=T)
    cv2.sqrt(T, dst=T)
    return T


def texture_gate(img: NDArray, keep: NDArray | None = None, *, texture_k: float = 1.3,
                 window_px: int = 31, guard_px: int = 9) -> NDArray[np.float32]:
    """Clear-sky mask from texture: ``m_T = [T < k_T T_ref]`` at full resolution.

    ``T_ref`` is the 25th percentile of ``T`` (:func:`texture_energy`) over the
    pixels of ``keep`` (the edge gate's clear sky; all pixels when None): a
    reference that holds while up to about three quarters of them are cloud.
    """
    arr = np.asarray(img)
    H, W = arr.shape[:2]
    T = texture_energy(arr, window_px=window_px, guard_px=guard_px)
    vals = T
    if keep is not None:
        ks = cv2.resize(np.asarray(keep, np.float32), (T.shape[1], T.shape[0]),
                        interpolation=cv2.INTER_NEAREST)
        vals = T[ks > 0]
        if vals.size < 16:
            vals = T
    vals = vals.ravel()
    ref = float(np.percentile(vals[::8] if vals.size >= 128 else vals, 25))
    m = (T < texture_k * max(ref, 1e-6)).astype(np.float32)
    return cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST)


def _fast_path(shape: tuple[int, int], c: ClutterConfig) -> bool:
    """Whether the gates' grids nest exactly in the half-resolution grid (:func:`saa.enhance.clutter.cfar._gain_half`)."""
    H, W = shape
    q = max(2 ** c.levels, c.cfar_decimate)
    return (c.cfar_decimate in (2, 4) and bool(c.cfar_window_px) and c.border_px % 2 == 0
            and c.levels >= 1 and H % q == 0 and W % q == 0)


def _level_mask(img: NDArray, shape: tuple[int, int], c: ClutterConfig) -> _Mask:
    """The gates of one level: edge gate, texture gate and border guard (module docstring).

    On the fast path (:func:`_fast_path`) the gates stay at half resolution and the CFAR's
    clear-sky counts are made here, once per gate update."""
    H, W = shape
    if not _fast_path(shape, c):
        mask = None
        if c.grad_thr_grey_px > 0:
            mask = edge_gate(img, levels=c.levels, grad_thr_grey_px=c.grad_thr_grey_px,
                             gate_radius_px=c.gate_radius_px, guard_px=c.gate_guard_px)
        if c.texture_k > 0:
            mt = texture_gate(img, mask, texture_k=c.texture_k, window_px=c.texture_window_px,
                              guard_px=c.texture_guard_px)
            mask = mt if mask is None else cv2.multiply(mask, mt)
        if c.border_px:
            if mask is None:
                mask = np.ones(shape, np.float32)
            b = c.border_px
            mask[:b] = 0.0
            mask[-b:] = 0.0
            mask[:, :b] = 0.0
            mask[:, -b:] = 0.0
        return _Mask(False, mask)                 # type: ignore[arg-type]
    h2, w2 = H // 2, W // 2
    q1 = cv2.pyrDown(as_float32(img))
    q2 = cv2.pyrDown(q1)                     # shared by the edge gate and the texture band
    m = np.ones((h2, w2), np.float32)
    if c.grad_thr_grey_px > 0:
        # = edge_strength(q1, levels - 1) / 2 (grey levels per full-res pixel); the scalings
        # are powers of two, so the result is the same to the bit
        if c.levels >= 2:
            G = edge_strength(q2, levels=c.levels - 2)
            cv2.multiply(G, 0.25, dst=G)
        else:
            G = edge_strength(q1, levels=0)
            cv2.multiply(G, 0.5, dst=G)
        G = _gate_max(G, c.gate_radius_px, c.gate_guard_px, c.levels)
        m = cv2.resize((G < c.grad_thr_grey_px).astype(np.float32), (w2, h2),
                       interpolation=cv2.INTER_NEAREST)
    if c.texture_k > 0:
        T = _texture_from_half(q1, c.texture_window_px, c.texture_guard_px, q2)
        nz = cv2.countNonZero(m)
        vals = T.ravel() if nz == m.size or nz < 16 else T[m > 0]    # all sky: no masked copy
        ref = float(np.percentile(vals[::8], 25))
        cv2.multiply(m, (T < c.texture_k * max(ref, 1e-6)).astype(np.float32), dst=m)
    if c.border_px:
        b = c.border_px // 2
        m[:b] = 0.0
        m[-b:] = 0.0
        m[:, :b] = 0.0
        m[:, -b:] = 0.0
    ms = cv2.resize(m, (W // 4, H // 4), interpolation=cv2.INTER_AREA) if c.cfar_decimate == 4 else m
    wd, gd = _cfar_windows(c.cfar_window_px, c.cfar_guard_px, c.cfar_decimate)
    den = _ring_mean(ms, wd, gd)
    cv2.max(den, 1e-3 * (wd * wd - gd * gd), dst=den)
    return _Mask(True, m, ms, float(cv2.sumElems(ms)[0]), den)
