"""Resolved-object levels of the clutter front end, and the chain of one level.

The 1x5 / 5x1 line pair keeps only what is smaller than 5 px in *both* directions, and the
gates measure their statistics around the pixel, so an aircraft resolved wider than ~5 px
is removed by the morphology and, growing, gates itself. The frame is therefore also
reduced ``l = 1 .. L`` times by ``cv2.pyrDown`` (level ``l`` sees the line pair at
``5 * 2^l`` px), and the gates, CFAR and border guard run on each level ``q_l`` with its own
morphology ``Y_l`` and with guards: the edge gate leaves out edges within
``scale_gate_guard_px`` level pixels, so a compact object does not gate itself while an
edge that reaches beyond the guard still gates; the texture ring's guard is
``scale_texture_guard_px`` and its threshold ``scale_texture_k`` (the reduction averages
sensor noise away, so the clear-sky reference is the sky's faint structure). With ``up``
the bilinear resize to the next finer level::

    a_L = z_L,   a_l = max(z_l, up(a_{l+1})),   z = max(z_0, up_0(P(a_1)) - delta)

``P`` (:func:`_peaks`) keeps one peak per resolved object, where the Gaussian-blurred
``a_1`` has a 5x5 local maximum, valued by the 3x3 maximum of ``a_1`` there (a plateau the
object's size saturated the filter's likelihood cap, and the belief trailed a moving
object while neighbouring tiles declared on its edges); ``up_0`` is the nearest-neighbour
resize to the frame. ``delta = scale_offset`` (in units of the levels' clear-sky RMS) keeps
a point target and clear-sky noise at ``z_0``: the levels only add where a resolved object
stands well above their own noise.

References: Lindeberg, "Feature detection with automatic scale selection", IJCV 1998;
Rohling, IEEE TAES 1983 (guard cells around the cell under test).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from ...core.threads import in_two
from ...core.validate import as_float32, check_image
from ..morphology import bottom_hat
from .cfar import _level_cfar, _Mask, _z_half
from .config import ClutterConfig, _level_config
from .gates import _level_mask

__all__: list[str] = []


def _level_input(img: NDArray, Y: NDArray, c: ClutterConfig, se: str, size_px: int
                 ) -> NDArray:
    """``Y'`` of one level: ``Y`` as float32 (a uint8 ``Y`` stays uint8: the CFAR's products
    take it as it is, the same values without a float copy), or ``max(0, 2 Y - BH_large)``
    (float32) when ``large_px``."""
    Y = check_image(Y, name="Y")
    if Y.dtype != np.uint8 or c.large_px:
        Y = as_float32(Y, name="Y")
    if np.asarray(img).shape[:2] != Y.shape:
        raise ValueError(f"image shape {np.asarray(img).shape} differs from Y shape {Y.shape}")
    if c.large_px:
        big = bottom_hat(img, se=se, size_px=c.large_px)
        Y = cv2.addWeighted(Y, 2.0, big, -1.0, 0.0)
        cv2.max(Y, 0.0, dst=Y)
    return Y


def _apply(Y: NDArray, g: NDArray[np.float32], pool: ThreadPoolExecutor | None,
           out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    """``z = g Y`` float32 (a new array, or ``out`` when it is a C-contiguous float32 array of
    the shape; ``Y`` float32 or uint8; with ``pool``, the lower rows on its worker)."""
    ok = (out is not None and out.shape == Y.shape and out.dtype == np.float32
          and out.flags.c_contiguous and out.flags.writeable)
    z = out if ok else np.empty(Y.shape, np.float32)
    in_two(pool, Y.shape[0],
           lambda a, e: cv2.multiply(Y[a:e], g[a:e], dst=z[a:e], dtype=cv2.CV_32F), align=2)
    return z


def _level_z(Y: NDArray, mask: _Mask, c: ClutterConfig, buf: dict | None,
             pool: ThreadPoolExecutor | None, out: NDArray[np.float32] | None = None
             ) -> NDArray[np.float32]:
    """``z = g Y`` of one level given its gates (a new array, or ``out`` as :func:`_apply`):
    for a uint8 ``Y`` on the fast path the gain and the product fused
    (:func:`saa.enhance.clutter.cfar._z_half`: the same values), else :func:`_apply` of the gain."""
    if not (mask.half and Y.dtype == np.uint8):
        return _apply(Y, _level_cfar(Y, mask, c, buf, pool), pool, out)
    ok = (out is not None and out.shape == Y.shape and out.dtype == np.float32
          and out.flags.c_contiguous and out.flags.writeable)
    z = out if ok else np.empty(Y.shape, np.float32)
    return _z_half(Y, mask, c, {} if buf is None else buf, pool, z)


def _coarse_levels(img: NDArray, c: ClutterConfig, morph: Callable[[NDArray], NDArray[np.float32]],
                   se: str, size_px: int, _buf: dict | None,
                   masks: list["_Mask"] | None = None
                   ) -> tuple[NDArray[np.float32] | None, list["_Mask"]]:
    """``(a_1, [m_1, m_2, ...])`` of :func:`clutter_measure` (``a_1`` None when the frame is
    too small for a level): the levels ``l >= 1``, each with its own scratch buffers in
    ``_buf["level<l>"]``; their gates computed here when ``masks`` is None, else those
    given; their CFAR scales always on this frame."""
    cl = _level_config(c)
    pyr = [np.asarray(img)]
    if pyr[0].dtype != np.uint8:
        pyr[0] = as_float32(pyr[0])
    while len(pyr) <= c.scales and min(pyr[-1].shape) >= 32:
        pyr.append(cv2.pyrDown(pyr[-1]))           # uint8 stays uint8 (rounded)
    acc = None                                      # max over the levels >= l, at level l
    out: list[_Mask] = [None] * (len(pyr) - 1)     # type: ignore[list-item]
    for level in range(len(pyr) - 1, 0, -1):
        q = pyr[level]
        sub = None if _buf is None else _buf.setdefault(f"level{level}", {})
        Yl = _level_input(q, morph(q), cl, se, size_px)
        ml = _level_mask(q, Yl.shape, cl) if masks is None else masks[level - 1]
        zl = _level_z(Yl, ml, cl, sub, None)
        out[level - 1] = ml
        if acc is not None:
            finer = cv2.resize(acc, (zl.shape[1], zl.shape[0]), interpolation=cv2.INTER_LINEAR)
            cv2.max(zl, finer, dst=zl)
        acc = zl
    return acc, out


def _add_resolved(z: NDArray[np.float32], acc: NDArray[np.float32], delta: float) -> float:
    """``z = max(z, up_0(P(acc)) - delta)`` in place (:func:`clutter_measure`, Notes); the
    largest ``P(acc) - delta`` where positive (a resolved object's strength), else 0."""
    H, W = z.shape
    h1, w1 = acc.shape
    if H == 2 * h1 and W == 2 * w1 and z.flags.c_contiguous:
        # up_0 is the 2x2 block copy: only the peaks above delta can change z, each its block
        got = _peak_points(acc, delta)
        if got is None:
            return 0.0
        xs, ys, v = got
        v = v - np.float32(delta)
        idx = ((2 * W) * ys + 2 * xs)[:, None] + np.array([0, 1, W, W + 1])
        zf = z.reshape(-1)                                   # a view: z is C-contiguous
        zf[idx] = np.maximum(zf[idx], v[:, None])
        return float(v.max())
    pk = _peaks_above(acc, delta)
    if pk is None:
        return 0.0
    up = cv2.resize(pk, (W, H), interpolation=cv2.INTER_NEAREST)
    cv2.subtract(up, delta, dst=up)
    cv2.max(z, up, dst=z)
    return max(float(up.max()), 0.0)


def _peaks(a: NDArray[np.float32]) -> NDArray[np.float32]:
    """``p = max_{3x3}(a) * [g = max_{5x5} g]`` with ``g`` the 5x5 Gaussian (sigma 1) blur of
    ``a``: the resolved object's response as one peak near its centre (zero elsewhere); the
    blur only locates the peak (the centre of a plateau), its value is ``a``'s own (a blur
    would lower a small object's peak by a factor 2-4).

    The level outputs are plateaus the size of the object; saturated by the filter's
    likelihood cap, a plateau lets the belief settle on the part covered longest (the
    trailing part of a moving object) and lets neighbouring tiles declare on its edges.
    """
    keep, d3 = _peak_parts(a)
    p = np.zeros_like(a)
    cv2.copyTo(d3, keep, p)
    return p


_SQUARE3 = np.ones((3, 3), np.uint8)
_SQUARE5 = np.ones((5, 5), np.uint8)
_SQUARE3.flags.writeable = False
_SQUARE5.flags.writeable = False


def _peak_parts(a: NDArray[np.float32]) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """``([g = max_{5x5} g] as 0/255, max_{3x3} a)``: the two factors of :func:`_peaks`."""
    g = cv2.GaussianBlur(a, (5, 5), 1.0, borderType=cv2.BORDER_REPLICATE)
    keep = cv2.compare(g, cv2.dilate(g, _SQUARE5, borderType=cv2.BORDER_REPLICATE),
                       cv2.CMP_GE)
    return keep, cv2.dilate(a, _SQUARE3, borderType=cv2.BORDER_REPLICATE)


#: Reach of :func:`_peaks` (pixels): ``p(x)`` depends on ``a`` within 1 + 2 + 2 px of ``x``.
_PEAK_REACH = 5


def _peaks_above(a: NDArray[np.float32], delta: float) -> NDArray[np.float32] | None:
    """:func:`_peaks` where it exceeds ``delta`` (zero or below elsewhere; None: nowhere).

    ``p(x) > delta`` needs ``max_{3x3} a > delta`` at ``x``, i.e. a pixel ``a > delta``
    within 1 px; so ``p`` is computed on the bounding box of those pixels widened by
    ``1 + _PEAK_REACH`` px (there the box's replicated border cannot reach a pixel within
    1 px of the box, and the box's edges on the image border are the image's own): the
    same values wherever ``p > delta``, and nothing to do on a frame without a resolved
    object above its levels' noise.
    """
    box = _hot_box(a, delta)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    if (x1 - x0) * (y1 - y0) >= a.size // 2:
        return _peaks(a)
    p = np.zeros_like(a)
    p[y0:y1, x0:x1] = _peaks(np.ascontiguousarray(a[y0:y1, x0:x1]))
    return p


def _hot_box(a: NDArray[np.float32], delta: float) -> tuple[int, int, int, int] | None:
    """``(x0, y0, x1, y1)``: the bounding box of ``a > delta`` widened by ``1 + _PEAK_REACH``
    px and clipped to the image (:func:`_peaks_above`); None when no pixel exceeds ``delta``."""
    hot = cv2.compare(a, delta, cv2.CMP_GT)
    if not cv2.countNonZero(hot):
        return None
    x, y, w, h = cv2.boundingRect(hot)
    r = 1 + _PEAK_REACH
    H, W = a.shape
    return max(0, x - r), max(0, y - r), min(W, x + w + r), min(H, y + h + r)


def _peak_points(a: NDArray[np.float32], delta: float
                 ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float32]] | None:
    """``(xs, ys, p)``: the pixels where :func:`_peaks` exceeds ``delta`` (``delta >= 0``) and
    its values there, in row-major order; None if there are none. The same pixels and values
    as ``_peaks_above(a, delta) > delta`` without building the peak image: ``p(x) > delta``
    exactly where ``x`` is a 5x5 maximum of the blur and ``max_{3x3} a > delta``."""
    box = _hot_box(a, delta)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    if (x1 - x0) * (y1 - y0) >= a.size // 2:
        x0, y0, sub = 0, 0, a
    else:
        sub = np.ascontiguousarray(a[y0:y1, x0:x1])
    keep, d3 = _peak_parts(sub)
    cv2.bitwise_and(keep, cv2.compare(d3, delta, cv2.CMP_GT), dst=keep)
    if not cv2.countNonZero(keep):
        return None
    xs, ys = cv2.findNonZero(keep).reshape(-1, 2).T
    return xs + x0, ys + y0, d3[ys, xs]
