"""Intruder rendering: a blurred, pixel-integrated aircraft silhouette.

The aircraft is four bars (fuselage, wing, tailplane, fin) with sizes in
proportion to the wing span ``b``. Each bar is projected by the camera model
into a rotated rectangle of length ``L`` and width ``w`` pixels; its image
through a Gaussian point-spread function of standard deviation ``sigma`` is
closed form, separable in the rectangle's own axes ``(u, v)``::

    c(u, v) = 1/4 [erf((u + L/2)/(sqrt(2) sigma)) - erf((u - L/2)/(sqrt(2) sigma))]
                  [erf((v + w/2)/(sqrt(2) sigma)) - erf((v - w/2)/(sqrt(2) sigma))]

whose integral over the plane is the bar's projected area ``L w`` (px^2)
(:func:`bar_coverage`, the closed-form reference). The renderer
(:func:`render_coverage`) takes the union of the bars *before* the blur, on a
grid ``s`` times finer than the pixels (exact 1-D box overlaps per bar,
``1 - prod(1 - c_k)``), blurs it with the normalised Gaussian and averages
it back to pixels, so the integrated coverage is the projected area of the
union at every range (energy is conserved through blur and pixel integration).

So a distant (unresolved) intruder is a PSF blob whose integrated contrast
equals its projected area times its contrast, and a near one is a silhouette
that grows as the range closes. A plate's (wing's) projected width is
``chord |l . n| + thickness sqrt(1 - (l . n)^2)`` for line of sight ``l`` and
plate normal ``n``: edge-on a thin line, seen from above its chord.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from ..core.camera import Camera

#: Bars in body axes (x forward, y right, z down) in units of span:
#: (end 0, end 1, chord or diameter, thickness, plate normal axis or -1 for round).
PARTS: tuple[tuple[tuple[float, float, float], tuple[float, float, float], float, float, int], ...] = (
    ((0.35, 0.0, 0.0), (-0.45, 0.0, 0.0), 0.11, 0.11, -1),   # fuselage (round)
    ((0.05, -0.5, 0.0), (0.05, 0.5, 0.0), 0.15, 0.025, 2),   # wing (plate, normal body z)
    ((-0.42, -0.17, 0.0), (-0.42, 0.17, 0.0), 0.07, 0.012, 2),  # tailplane
    ((-0.42, 0.0, 0.0), (-0.42, 0.0, -0.16), 0.08, 0.012, 1),   # fin (plate, normal body y)
)
MAX_PATCH_PX = 400


@dataclass(frozen=True)
class Bars:
    """Projected bars of one aircraft: centres (K, 2) px, unit axes (K, 2), lengths (K,), widths (K,)."""

    centre: NDArray[np.float64]
    axis: NDArray[np.float64]
    length: NDArray[np.float64]
    width: NDArray[np.float64]

    @property
    def area_px(self) -> float:
        """Sum of the bars' projected areas (px^2), overlaps counted twice."""
        return float(np.sum(self.length * self.width))

    def bbox(self, margin: float) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) enclosing every bar plus ``margin`` px."""
        half = 0.5 * self.length[:, None] * self.axis
        perp = 0.5 * self.width[:, None] * np.stack([-self.axis[:, 1], self.axis[:, 0]], axis=1)
        pts = np.concatenate([self.centre + s1 * half + s2 * perp for s1 in (-1, 1) for s2 in (-1, 1)])
        return (float(pts[:, 0].min() - margin), float(pts[:, 1].min() - margin),
                float(pts[:, 0].max() + margin), float(pts[:, 1].max() + margin))


def project_bars(camera: Camera, R_cam_from_ned: NDArray[np.float64], cam_pos_ned: NDArray[np.float64],
                 R_ned_from_body: NDArray[np.float64], pos_ned: NDArray[np.float64], wingspan_m: float) -> Bars | None:
    """Project the aircraft's bars into the image; None when any part is behind the camera (< 1 m)."""
    parts = PARTS
    p0 = np.array([p[0] for p in parts]) * wingspan_m
    p1 = np.array([p[1] for p in parts]) * wingspan_m
    ends = np.concatenate([p0, p1])  # (2K, 3) body
    ned = pos_ned + ends @ R_ned_from_body.T
    cam = (ned - cam_pos_ned) @ R_cam_from_ned.T
    if np.any(cam[:, 2] < 1.0):
        return None
    x, y, _ = camera.project(cam)
    k = len(parts)
    a = np.stack([x[:k], y[:k]], axis=1)
    b = np.stack([x[k:], y[k:]], axis=1)
    d = b - a
    ln = np.hypot(d[:, 0], d[:, 1])
    axis = np.where(ln[:, None] > 1e-9, d / np.maximum(ln, 1e-12)[:, None], np.array([1.0, 0.0]))
    mid_cam = 0.5 * (cam[:k] + cam[k:])
    depth = mid_cam[:, 2]
    los = mid_cam / np.linalg.norm(mid_cam, axis=1, keepdims=True)
    R_cam_from_body = R_cam_from_ned @ R_ned_from_body
    widths = np.empty(k)
    lengths = ln.copy()
    for i, (_, _, chord, thick, normal) in enumerate(parts):
        if normal < 0:
            w_m = chord * wingspan_m
            lengths[i] += w_m * camera.fx / depth[i]  # round ends
        else:
            c = abs(float(los[i] @ R_cam_from_body[:, normal]))
            w_m = wingspan_m * (chord * c + thick * math.sqrt(max(0.0, 1.0 - c * c)))
        widths[i] = w_m * camera.fx / depth[i]
    return Bars(0.5 * (a + b), axis, lengths, widths)


