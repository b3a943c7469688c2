"""Photometry of detected features: contrast and apparent size (flight core).

The temporal filter's score says how sure it is, not how big or how dark the
target is. Threat assessment needs the latter (a closing intruder *looms*: its
contrast and, once resolved, its size grow), so the pipeline measures each
declared detection in the stabilised image:

- background ``b``: median of the ring of pixels on the border of a
  ``window_px`` square around the detection;
- signed contrast image ``c = s * (I - b)`` with ``s = -1`` for a feature darker
  than its background (the chapter's usual case) and ``+1`` otherwise, the sign
  taken from the 3x3 mean at the centre;
- amplitude ``A = max c`` over the 3x3 centre (grey levels);
- size: the equivalent width ``sqrt(n)`` of the ``n`` window pixels with
  ``c >= A / 2`` connected to the centre (a resolved silhouette's half-contrast
  area; ~1-2 px for an unresolved point spread function).

:func:`blob_measure` adds the position: a resolved silhouette's detection is
moved to the blob's contrast-weighted centroid (the filter's peak lies
anywhere on it), a point target's is kept.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.validate import check_range


def blob_photometry(image: NDArray[np.uint8], xy: ArrayLike, *, window_px: int = 31
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Contrast (grey levels) and equivalent width (px) of the features at ``xy``.

    Parameters
    ----------
    image : (H, W) uint8
        The image the positions refer to.
    xy : (N, 2) float
        Feature positions (x right, y down).
    window_px : int
        Odd side of the measurement window.

    Returns
    -------
    amplitude, size_px : (N,) float64
        NaN where the window does not fit in the image.

    Examples
    --------
    >>> img = np.full((40, 40), 150, np.uint8)
    >>> img[18:23, 17:24] = 100           # a 7 x 5 dark silhouette
    >>> a, s = blob_photometry(img, [[20.0, 20.0]], window_px=21)
    >>> float(a[0]), round(float(s[0]) ** 2)
    (50.0, 35)
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    amp = np.full(len(pts), np.nan)
    size = np.full(len(pts), np.nan)
    centres = [(int(round(x)), int(round(y))) for x, y in pts.tolist()]
    r = window_px // 2
    for i, ((cx, cy), b) in enumerate(zip(centres, ring_medians(image, centres, r))):
        m = _photometry_one(image, cx, cy, r, b)
        if m is not None:
            amp[i], size[i] = m[0], m[1]
    return amp, size


def ring_medians(image: NDArray[np.uint8], centres: list[tuple[int, int]], r: int) -> list[float]:
    """The background ``b`` of each ``2r + 1`` window (module docstring): the median of its
    border pixels; NaN where the window does not fit. All windows' rings are gathered into one
    array and their medians taken in one call (the same values as one ``np.median`` each)."""
    h, w = image.shape
    fits = [r <= cx < w - r and r <= cy < h - r for cx, cy in centres]
    out = [math.nan] * len(centres)
    if not any(fits):
        return out
    cx, cy = np.array([c for c, f in zip(centres, fits) if f]).T
    dy, dx = _ring_offsets(r)
    ring = image[cy[:, None] + dy, cx[:, None] + dx].astype(np.float32)
    for i, b in zip(np.flatnonzero(fits).tolist(), np.median(ring, axis=1).tolist()):
        out[i] = b
    return out


def _ring_offsets(r: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(dy, dx) of a ``2r + 1`` window's border from its centre, in :func:`_signed_contrast`'s
    order: top row, bottom row, left column, right column (corners in the rows)."""
    k = np.arange(-r, r + 1)
    inner = k[1:-1]
    dy = np.concatenate([np.full(k.size, -r), np.full(k.size, r), inner, inner])
    dx = np.concatenate([k, k, np.full(inner.size, -r), np.full(inner.size, r)])
    return dy, dx


