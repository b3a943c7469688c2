"""Target rendering: closed-form blurred bars against a slow numerical reference; area law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.geometry import R_BODY_FROM_CAM
from saa.sim.target import Bars, bar_coverage, patch_bounds, project_bars, render_coverage


def one_bar(cx: float, cy: float, angle: float, length: float, width: float) -> Bars:
    return Bars(np.array([[cx, cy]]), np.array([[math.cos(angle), math.sin(angle)]]),
                np.array([length]), np.array([width]))


def reference_patch(cx, cy, angle, length, width, sigma, x0, y0, w, h, n_sub=12, n_rect=60):
    """Slow obvious reference: rectangle as a grid of point masses, Gaussian at each sub-pixel sample."""
    a = np.array([math.cos(angle), math.sin(angle)])
    b = np.array([-a[1], a[0]])
    us = ((np.arange(n_rect) + 0.5) / n_rect - 0.5) * length
    vs = ((np.arange(n_rect) + 0.5) / n_rect - 0.5) * width
    pts = np.array([[cx, cy] + u * a + v * b for u in us for v in vs])
    mass = length * width / len(pts)
    out = np.zeros((h, w))
    off = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    for r in range(h):
        for c in range(w):
            acc = 0.0
            for dy in off:
                for dx in off:
                    d2 = (x0 + c + dx - pts[:, 0]) ** 2 + (y0 + r + dy - pts[:, 1]) ** 2
                    acc += np.sum(np.exp(-d2 / (2 * sigma**2))) * mass / (2 * math.pi * sigma**2)
            out[r, c] = acc / n_sub**2
    return out


@pytest.mark.parametrize("length,width,angle", [(0.3, 0.2, 0.0), (6.0, 0.25, 0.4), (3.0, 2.0, 1.2)])
def test_matches_slow_reference(length: float, width: float, angle: float) -> None:
    bars = one_bar(10.3, 7.6, angle, length, width)
    fast = render_coverage(bars, 2, 1, 17, 13, 0.65)
    ref = reference_patch(10.3, 7.6, angle, length, width, 0.65, 2, 1, 17, 13, n_sub=6, n_rect=24)
    assert np.max(np.abs(fast - ref)) < 0.01 * max(ref.max(), 1e-3) + 2e-4
    # and the closed form (erf) of one blurred rectangle, pixel-integrated by 5 x 5 samples
    off = (np.arange(5) + 0.5) / 5 - 0.5
    xs = (2 + np.arange(17))[None, :, None, None] + off[None, None, None, :]
    ys = (1 + np.arange(13))[:, None, None, None] + off[None, None, :, None]
    closed = bar_coverage(bars, xs, ys, 0.65).mean(axis=(2, 3))
    assert np.max(np.abs(fast - closed)) < 0.01 * max(closed.max(), 1e-3) + 2e-4


@pytest.mark.parametrize("length,width", [(0.4, 0.3), (1.0, 0.1), (8.0, 0.5)])
def test_integrated_coverage_is_projected_area(length: float, width: float) -> None:
    bars = one_bar(20.2, 20.7, 0.3, length, width)
    cov = render_coverage(bars, 0, 0, 41, 41, 0.7)
    assert cov.sum() == pytest.approx(length * width, rel=5e-3)
    assert cov.dtype == np.float32 and cov.shape == (41, 41)


def test_unresolved_peak_follows_area_and_resolved_silhouette_grows() -> None:
    cam = Camera.from_hfov(51.0, 1024, 768)
    R_cam_from_ned = R_BODY_FROM_CAM.T  # camera level, looking north
    sizes, sums = [], []
    for rng in (4000.0, 2000.0, 400.0, 100.0):
        bars = project_bars(cam, R_cam_from_ned, np.zeros(3), np.diag([-1.0, -1.0, 1.0]),  # heading south: head-on
                            np.array([rng, 0.0, 0.0]), 10.0)
        assert bars is not None
        span = bars.length[1]
        # the wing (0.05 b ahead of the centre, so 0.5 m nearer) edge-on: a line of span f b / depth
        assert span == pytest.approx(10.0 * cam.fx / (rng - 0.5), rel=1e-9)
        cov = render_coverage(bars, *patch_bounds(bars, 0.65, cam.width, cam.height), 0.65)
        sizes.append(span)
        sums.append(cov.sum())
    # far: integrated coverage ~ projected area ~ 1 / R^2
    assert sums[0] / sums[1] == pytest.approx(0.25, rel=0.03)  # union of thin parts sharing fine cells
    assert sizes[-1] > 100 > sizes[1] > sizes[0]


def test_behind_camera_is_none() -> None:
    cam = Camera.from_hfov(51.0, 640, 480)
    assert project_bars(cam, R_BODY_FROM_CAM.T, np.zeros(3), np.eye(3), np.array([-50.0, 0, 0]), 10.0) is None


def test_overlapping_bars_count_once() -> None:
    cross = Bars(np.array([[15.0, 15.0], [15.0, 15.0]]), np.array([[1.0, 0.0], [0.0, 1.0]]),
                 np.array([6.0, 4.0]), np.array([0.5, 0.5]))
    cov = render_coverage(cross, 0, 0, 31, 31, 0.6)
    assert cov.sum() == pytest.approx(6 * 0.5 + 4 * 0.5 - 0.5 * 0.5, rel=5e-3)  # union area
