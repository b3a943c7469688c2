"""Sky mask on synthetic scenes: tilted horizon, moving camera, targets in the sky, contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.enhance.skymask import SkyMaskConfig, SkyMasker, boundary_to_mask, cell_features, sky_mask


def scene(rng: np.random.Generator, h: int = 256, w: int = 320, *, row0: float = 160.0,
          slope: float = 0.0, sky: float = 170.0, ground: float = 90.0, noise: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Smooth sky (a ramp with height, as real skies) over textured ground below the line
    ``y = row0 + slope * (x - w/2)``; returns the image and the true sky mask."""
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    horizon = row0 + slope * (xx - w / 2)
    img = sky - 0.1 * yy + rng.normal(0, noise, (h, w))
    # ground: blocky random texture (trees, fields) at 4-8 px scale, plus fine noise
    tex = np.kron(rng.uniform(-40, 40, (h // 4 + 1, w // 4 + 1)), np.ones((4, 4)))[:h, :w]
    g = ground + tex + rng.normal(0, noise, (h, w))
    truth = yy < horizon
    img = np.where(truth, img, g)
    return np.clip(img, 0, 255).astype(np.uint8), truth


def _errors(mask: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(fraction of true ground called sky, fraction of true sky called ground)."""
    return float((mask & ~truth).sum() / max(1, (~truth).sum())), float((~mask & truth).sum() / max(1, truth.sum()))


@pytest.mark.parametrize("slope", [0.0, 0.15, -0.3])
def test_tilted_horizon(rng: np.random.Generator, slope: float) -> None:
    img, truth = scene(rng, slope=slope)
    m = SkyMasker(SkyMaskConfig(margin_px=4.0, border_px=0))
    mask = m.step(img)
    assert mask.shape == img.shape and mask.dtype == bool
    ground_as_sky, sky_as_ground = _errors(mask, truth)
    assert ground_as_sky < 0.005          # no terrain passes as sky
    assert sky_as_ground < 0.08           # little sky lost (cells of 8 px + margin)
    # the boundary follows the tilt: fitted slope of boundary_px close to the truth
    xs = np.arange(img.shape[1])
    fit = np.polyfit(xs[20:-20], m.boundary_px[20:-20], 1)[0]
    assert fit == pytest.approx(slope, abs=0.05)


def test_moving_and_tilting_camera(rng: np.random.Generator) -> None:
    # the horizon drifts down 3 px/frame and rolls; with EMA memory the mask follows
    m = SkyMasker(SkyMaskConfig(temporal_alpha=0.5))
    worst = 0.0
    for k in range(40):
        img, truth = scene(rng, row0=100 + 3 * k, slope=0.2 * math.sin(k / 8))
        mask = m.step(img)
        if k >= 5:
            worst = max(worst, _errors(mask, truth)[0])
    assert worst < 0.02


def test_target_in_sky_is_not_masked(rng: np.random.Generator) -> None:
    img, truth = scene(rng, row0=200)
    for (y, x) in [(40, 60), (120, 200), (170, 100)]:  # 3x3 dark and bright blobs
        img[y - 1:y + 2, x - 1:x + 2] = 20 if x != 200 else 255
    mask = sky_mask(img)
    for (y, x) in [(40, 60), (120, 200), (170, 100)]:
        assert mask[y, x]


def test_large_target_above_horizon_is_not_masked(rng: np.random.Generator) -> None:
    # a 20x14 px bright aircraft 20 px above the horizon: the spike closing keeps it in the sky
    img, truth = scene(rng, row0=180)
    img[146:160, 150:170] = 250
    m = SkyMasker()
    for _ in range(3):
        mask = m.step(img)
    assert mask[146:160, 150:170].all()
    assert _errors(mask, truth)[0] < 0.005


def test_open_sky_and_all_ground(rng: np.random.Generator) -> None:
    img, _ = scene(rng, row0=1000)        # no ground in view
    m = sky_mask(img)
    assert m[8:-8, 8:-8].all()            # all sky but the 8 px border strip
    assert not m[:8].any() and not m[:, -8:].any()
    assert SkyMasker(SkyMaskConfig(border_px=0)).step(img).all()
    # the camera pans down from a sky/ground view to ground only: the running sky texture
    # keeps the terrain masked (a single all-terrain frame has no sky reference)
    m = SkyMasker()
    for row0 in (150, 100, 50):
        m.step(scene(rng, row0=row0)[0])
    for _ in range(4):
        mask = m.step(scene(rng, row0=-10)[0])
    assert mask.mean() < 0.02


def test_disabled_and_detect_below_horizon(rng: np.random.Generator) -> None:
    img, truth = scene(rng)
    assert SkyMasker(SkyMaskConfig(enabled=False)).step(img).all()
    m = SkyMasker(SkyMaskConfig(detect_below_horizon=True, border_px=0))
    assert m.step(img).all()
    assert m.boundary_px is not None and abs(float(np.median(m.boundary_px)) - 160) < 12


def test_reset_and_update_every(rng: np.random.Generator) -> None:
    a, _ = scene(rng, row0=80)
    b, _ = scene(rng, row0=180)
    m = SkyMasker(SkyMaskConfig(temporal_alpha=0.2))
    first = m.step(a)
    m.step(b)
    m.reset()
    np.testing.assert_array_equal(m.step(a), first)
    slow = SkyMasker(SkyMaskConfig(update_every=3, temporal_alpha=1.0))
    ma = slow.step(a)
    np.testing.assert_array_equal(slow.step(b), ma)   # frame 2: reused
    np.testing.assert_array_equal(slow.step(b), ma)   # frame 3: reused
    assert not np.array_equal(slow.step(b), ma)       # frame 4: recomputed


def test_does_not_mutate_input(rng: np.random.Generator) -> None:
    img, _ = scene(rng)
    before = img.copy()
    sky_mask(img)
    np.testing.assert_array_equal(img, before)


def test_cell_features_texture_zero_on_ramp() -> None:
    ramp = np.tile(np.linspace(30, 220, 128, dtype=np.float32)[:, None], (1, 96)).astype(np.uint8)
    T, I = cell_features(ramp, block_px=8)
    assert T.shape == (16, 12) and I.shape == (16, 12)
    assert float(T[1:-1].max()) < 0.6     # a smooth ramp is not texture (|Laplacian| ~ 0)
    assert np.all(np.diff(I[:, 0]) > 0)


def test_boundary_to_mask_hand_worked() -> None:
    m = boundary_to_mask(np.array([0.0, 1.5, 3.0]), (4, 3), margin_px=0.5)
    # y < B - 0.5: column 0 none, column 1 rows 0 (0 < 1.0), column 2 rows 0, 1 (< 2.5), 2 (2 < 2.5)
    np.testing.assert_array_equal(m, [[False, True, True], [False, False, True],
                                      [False, False, True], [False, False, False]])


@pytest.mark.parametrize("kw, field", [({"block_px": 6}, "block_px"), ({"smooth_cols": 4}, "smooth_cols"),
                                       ({"temporal_alpha": 0.0}, "temporal_alpha"),
                                       ({"margin_px": -1.0}, "margin_px"), ({"line_reach": -0.5}, "line_reach")])
def test_bad_config(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SkyMaskConfig(**kw)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="uint8"):
        SkyMasker().step(np.zeros((8, 8), np.float32))
    with pytest.raises(ValueError, match="2-D"):
        SkyMasker().step(np.zeros((8, 8, 3), np.uint8))


def test_update_every_reuses_the_mask_and_refresh_recomputes_it() -> None:
    """``update_every = 2`` (the flight default) reuses the mask on every second frame; a
    re-based stabiliser (``refresh``) forces a new one, in the new reference's coordinates."""
    sky = np.full((64, 64), 180, np.uint8)
    low = sky.copy()
    low[40:] = np.random.default_rng(0).integers(0, 120, (24, 64))     # ground below row 40
    high = sky.copy()
    high[24:] = np.random.default_rng(1).integers(0, 120, (40, 64))    # camera pitched: row 24
    m = SkyMasker(SkyMaskConfig(update_every=2, temporal_alpha=1.0))
    a = m.step(low)
    b = m.step(high)                                   # reused: still the low horizon
    assert np.array_equal(a, b) and a[20, 32]
    c = SkyMasker(SkyMaskConfig(update_every=2, temporal_alpha=1.0))
    c.step(low)
    d = c.step(high, refresh=True)                     # recomputed at once
    assert not d[20, 32] and d[10, 32]
    assert not m.step(high)[20, 32]                    # the next regular update catches up


def _field_under_trees(rng: np.random.Generator, h: int = 256, w: int = 320) -> tuple[np.ndarray, np.ndarray]:
    """Overcast sky darkening towards the horizon, a band of textured trees, and below it
    a smooth dark field (little texture: the texture pass alone takes it for sky)."""
    yy = np.mgrid[0:h, 0:w][0].astype(float)
    img = 210.0 - 0.12 * yy + rng.normal(0, 1.0, (h, w))
    trees = (yy >= 120) & (yy < 140)
    tex = np.kron(rng.uniform(-40, 40, (h // 4 + 1, w // 4 + 1)), np.ones((4, 4)))[:h, :w]
    img = np.where(trees, 100.0 + tex, img)
    img = np.where(yy >= 140, 65.0 + 0.05 * (yy - 140) + rng.normal(0, 1.0, (h, w)), img)
    return np.clip(img, 0, 255).astype(np.uint8), yy < 120


def test_smooth_field_below_trees_is_ground_with_the_line_from_the_top(rng: np.random.Generator) -> None:
    img, truth = _field_under_trees(rng)
    m = SkyMasker(SkyMaskConfig(sky_line_from_top=True, border_px=0))
    for _ in range(3):
        mask = m.step(img)
    ground_as_sky, sky_as_ground = _errors(mask, truth)
    assert ground_as_sky < 0.02 and sky_as_ground < 0.15
    # the line through all first-pass sky rows reaches down to the field: it reads as sky
    old = SkyMasker(SkyMaskConfig(border_px=0))
    for _ in range(3):
        mask_old = old.step(img)
    assert _errors(mask_old, truth)[0] > 0.5
    # where the first pass sees only sky, both fits agree
    sky_only = np.clip(210.0 - 0.12 * np.mgrid[0:256, 0:320][0] + rng.normal(0, 1.0, (256, 320)), 0, 255).astype(np.uint8)
    assert SkyMasker(SkyMaskConfig(sky_line_from_top=True, border_px=0)).step(sky_only).all()


def test_line_from_the_top_leaves_a_found_horizon_alone(rng: np.random.Generator) -> None:
    # a thermal sky: flat, then darkening steeply towards bright textured trees at row 140.
    # The plain fit follows the darkening and finds the tree line; the line from the top alone
    # calls the lowest dark band ground, so it is used only where the plain boundary was
    # removed (here nowhere): both masks agree.
    from saa.enhance.skymask import _column_boundary, ground_supported, groundness

    h, w = 256, 320
    yy = np.mgrid[0:h, 0:w][0].astype(float)
    sky = np.where(yy < 40, 100.0, 100.0 - 80.0 * ((yy - 40) / 100) ** 2) + rng.normal(0, 1.0, (h, w))
    tex = np.kron(rng.uniform(-40, 40, (h // 4 + 1, w // 4 + 1)), np.ones((4, 4)))[:h, :w]
    img = np.clip(np.where(yy < 140, sky, 200.0 + tex), 0, 255).astype(np.uint8)
    plain = SkyMasker(SkyMaskConfig(border_px=0))
    top = SkyMasker(SkyMaskConfig(border_px=0, sky_line_from_top=True))
    for _ in range(3):
        m0, m1 = plain.step(img), top.step(img)
    assert np.array_equal(m0, m1)
    assert m1[:120].all() and not m1[140:].any()
    b = {}
    for flag in (False, True):
        g, _ = groundness(img, sky_line_from_top=flag)
        b[flag] = float(np.median(ground_supported(g, _column_boundary(g, 4.0).astype(np.float32), 0.6)))
    assert b[True] < b[False]                 # what the fallback avoids


def test_mask_is_read_only_and_the_same_array_while_unchanged(rng: np.random.Generator) -> None:
    img, _ = scene(rng)
    m = SkyMasker(SkyMaskConfig(update_every=2))
    a = m.step(img)
    assert not a.flags.writeable and m.step(img) is a          # frame 2 reuses the mask
    with pytest.raises(ValueError):
        a[0, 0] = True
    other, _ = scene(rng, row0=60.0)
    for _ in range(4):
        b = m.step(other)
    assert b is not a and not np.array_equal(a, b) and not b.flags.writeable
    off = SkyMasker(SkyMaskConfig(enabled=False))
    assert off.step(img) is off.step(img) and off.step(img).all()


@pytest.mark.parametrize("shape", [(768, 1024), (4, 4), (60, 84), (62, 84), (61, 83), (3, 9)])
def test_area_quarter_equals_the_block_mean_rounded_and_opencv(rng: np.random.Generator, shape) -> None:
    """4x4 block sums ``S`` by hand: ``round(S / 16)`` with ties to even, as OpenCV's area resize;
    sizes 4 does not divide go to OpenCV itself."""
    import cv2

    from saa.enhance.skymask import area_quarter

    h, w = shape
    for img in (rng.integers(0, 256, shape, dtype=np.uint8), np.full(shape, 255, np.uint8),
                rng.choice(np.array([0, 1, 2, 254, 255], np.uint8), shape)):   # many exact ties
        got = area_quarter(img)
        ref = cv2.resize(img, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
        assert got.dtype == np.uint8 and np.array_equal(got, ref)
        assert np.array_equal(area_quarter(img, band_rows=8), ref)       # bands of any height
        assert np.array_equal(area_quarter(img, band_rows=6), ref)
        if h % 4 == 0 and w % 4 == 0:
            S = img.astype(np.int64).reshape(h // 4, 4, w // 4, 4).sum(axis=(1, 3))
            q, r = np.divmod(S, 16)
            by_hand = q + ((r > 8) | ((r == 8) & (q % 2 == 1)))   # ties to even
            assert np.array_equal(got, by_hand.astype(np.uint8))


def _deck_over_haze(rng: np.random.Generator, h: int = 256, w: int = 320) -> np.ndarray:
    """Cloud deck over haze, no terrain: smooth sky in the top 24 rows, a textured cloud deck on
    rows 24-150 with one smooth gap reaching from the top to row 90 (darkening downwards), and
    smooth haze (sky) below. The texture-only first pass finds sky in the top rows and the gap
    only, so the brightness line is fitted to rows 0-11 of 32 cell rows."""
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    img = 200.0 + 0.02 * yy + rng.normal(0, 1.0, (h, w))
    tex = np.kron(rng.uniform(-30, 30, (h // 4 + 1, w // 4 + 1)), np.ones((4, 4)))[:h, :w]
    img = np.where((yy >= 24) & (yy < 150), 185.0 + tex, img)
    gap = (yy < 90) & (np.abs(xx - 112) < 32)
    img = np.where(gap, 200.0 - 0.78 * yy + rng.normal(0, 1.0, (h, w)), img)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_cloud_deck_over_haze_is_sky_the_line_judges_its_reach_only(rng: np.random.Generator) -> None:
    """The line through the top rows and the gap falls by ~7 grey levels per cell row; carried
    to the bottom of the frame (``line_reach`` unlimited) it calls the haze ground and, with the
    deck above it, the ground check keeps the columns: nearly the whole frame is masked. Judged
    only within its reach, the haze is sky by texture and the deck a cloud above clear sky."""
    frames = [_deck_over_haze(rng) for _ in range(3)]
    new, old = SkyMasker(SkyMaskConfig(border_px=0)), SkyMasker(SkyMaskConfig(border_px=0, line_reach=1e4))
    for f in frames:
        m_new, m_old = new.step(f), old.step(f)
    assert m_new.all()
    assert m_old.mean() < 0.2 and not m_old[160:].any()       # the failure the reach removes


def test_groundness_beyond_the_reach_equals_a_loop_over_cells(rng: np.random.Generator) -> None:
    """``g[r, c] = max(T / T_thr, A / A_thr)`` with ``A = 0`` on rows below
    ``hi + line_reach (hi - lo)``, written cell by cell from the pieces of steps 1-3."""
    from saa.enhance.skymask import _column_boundary, _sky_line, groundness, line_reach_row

    for img in (_deck_over_haze(rng), scene(rng, row0=120)[0], scene(rng, row0=40, slope=0.2)[0]):
        T, I = cell_features(img)
        rows, cols = T.shape
        t_thr1 = max(4.0 * max(float(np.percentile(T, 25)), 1e-3), 1.5)
        b1 = _column_boundary((T / t_thr1).astype(np.float32), 4.0)
        sky1 = np.array([[r < b1[c] for c in range(cols)] for r in range(rows)])
        t_thr = max(4.0 * max(float(np.median(T[sky1])), 1e-3), 1.5)
        line, sigma, (lo, hi) = _sky_line(I, sky1)
        assert sky1[lo].any() and sky1[hi].any() and not sky1[:lo].any() and not sky1[hi + 1:].any()
        a_thr = max(6.0 * sigma, 20.0)
        for reach in (0.0, 0.5, 1.0, 3.0, None):
            last = math.inf if reach is None else hi + reach * (hi - lo)
            assert line_reach_row((lo, hi), reach) == last
            ref = np.zeros((rows, cols), np.float32)
            for r in range(rows):
                for c in range(cols):
                    a = abs(float(I[r, c]) - float(np.float32(line[r]))) if r <= last else 0.0
                    ref[r, c] = max(float(T[r, c]) / t_thr, a / a_thr)
            got, _ = groundness(img, line_reach=reach)
            np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)