def blob_measure(image: NDArray[np.uint8], xy: ArrayLike, *, window_px: int = 31,
                 centroid_window_px: int = 95, min_size_px: float = 3.0,
                 full_size_px: float = 4.0
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Photometry of the features at ``xy`` and, for resolved ones, the blob's centroid.

    A peak of the temporal filter on a resolved silhouette (10-40 px) lies
    anywhere on it (coarse pyramid levels keep one peak per object on a 2 px
    grid), several pixels from the airframe's centre. Where the half-contrast
    size ``size_px`` (:func:`blob_photometry`) exceeds ``min_size_px`` the
    position moves towards the contrast-weighted centroid of the blob, all the
    way from ``full_size_px`` on; a point target keeps its (sub-pixel) position
    exactly.

    Parameters
    ----------
    image : (H, W) uint8
        The image the positions refer to.
    xy : (N, 2) float
        Feature positions (x right, y down; pixel ``i`` has its centre at ``i``).
    window_px : int
        Odd side of the photometry window (background ring, contrast, size).
    centroid_window_px : int
        Odd side of the window searched for the blob (>= ``window_px``; clipped
        at the image border).
    min_size_px, full_size_px : float
        Sizes (equivalent width, px) between which the position is blended from
        the input to the centroid (``0 < min_size_px < full_size_px``). The ramp
        keeps a blob whose measured size wavers about a single threshold from
        jumping between the two positions (measured on converging-90: ~2 px jumps
        at a single 4 px threshold, the size wavering 3.9-5 px).

    Returns
    -------
    xy_out : (N, 2) float64
        Refined positions (a copy; rows of unresolved or unmeasured features
        are the input's, bit for bit).
    amplitude, size_px : (N,) float64
        As :func:`blob_photometry`.

    Notes
    -----
    With the background ``b``, sign ``s`` and amplitude ``A`` of
    :func:`blob_photometry`, the blob is the 8-connected set ``B`` of pixels of
    the centroid window with ``c = s (I - b) >= A / 2`` that touches the 3x3
    centre, and

    .. math:: \\hat x = \\frac{\\sum_{p \\in B} c_p x_p}{\\sum_{p \\in B} c_p},
              \\qquad \\hat y = \\frac{\\sum_{p \\in B} c_p y_p}{\\sum_{p \\in B} c_p},

    and the output is ``x + w (\\hat x - x)`` (same for y) with the ramp
    ``w = clip((size - min_size_px) / (full_size_px - min_size_px), 0, 1)``.

    The position is kept when ``B`` touches the border of the (clipped)
    centroid window: the blob is then cut by the image border or merged with
    a larger structure (a cloud edge of the same polarity), and its centroid
    would be dragged towards it. The contrast-weighted centroid of a
    thresholded blob is the usual star/target centroid (e.g. Stone 1989,
    "A comparison of digital centering algorithms", AJ 97).

    Examples
    --------
    >>> img = np.full((40, 40), 150, np.uint8)
    >>> img[19:21, 16:25] = 100           # a 9 x 2 dark bar, centre (20, 19.5)
    >>> xy, a, s = blob_measure(img, [[16.0, 20.0]], window_px=21)
    >>> xy.tolist()
    [[20.0, 19.5]]
    """
    check_range("window_px", window_px, 3, integer=True)
    check_range("centroid_window_px", centroid_window_px, window_px, integer=True)
    check_range("min_size_px", min_size_px, 0, lo_open=True)
    check_range("full_size_px", full_size_px, min_size_px, lo_open=True)
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = pts.copy()
    h, w = image.shape
    r, rc = window_px // 2, centroid_window_px // 2
    amp = np.full(len(pts), np.nan)
    size = np.full(len(pts), np.nan)
    centres = [(int(round(x)), int(round(y))) for x, y in pts.tolist()]
    for i, ((cx, cy), bg) in enumerate(zip(centres, ring_medians(image, centres, r))):
        m = _photometry_one(image, cx, cy, r, bg)
        if m is None:
            continue
        amp[i], size[i], b, s = m
        if not size[i] > min_size_px:
            continue
        x0, x1 = max(cx - rc, 0), min(cx + rc + 1, w)
        y0, y1 = max(cy - rc, 0), min(cy + rc + 1, h)
        c = s * (image[y0:y1, x0:x1].astype(np.float32) - np.float32(b))
        _, labels = cv2.connectedComponents((c >= amp[i] / 2).astype(np.uint8), connectivity=8)
        lab = labels[cy - y0 - 1:cy - y0 + 2, cx - x0 - 1:cx - x0 + 2]
        lab = lab[lab > 0]
        if not lab.size:
            continue
        blob = labels == np.bincount(lab).argmax()
        if blob[0].any() or blob[-1].any() or blob[:, 0].any() or blob[:, -1].any():
            continue                                   # cut by the border or merged: keep
        ys, xs = np.nonzero(blob)
        wgt = c[ys, xs].astype(np.float64)
        ramp = min((size[i] - min_size_px) / (full_size_px - min_size_px), 1.0)
        out[i] += ramp * (np.array([x0 + float(wgt @ xs) / wgt.sum(),
                                    y0 + float(wgt @ ys) / wgt.sum()]) - out[i])
    return out, amp, size


def _signed_contrast(image: NDArray[np.uint8], cx: int, cy: int, r: int, b: float | None = None
                     ) -> tuple[NDArray[np.float32], float, float, float] | None:
    """``(c, A, b, s)`` of the ``2r + 1`` window at pixel (cx, cy) (module docstring:
    background ``b`` the border's median, sign ``s`` of the 3x3 mean, ``c = s (I - b)``,
    amplitude ``A`` the 3x3 maximum of ``c``); None if the window does not fit. ``b``: the
    background when already known (:func:`ring_medians`)."""
    h, w = image.shape
    if not (r <= cx < w - r and r <= cy < h - r):
        return None
    win = image[cy - r:cy + r + 1, cx - r:cx + r + 1].astype(np.float32)
    if b is None:
        ring = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
        b = float(np.median(ring))
    centre = win[r - 1:r + 2, r - 1:r + 2]
    s = -1.0 if float(centre.mean()) < b else 1.0
    c = s * (win - b)
    return c, float(c[r - 1:r + 2, r - 1:r + 2].max()), b, s


def _centre_component(c: NDArray[np.float32], level: float, r: int) -> NDArray[np.bool_] | None:
    """The 8-connected region ``c >= level`` that most of the centre 3x3 belongs to (None
    when the 3x3 has no pixel of it)."""
    _, labels = cv2.connectedComponents((c >= level).astype(np.uint8), connectivity=8)
    lab = labels[r - 1:r + 2, r - 1:r + 2]
    lab = lab[lab > 0]
    return labels == np.bincount(lab).argmax() if lab.size else None


def core_centroid(image: NDArray[np.uint8], xy: ArrayLike, *, fraction: float = 0.7,
                  window_px: int = 31) -> NDArray[np.float64]:
    """Contrast-weighted centroid of a silhouette's core around each point.

    The core is the 8-connected set of window pixels with ``c >= fraction * A`` that touches
    the 3x3 around the (rounded) point (``c``, ``A`` as in :func:`blob_photometry`); the
    point is returned unchanged when the window does not fit in the image, ``A <= 0``, or the
    core touches the window's edge (a structure larger than the window). Used by
    :mod:`saa.detect.hold`: a higher level than :func:`blob_measure`'s half contrast keeps the
    fuselage of a thin airframe and leaves its wings out.

    Examples
    --------
    >>> img = np.full((40, 40), 150, np.uint8)
    >>> img[20, 8:33] = 120; img[19:22, 19:24] = 90      # wings and a 5 x 3 body, centre (21, 20)
    >>> core_centroid(img, [[19.0, 20.0]]).tolist()
    [[21.0, 20.0]]
    """
    check_range("fraction", fraction, 0.0, 1.0, lo_open=True)
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = pts.copy()
    r = window_px // 2
    for i, (x, y) in enumerate(pts):
        cx, cy = int(round(x)), int(round(y))
        m = _signed_contrast(image, cx, cy, r)
        if m is None or not m[1] > 0:
            continue
        c, a = m[0], m[1]
        core = _centre_component(c, fraction * a, r)
        if core is None or core[0].any() or core[-1].any() or core[:, 0].any() or core[:, -1].any():
            continue
        ys, xs = np.nonzero(core)
        wgt = c[ys, xs].astype(np.float64)
        out[i] = (cx - r + float(wgt @ xs) / wgt.sum(), cy - r + float(wgt @ ys) / wgt.sum())
    return out


def _photometry_one(image: NDArray[np.uint8], cx: int, cy: int, r: int, b: float | None = None
                    ) -> tuple[float, float, float, float] | None:
    """(amplitude, size, background, sign) at pixel (cx, cy); None if the window does not fit
    (``b``: the background when already known)."""
    m = _signed_contrast(image, cx, cy, r, b)
    if m is None:
        return None
    c, a, b, s = m
    if a <= 0:
        return 0.0, 0.0, b, s
    blob = _centre_component(c, a / 2, r)
    area = int(np.count_nonzero(blob)) if blob is not None else 0
    return a, float(np.sqrt(area)), b, s