def bar_coverage(bars: Bars, xs: NDArray[np.float64], ys: NDArray[np.float64], sigma_px: float) -> NDArray[np.float32]:
    """Closed-form blurred coverage at points, bars combined after the blur (reference for one bar)."""
    f = np.float32
    s = f(1.0 / (math.sqrt(2.0) * sigma_px))
    keep = np.ones(np.broadcast(xs, ys).shape, np.float32)
    for c, a, L, w in zip(bars.centre, bars.axis, bars.length, bars.width):
        dx = (xs - c[0]).astype(np.float32)
        dy = (ys - c[1]).astype(np.float32)
        u = (dx * f(a[0]) + dy * f(a[1])) * s
        v = (dy * f(a[0]) - dx * f(a[1])) * s
        hl, hw = f(0.5 * L) * s, f(0.5 * w) * s
        ck = (erf(u + hl) - erf(u - hl)) * (erf(v + hw) - erf(v - hw))
        keep *= f(1.0) - f(0.25) * ck
    return f(1.0) - keep


def silhouette(bars: Bars, xs: NDArray[np.float64], ys: NDArray[np.float64], cell_px: float) -> NDArray[np.float32]:
    """Un-blurred union coverage of the bars over square cells of side ``cell_px`` centred at (xs, ys).

    Per bar, the exact 1-D box overlaps along its axis and across it, multiplied;
    bars combine as ``1 - prod(1 - c_k)`` (exact where they overlap fully).
    """
    f = np.float32
    half = f(0.5 * cell_px)
    keep = np.ones(np.broadcast(xs, ys).shape, np.float32)
    for c, a, L, w in zip(bars.centre, bars.axis, bars.length, bars.width):
        dx = (xs - c[0]).astype(np.float32)
        dy = (ys - c[1]).astype(np.float32)
        cu = _box_overlap(np.abs(dx * f(a[0]) + dy * f(a[1])), f(0.5 * L), half)
        cv = _box_overlap(np.abs(dy * f(a[0]) - dx * f(a[1])), f(0.5 * w), half)
        keep *= f(1.0) - cu * cv
    return f(1.0) - keep


def _box_overlap(d: NDArray[np.float32], half_len: np.float32, half_cell: np.float32) -> NDArray[np.float32]:
    """Fraction of a cell ``[d - h, d + h]`` inside ``[-half_len, half_len]`` (d >= 0)."""
    hi = np.minimum(d + half_cell, half_len)
    lo = np.maximum(d - half_cell, -half_len)
    return np.clip((hi - lo) / (2 * half_cell), 0.0, 1.0)


def render_coverage(bars: Bars, x0: int, y0: int, w: int, h: int, sigma_px: float,
                    supersample: int | None = None) -> NDArray[np.float32]:
    """Blurred, pixel-integrated coverage (h, w) of the patch whose top-left pixel is (x0, y0).

    The union silhouette is sampled on cells ``1/s`` px wide, blurred by the PSF
    (``cv2.GaussianBlur``, sigma ``s * sigma_px``, kernel normalised) and averaged back
    to pixels (``INTER_AREA`` by the integer factor ``s``): the integral equals the
    projected area of the union, whatever the size (to the union of partly covered
    fine cells, which is taken as independent). ``s`` defaults to 8 for small
    patches, falling to 1 for large ones (whose bars are wide).
    """
    s = supersample or max(1, min(8, 384 // max(w, h)))
    xs = x0 - 0.5 + (np.arange(w * s) + 0.5) / s
    ys = y0 - 0.5 + (np.arange(h * s) + 0.5) / s
    fine = silhouette(bars, xs[None, :], ys[:, None], 1.0 / s)
    cv2.GaussianBlur(fine, (0, 0), sigmaX=sigma_px * s, dst=fine, borderType=cv2.BORDER_CONSTANT)
    if s == 1:
        return fine
    return cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA)


def patch_bounds(bars: Bars, sigma_px: float, width: int, height: int) -> tuple[int, int, int, int] | None:
    """Integer patch (x0, y0, w, h) inside the image that holds the rendered bars, or None."""
    xa, ya, xb, yb = bars.bbox(4.0 * sigma_px + 1.5)
    cx, cy = 0.5 * (xa + xb), 0.5 * (ya + yb)
    half = MAX_PATCH_PX / 2
    xa, xb = max(xa, cx - half), min(xb, cx + half)
    ya, yb = max(ya, cy - half), min(yb, cy + half)
    x0, y0 = max(0, int(math.floor(xa))), max(0, int(math.floor(ya)))
    x1, y1 = min(width - 1, int(math.ceil(xb))), min(height - 1, int(math.ceil(yb)))
    if x1 < x0 or y1 < y0:
        return None
    return x0, y0, x1 - x0 + 1, y1 - y0 + 1
