"""Photometry of detections: contrast and size, both polarities, growth with range."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.detect.photometry import blob_measure, blob_photometry


def _sky(rng: np.random.Generator, shape=(64, 64)) -> np.ndarray:
    return 150.0 + rng.normal(0, 1.0, shape)


@pytest.mark.parametrize("sign", [-1, 1])
def test_point_target_contrast_and_small_size(rng: np.random.Generator, sign: int) -> None:
    img = _sky(rng)
    yy, xx = np.mgrid[0:64, 0:64]
    img += sign * 20 * np.exp(-((xx - 30) ** 2 + (yy - 32) ** 2) / (2 * 0.7 ** 2))
    a, s = blob_photometry(np.clip(img, 0, 255).astype(np.uint8), [[30.0, 32.0]])
    assert a[0] == pytest.approx(20, abs=3)
    assert 1.0 <= s[0] <= 2.5


def test_size_grows_with_a_resolved_silhouette(rng: np.random.Generator) -> None:
    sizes = []
    for half in (2, 4, 7, 10):
        img = _sky(rng)
        img[32 - half // 2:32 + half // 2 + 1, 32 - half:32 + half + 1] -= 40
        _, s = blob_photometry(np.clip(img, 0, 255).astype(np.uint8), [[32.0, 32.0]])
        sizes.append(s[0])
        assert s[0] ** 2 == pytest.approx((half // 2 * 2 + 1) * (2 * half + 1), rel=0.1)
    assert sizes == sorted(sizes)


def test_edges_and_flat_sky() -> None:
    img = np.full((40, 40), 120, np.uint8)
    a, s = blob_photometry(img, [[20.0, 20.0], [1.0, 1.0]])
    assert a[0] == 0 and s[0] == 0
    assert np.isnan(a[1]) and np.isnan(s[1])
    a, s = blob_photometry(img, np.zeros((0, 2)))
    assert a.shape == (0,) and s.shape == (0,)


# ---------------------------------------------------------------- blob centroid (blob_measure)
def _reference_centroid(img: np.ndarray, x: float, y: float, r: int = 15, rc: int = 47,
                        lo: float = 3.0, hi: float = 4.0) -> tuple[float, float]:
    """Slow obvious reference: photometry by loops, flood fill, weighted mean."""
    h, w = img.shape
    cx, cy = int(round(x)), int(round(y))
    if not (r <= cx < w - r and r <= cy < h - r):
        return x, y
    ring = [float(img[cy + j, cx + i]) for j in range(-r, r + 1) for i in range(-r, r + 1)
            if abs(i) == r or abs(j) == r]
    b = float(np.median(ring))
    centre = [float(img[cy + j, cx + i]) for j in (-1, 0, 1) for i in (-1, 0, 1)]
    s = -1.0 if sum(centre) / 9 < b else 1.0
    a = max(s * (v - b) for v in centre)
    if a <= 0:
        return x, y

    def fill(x0, x1, y0, y1, seeds):
        """8-connected pixels with c >= a/2 inside [x0, x1) x [y0, y1) reached from seeds."""
        ok = lambda i, j: x0 <= i < x1 and y0 <= j < y1 and s * (float(img[j, i]) - b) >= a / 2
        seen, todo = set(), [p for p in seeds if ok(*p)]
        seen.update(todo)
        while todo:
            i, j = todo.pop()
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    q = (i + di, j + dj)
                    if q not in seen and ok(*q):
                        seen.add(q); todo.append(q)
        return seen

    seeds = [(cx + i, cy + j) for j in (-1, 0, 1) for i in (-1, 0, 1)]
    # photometry's component: the largest one among those touching the centre (one is enough here)
    small = fill(cx - r, cx + r + 1, cy - r, cy + r + 1, seeds)
    size = np.sqrt(len(small))
    if size <= lo:
        return x, y
    x0, x1, y0, y1 = max(cx - rc, 0), min(cx + rc + 1, w), max(cy - rc, 0), min(cy + rc + 1, h)
    blob = fill(x0, x1, y0, y1, seeds)
    if any(i in (x0, x1 - 1) or j in (y0, y1 - 1) for i, j in blob):
        return x, y
    wsum = sum(s * (float(img[j, i]) - b) for i, j in blob)
    xc = sum(s * (float(img[j, i]) - b) * i for i, j in blob) / wsum
    yc = sum(s * (float(img[j, i]) - b) * j for i, j in blob) / wsum
    w = min((size - lo) / (hi - lo), 1.0)
    return x + w * (xc - x), y + w * (yc - y)


def test_bar_moves_to_its_centre_point_keeps_its_position() -> None:
    img = np.full((64, 64), 150, np.uint8)
    img[30:32, 16:25] = 100                        # 9 x 2 dark bar: centre (20, 30.5)
    img[45, 40] = 110; img[45, 41] = 130           # a 2 px point target
    xy0 = np.array([[16.0, 31.0], [40.37, 45.21]])
    xy, a, s = blob_measure(img, xy0)
    assert xy[0] == pytest.approx([20.0, 30.5], abs=1e-9)
    assert xy[1].tobytes() == xy0[1].tobytes()     # sub-pixel TBD position kept bit for bit
    a0, s0 = blob_photometry(img, xy0)             # photometry unchanged
    assert np.array_equal(a, a0) and np.array_equal(s, s0)
    assert s[1] < 3.0 and s[0] > 4.0


def test_sizes_between_the_ramp_ends_move_part_of_the_way() -> None:
    img = np.full((64, 64), 150, np.uint8)
    img[30:33, 28:32] = 100                        # 4 x 3: size sqrt(12) = 3.46, centre (29.5, 31)
    xy, _, s = blob_measure(img, [[28.0, 32.0]])
    w = (np.sqrt(12) - 3.0) / (4.0 - 3.0)
    assert s[0] == pytest.approx(np.sqrt(12))
    assert xy[0] == pytest.approx([28.0 + w * 1.5, 32.0 - w * 1.0], abs=1e-9)
    xy, _, _ = blob_measure(img, [[28.0, 32.0]], min_size_px=1.0, full_size_px=3.0)
    assert xy[0] == pytest.approx([29.5, 31.0], abs=1e-9)


@pytest.mark.parametrize("sign", [-1, 1])
def test_resolved_gaussian_blob_centroid_is_subpixel(rng: np.random.Generator, sign: int) -> None:
    yy, xx = np.mgrid[0:96, 0:96]
    img = 128.0 + rng.normal(0, 1.0, (96, 96))
    img += sign * 60 * np.exp(-(((xx - 47.3) / 6) ** 2 + ((yy - 50.6) / 3) ** 2) / 2)
    img = np.clip(img, 0, 255).astype(np.uint8)
    xy, _, s = blob_measure(img, [[41.0, 52.0]])
    assert s[0] > 4
    assert xy[0] == pytest.approx([47.3, 50.6], abs=0.15)


def test_large_airframe_beyond_the_photometry_window() -> None:
    img = np.full((120, 120), 180, np.uint8)
    img[58:63, 30:73] = 90                          # 43 px wing, centre (51, 60)
    img[50:71, 49:54] = 90                          # fuselage, centre (51, 60)
    xy, _, s = blob_measure(img, [[39.0, 60.0], [62.0, 59.0], [51.0, 67.0]])
    assert np.allclose(xy, [51.0, 60.0], atol=0.5)


def test_blob_cut_by_the_image_edge_is_not_moved() -> None:
    img = np.full((64, 64), 150, np.uint8)
    img[20:26, 0:20] = 90                           # cut by the left border
    img[40:46, 15:23] = 90                          # whole, but its big window is clipped
    xy0 = np.array([[16.0, 23.0], [15.0, 42.0]])    # photometry windows fit
    xy, _, s = blob_measure(img, xy0)
    assert s[0] >= 4
    assert np.array_equal(xy[0], xy0[0])
    assert xy[1] == pytest.approx([18.5, 42.5], abs=1e-9)
    xy, a, _ = blob_measure(img, [[2.0, 22.0]])     # window does not fit: unmeasured, unmoved
    assert np.isnan(a[0]) and xy[0].tolist() == [2.0, 22.0]


@pytest.mark.parametrize("gap", [0, 3])
def test_target_beside_a_cloud_edge_is_not_dragged_onto_it(gap: int) -> None:
    img = np.full((96, 96), 170, np.uint8)
    img[:, 60 + gap:] = 120                         # dark cloud (contrast 50) right of x = 60
    img[45:50, 51:60] = 110                         # target (contrast 60), centre (55, 47)
    xy, _, s = blob_measure(img, [[58.0, 47.0]])
    assert s[0] >= 4
    if gap:                                         # separate: the target's own centre
        assert xy[0] == pytest.approx([55.0, 47.0], abs=1e-9)
    else:                                           # merged with the cloud: kept, not dragged
        assert xy[0].tolist() == [58.0, 47.0]


def test_matches_slow_reference_on_random_scenes(rng: np.random.Generator) -> None:
    for _ in range(6):
        img = 140.0 + rng.normal(0, 2.0, (80, 80))
        yy, xx = np.mgrid[0:80, 0:80]
        pts = []
        for _ in range(4):
            x, y = rng.uniform(5, 75, 2)
            sx, sy = rng.uniform(0.6, 6, 2)
            img += rng.choice([-1, 1]) * rng.uniform(20, 60) * np.exp(
                -(((xx - x) / sx) ** 2 + ((yy - y) / sy) ** 2) / 2)
            pts.append([x + rng.uniform(-sx, sx), y + rng.uniform(-sy, sy)])
        img = np.clip(img, 0, 255).astype(np.uint8)
        xy, _, _ = blob_measure(img, pts)
        ref = [_reference_centroid(img, x, y) for x, y in pts]
        assert np.allclose(xy, ref, atol=1e-6)


def test_bad_arguments() -> None:
    img = np.zeros((40, 40), np.uint8)
    with pytest.raises(ConfigError):
        blob_measure(img, [[20.0, 20.0]], centroid_window_px=21)
    with pytest.raises(ConfigError):
        blob_measure(img, [[20.0, 20.0]], min_size_px=0)
    with pytest.raises(ConfigError):
        blob_measure(img, [[20.0, 20.0]], min_size_px=4, full_size_px=4)
    xy, a, s = blob_measure(img, np.zeros((0, 2)))
    assert xy.shape == (0, 2) and a.shape == s.shape == (0,)


def test_ring_medians_equal_one_median_per_window(rng) -> None:
    """The gathered rings' medians against the window border cut out and its median taken, one
    window at a time; NaN where the window does not fit."""
    from saa.detect.photometry import ring_medians

    img = rng.integers(0, 256, (60, 70), dtype=np.uint8)
    r = 7
    centres = [(int(x), int(y)) for x, y in rng.integers(-3, 75, (40, 2))] + [(7, 7), (62, 52), (63, 52)]
    got = ring_medians(img, centres, r)
    for (cx, cy), b in zip(centres, got):
        if not (r <= cx < 70 - r and r <= cy < 60 - r):
            assert np.isnan(b)
            continue
        win = img[cy - r:cy + r + 1, cx - r:cx + r + 1].astype(np.float32)
        border = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
        assert border.size == 8 * r and b == float(np.median(border))
    assert ring_medians(img, [], r) == []
