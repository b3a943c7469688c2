"""Clutter front end: edge gate, texture gate, censored CFAR vs loop references, behaviour on clouds."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from saa.enhance import clutter as C
from saa.enhance.clutter import cfar, gates, levels
from saa.enhance.enhancer import EnhanceConfig, Enhancer
from saa.enhance.morphology import bottom_hat, enhance
from saa.core.errors import ConfigError


def _sky(rng, shape=(96, 128), sigma=2.0, target=None, contrast=10.0, cloud=None):
    """uint8 sky 150 + noise; optional dark dot at target=(x, y); optional bright cloud box."""
    H, W = shape
    img = 150.0 + rng.normal(0, sigma, shape)
    if cloud is not None:
        x0, y0, x1, y1 = cloud
        img[y0:y1, x0:x1] += 70.0
    if target is not None:
        x, y = target
        img[y, x] -= contrast
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _ring_loop(Y, m, window, guard):
    """Obvious loop reference of the censored ring mean of m Y^2 over m (zero outside)."""
    H, W = Y.shape
    hw, hg = window // 2, guard // 2
    out = np.zeros((H, W))
    for i in range(H):
        for j in range(W):
            num = den = 0.0
            for a in range(i - hw, i + hw + 1):
                for b in range(j - hw, j + hw + 1):
                    if not (0 <= a < H and 0 <= b < W):
                        continue
                    if abs(a - i) <= hg and abs(b - j) <= hg:
                        continue
                    num += m[a, b] * Y[a, b] ** 2
                    den += m[a, b]
            out[i, j] = num / max(den, 1e-3 * (window * window - guard * guard))
    return out


def _mask_reference(img, c):
    """The gates m of one frame through the generic (full-resolution) path: edge gate,
    texture gate, border guard."""
    m = C.edge_gate(img, levels=c.levels, grad_thr_grey_px=c.grad_thr_grey_px,
                    gate_radius_px=c.gate_radius_px, guard_px=c.gate_guard_px)
    m = m * C.texture_gate(img, m, texture_k=c.texture_k, window_px=c.texture_window_px,
                           guard_px=c.texture_guard_px)
    b = c.border_px
    m[:b] = m[-b:] = 0.0
    m[:, :b] = 0.0
    m[:, -b:] = 0.0
    return m


def _cfar_reference(Y, m, c):
    return C.cfar_normalise(Y, m, window_px=c.cfar_window_px, guard_px=c.cfar_guard_px,
                            decimate=c.cfar_decimate, floor_fraction=c.floor_fraction)


def test_cfar_matches_loop_reference(rng):
    Y = np.abs(rng.normal(0, 2.0, (20, 24))).astype(np.float32)
    m = (rng.random((20, 24)) > 0.3).astype(np.float32)
    z = C.cfar_normalise(Y, m, window_px=7, guard_px=3, decimate=1, floor_fraction=0.0)
    var = _ring_loop(Y.astype(np.float64), m.astype(np.float64), 7, 3)
    g_rms = np.sqrt((m * Y.astype(np.float64) ** 2).sum() / m.sum())
    ref = m * Y / np.sqrt(np.maximum(var, (1e-6) ** 2 if g_rms == 0 else 1e-12))
    np.testing.assert_allclose(z, ref, rtol=2e-4, atol=1e-5)


def test_cfar_unit_rms_and_scale_invariant(rng):
    Y = np.abs(rng.normal(0, 3.0, (128, 160))).astype(np.float32)
    z1 = C.cfar_normalise(Y, window_px=33, guard_px=9, decimate=2)
    z2 = C.cfar_normalise(7.0 * Y, window_px=33, guard_px=9, decimate=2)
    np.testing.assert_allclose(z1, z2, rtol=1e-4, atol=1e-5)
    inner = z1[32:-32, 32:-32]
    assert np.sqrt(np.mean(inner ** 2)) == pytest.approx(1.0, abs=0.05)
    assert Y.min() >= 0 and z1.min() >= 0


def test_cfar_censoring_keeps_clear_sky_scale_next_to_clutter(rng):
    """Gated clutter beside the cell must not inflate the cell's scale (censoring)."""
    Y = np.abs(rng.normal(0, 1.0, (64, 64))).astype(np.float32)
    Y[:, 40:] += 50.0                                   # clutter region
    m = np.ones_like(Y)
    m[:, 38:] = 0.0                                     # gated
    z_c = C.cfar_normalise(Y, m, window_px=33, guard_px=9, decimate=1)
    z_u = C.cfar_normalise(Y, None, window_px=33, guard_px=9, decimate=1)
    cell = np.s_[20:44, 20:30]                          # clear sky within a window of the clutter
    assert np.sqrt(np.mean(z_c[cell] ** 2)) == pytest.approx(1.0, abs=0.2)
    assert np.sqrt(np.mean(z_u[cell] ** 2)) < 0.3       # uncensored: the clutter sets the scale
    assert (z_c[:, 38:] == 0).all()


def test_edge_strength_of_a_ramp_is_its_slope():
    ramp = np.tile(np.arange(128, dtype=np.float32) * 0.75, (64, 1))
    G = C.edge_strength(ramp, levels=2)
    assert np.median(G[4:-4, 4:-4]) == pytest.approx(0.75, rel=1e-3)
    G1 = C.edge_strength(ramp, levels=1)
    assert np.median(G1[4:-4, 4:-4]) == pytest.approx(0.75, rel=1e-3)


def test_edge_gate_removes_cloud_edge_keeps_clear_target(rng):
    img = _sky(rng, target=(20, 48), cloud=(80, 0, 128, 96))
    m = C.edge_gate(img)
    assert m[48, 20] == 1.0                              # the target in clear sky
    assert (m[:, 76:84] == 0).all()                      # the cloud edge and its neighbourhood
    assert m.dtype == np.float32 and m.shape == img.shape


def test_texture_gate_flags_textured_cloud_not_target(rng):
    H, W = 96, 128
    img = 150.0 + rng.normal(0, 2.0, (H, W))
    import cv2

    tex = cv2.resize(rng.random((24, 16), dtype=np.float32), (64, H), interpolation=cv2.INTER_CUBIC)
    img[:, 64:] += 60.0 + 12.0 * (tex - 0.5)             # textured cloud on the right half
    img[48, 20] -= 10.0                                  # SNR-5 target on the left
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    m = C.texture_gate(img)
    assert m[48, 20] == 1.0
    assert m[20:80, 90:120].mean() < 0.1


def test_clutter_measure_suppresses_corner_keeps_target(rng):
    """A sky gap in a cloud beats the target in BH but not after the front end."""
    img = _sky(rng, target=(24, 48), cloud=(70, 20, 128, 80))
    img[24:26, 74:76] = 150                              # a 2x2 gap of sky near the cloud corner
    B = bottom_hat(img)
    assert B[22:28, 72:78].max() > 4 * B[46:51, 22:27].max()
    z = C.clutter_measure(img, B)
    assert z[22:28, 72:78].max() == 0.0
    assert z[48, 24] > 3.0 and z[48, 24] >= np.quantile(z, 0.999)


def test_border_guard_and_shapes(rng):
    img = _sky(rng)
    z = C.clutter_measure(img, bottom_hat(img), C.ClutterConfig(border_px=4))
    assert z.dtype == np.float32 and z.shape == img.shape
    assert (z[:4] == 0).all() and (z[:, -4:] == 0).all()
    with pytest.raises(ValueError, match="shape"):
        C.clutter_measure(img, np.zeros((10, 10), np.float32))


def test_enhancer_applies_front_end_only_when_enabled(rng):
    img = _sky(rng, target=(30, 30))
    plain = Enhancer(EnhanceConfig()).step(img)
    np.testing.assert_array_equal(plain, bottom_hat(img))
    cfg = EnhanceConfig(clutter=C.ClutterConfig(enabled=True))
    np.testing.assert_array_equal(Enhancer(cfg).step(img), C.clutter_measure(img, plain, cfg.clutter))


@pytest.mark.parametrize("method", ["bottom_hat", "cmo"])
def test_uint8_morphology_and_an_output_buffer_give_the_same_z(rng, method):
    """The enhancer hands a uint8 frame's morphology to the front end as uint8 and may write
    z into a caller's buffer: the same z to the bit as from the float morphology."""
    img = _sky(rng, target=(30, 30))
    c = C.ClutterConfig(enabled=True)
    Yf = Enhancer(EnhanceConfig(method=method)).step(img)
    Y8 = enhance(img, method=method, as_float=False)
    assert Y8.dtype == np.uint8 and np.array_equal(Y8, Yf)
    morph = lambda q: enhance(q, method=method)              # noqa: E731 - the coarse levels'
    want = C.clutter_measure(img, Yf, c, morph=morph)
    np.testing.assert_array_equal(C.clutter_measure(img, Y8, c, morph=morph), want)
    enh = Enhancer(EnhanceConfig(method=method, clutter=c))
    buf = np.full(img.shape, np.nan, np.float32)
    z = enh.step(img, out=buf)
    assert z is buf
    np.testing.assert_array_equal(z, want)
    bad = np.empty(img.shape, np.float64)                  # not float32: a new array instead
    z2 = Enhancer(EnhanceConfig(method=method, clutter=c)).step(img, out=bad)
    assert z2 is not bad and np.array_equal(z2, want)


@pytest.mark.parametrize("kw,match", [
    ({"cfar_window_px": 32}, "cfar_window_px"),
    ({"cfar_window_px": 9, "cfar_guard_px": 9}, "cfar_guard_px"),
    ({"grad_thr_grey_px": -1.0}, "grad_thr_grey_px"),
    ({"large_px": 8}, "large_px"),
    ({"enabled": "yes"}, "enabled"),
])
def test_bad_config_names_the_field(kw, match):
    with pytest.raises(ConfigError, match=match):
        C.ClutterConfig(**kw)


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_half_resolution_path_equals_generic_path(rng, levels):
    """The fast path (masks at half resolution) gives the generic path's result."""
    img = _sky(rng, shape=(96, 128), target=(30, 40), cloud=(70, 10, 128, 60))
    B = bottom_hat(img)
    cfg = C.ClutterConfig(levels=levels, scales=0)
    fast = C.clutter_measure(img, B, cfg)
    slow = _cfar_reference(B, _mask_reference(img, cfg), cfg)
    np.testing.assert_allclose(fast, slow, rtol=1e-4, atol=1e-5)
    assert (fast == 0).sum() == (slow == 0).sum()                # the same pixels gated


def test_row_bands_on_a_worker_thread_give_the_same_result(rng):
    img = _sky(rng, shape=(256, 320), target=(100, 140), cloud=(180, 10, 320, 120))
    B = bottom_hat(img)
    cfg = C.ClutterConfig(enabled=True)
    par = C.ClutterFilter(cfg, parallel=True)
    a = par.step(img, B)
    assert par._pool is not None
    np.testing.assert_array_equal(a, C.ClutterFilter(cfg, parallel=False).step(img, B))
    np.testing.assert_array_equal(a, C.clutter_measure(img, B, cfg))


# --- resolved-object channels: edge gate guard, pyramid levels --------------------------------


def _ring_max_loop(G, r, g):
    """Obvious loop reference: max of G over offsets |d| <= r (Chebyshev) with |d| > g (g = 0: all),
    borders replicated."""
    H, W = G.shape
    out = np.empty_like(G)
    for i in range(H):
        for j in range(W):
            best = -np.inf
            for a in range(-r, r + 1):
                for b in range(-r, r + 1):
                    if g > 0 and max(abs(a), abs(b)) <= g:
                        continue
                    best = max(best, G[min(max(i + a, 0), H - 1), min(max(j + b, 0), W - 1)])
            out[i, j] = best
    return out


@pytest.mark.parametrize("radius, guard", [(8, 0), (8, 4), (12, 8), (12, 4), (4, 0)])
def test_gate_max_matches_loop_reference(rng, radius, guard):
    G = rng.random((13, 17)).astype(np.float32)
    r = int(np.ceil(radius / 4))
    g = min(int(np.ceil(guard / 4)), r - 1) if guard else 0
    np.testing.assert_array_equal(gates._gate_max(G, radius, guard, 2), _ring_max_loop(G, r, g))


def _blob_sky(rng, shape=(128, 160), blob=None, contrast=40.0, cloud=None):
    H, W = shape
    img = 150.0 + rng.normal(0, 2.0, shape)
    if cloud is not None:
        x0, y0, x1, y1 = cloud
        img[y0:y1, x0:x1] += 60.0
    if blob is not None:
        x0, y0, x1, y1 = blob
        img[y0:y1, x0:x1] -= contrast
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_edge_gate_guard_spares_compact_object_not_cloud_edge(rng):
    """A 10x3 dark object gates itself without a guard, not with one; a long edge gates both ways."""
    img = _blob_sky(rng, blob=(40, 60, 50, 63), cloud=(110, 0, 160, 128))
    plain = C.edge_gate(img, gate_radius_px=12)
    guarded = C.edge_gate(img, gate_radius_px=12, guard_px=8)
    assert plain[61, 45] == 0.0 and guarded[61, 45] == 1.0
    assert (plain[:, 106:114] == 0).all() and (guarded[:, 106:114] == 0).all()


def _multiscale_reference(img, cfg):
    """Slow obvious reference of clutter_measure with scales: every level through the generic
    (full-resolution masks) path with scipy's grey closing, upsampled level by level."""
    import cv2
    from scipy import ndimage

    def bh(q):
        q = q.astype(np.float64)
        h = ndimage.grey_closing(q, size=(1, 5), mode="nearest") - q
        v = ndimage.grey_closing(q, size=(5, 1), mode="nearest") - q
        return np.minimum(h, v).astype(np.float32)

    def level(q, c):
        return _cfar_reference(bh(q), _mask_reference(q, c), c)

    pyr = [img]
    for _ in range(cfg.scales):
        pyr.append(cv2.pyrDown(pyr[-1]))
    acc = level(pyr[-1], cfg.level_config())
    for q in pyr[-2:0:-1]:
        zl = level(q, cfg.level_config())
        acc = np.maximum(zl, cv2.resize(acc, (zl.shape[1], zl.shape[0]), interpolation=cv2.INTER_LINEAR))
    g = ndimage.gaussian_filter(acc.astype(np.float64), 1.0, mode="nearest", truncate=2.0)
    peaks = np.where(g >= ndimage.maximum_filter(g, size=5, mode="nearest"),
                     ndimage.maximum_filter(acc, size=3, mode="nearest"), 0.0).astype(np.float32)
    up = cv2.resize(peaks, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
    return np.maximum(level(img, cfg), up - cfg.scale_offset)


@pytest.mark.parametrize("shape", [(256, 320), (251, 319)])   # exact 2x pyramid, and odd sides
def test_multiscale_matches_slow_reference(rng, shape):
    img = _blob_sky(rng, shape=shape, blob=(100, 120, 112, 124), cloud=(220, 0, 320, 90))
    img[40, 60] = 130                                     # a point target too
    cfg = C.ClutterConfig(scales=2)
    fast = C.ClutterFilter(cfg).step(img, bottom_hat(img))
    ref = _multiscale_reference(img, cfg)
    assert (ref > C.clutter_measure(img, bottom_hat(img), C.ClutterConfig(scales=0)) + 1).any()
    np.testing.assert_allclose(fast, ref, rtol=1e-4, atol=1e-4)


def test_multiscale_keeps_point_target_and_finds_resolved_one(rng):
    """Point target and clear-sky noise unchanged by the levels; a 12x4 object that the 5 px line
    pair removes is strong in the combined output; the cloud edge stays gated."""
    img = _blob_sky(rng, shape=(256, 320), blob=(100, 120, 112, 124), cloud=(220, 0, 320, 256))
    img[60, 60] = np.uint8(img[60, 60] - 10)
    B = bottom_hat(img)
    z0 = C.clutter_measure(img, B, C.ClutterConfig(scales=0))
    z = C.clutter_measure(img, B, C.ClutterConfig(scales=2))
    assert (z >= z0).all()
    assert z[60, 60] == z0[60, 60] and z0[60, 60] > 3.0
    sky = np.s_[10:50, 10:200]                            # clear sky away from both objects
    assert np.mean(z[sky] != z0[sky]) < 0.01
    assert z0[118:126, 98:114].max() < 3.0 < 6.0 < z[118:126, 98:114].max()
    assert z[:, 212:228].max() == 0.0                     # the cloud edge and its neighbourhood


def test_multiscale_uses_the_enhancers_morphology(rng):
    """The levels run the enhancer's own transform (here the top-hat: a bright object)."""
    img = _blob_sky(rng, shape=(256, 320), blob=(100, 120, 112, 124), contrast=-40.0)
    cfg = EnhanceConfig(method="top_hat", clutter=C.ClutterConfig(enabled=True, scales=2))
    z = Enhancer(cfg).step(img)
    assert z[118:126, 98:114].max() > 6.0


@pytest.mark.parametrize("kw, match", [
    ({"gate_guard_px": 8}, "gate_guard_px"),
    ({"scale_gate_guard_px": 12}, "gate_guard_px"),
    ({"scales": 5}, "scales"),
    ({"scale_offset": -1.0}, "scale_offset"),
    ({"texture_guard_px": 31}, "texture_guard_px"),
    ({"scale_texture_k": -1.0}, "scale_texture_k"),
])
def test_bad_scale_config_names_the_field(kw, match):
    with pytest.raises(ConfigError, match=match):
        C.ClutterConfig(**kw)


# --- kept gates (gate_every) ------------------------------------------------------------------


def test_kept_gates_apply_to_the_frames_between_updates(rng):
    """gate_every = 3: frames 0 and 3 get new gates, frames 1, 2 (4) those of frame 0 (3); the
    CFAR scale is each frame's own: z_k = cfar(Y_k, m_k'). Checked against the generic path."""
    cfg = C.ClutterConfig(enabled=True, scales=0, gate_every=3)
    frames = [_sky(rng, shape=(96, 128), target=(30 + 2 * k, 40), cloud=(70 + k, 10, 128, 60))
              for k in range(5)]
    f = C.ClutterFilter(cfg)
    for k, img in enumerate(frames):
        B = bottom_hat(img)
        z = f.step(img, B)
        if k in (0, 3):
            np.testing.assert_array_equal(z, C.clutter_measure(img, B, cfg))
            m = _mask_reference(img, cfg)
        else:
            ref = _cfar_reference(B, m, cfg)
            np.testing.assert_allclose(z, ref, rtol=1e-4, atol=1e-5)
            assert not np.allclose(z, C.clutter_measure(img, B, cfg))   # the cloud edge moved


def test_kept_gates_hold_at_the_coarse_levels_too(rng):
    """With the pyramid levels: between updates every level keeps its gates m_l and takes its
    CFAR scale from the frame: z_l = cfar(Y_l, m_l) (the refresh on a resolved object off)."""
    cfg = C.ClutterConfig(enabled=True, gate_every=2, gate_refresh_z=1e6)
    a = _blob_sky(rng, shape=(256, 320), blob=(100, 120, 112, 124), cloud=(220, 0, 320, 90))
    b = _blob_sky(rng, shape=(256, 320), blob=(104, 120, 116, 124), cloud=(200, 0, 320, 120))
    f = C.ClutterFilter(cfg)
    f.step(a, bottom_hat(a))
    kept = f._kept
    z = f.step(b, bottom_hat(b))
    cl = cfg.level_config()
    B = bottom_hat(b)
    z0 = B * cfar._level_cfar(B, kept.mask0, cfg, {})
    q1 = cv2.pyrDown(b)
    q2 = cv2.pyrDown(q1)
    zl = [bottom_hat(q) * cfar._level_cfar(bottom_hat(q), m, cl, {}) for q, m in zip((q1, q2), kept.coarse)]
    acc = np.maximum(zl[0], cv2.resize(zl[1], (zl[0].shape[1], zl[0].shape[0]),
                                       interpolation=cv2.INTER_LINEAR))
    up = cv2.resize(levels._peaks(acc), (320, 256), interpolation=cv2.INTER_NEAREST) - cfg.scale_offset
    np.testing.assert_allclose(z, np.maximum(z0, up), rtol=1e-5, atol=1e-5)
    assert not np.allclose(z, C.clutter_measure(b, B, cfg))
    # the resolved-object strength kept for the refresh rule: max P(a_1) - delta where positive
    assert f._kept.resolved_z == pytest.approx(max(float(up.max()), 0.0), rel=1e-6)


def _gauss_sky(rng, shape, sigma_px, contrast, cloud_x0):
    """Sky with a smooth dark blob (a resolved aircraft) at the centre and a cloud at the left."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    img = 150.0 + rng.normal(0, 2.0, shape) - contrast * np.exp(
        -((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / (2 * sigma_px ** 2))
    img[:, :cloud_x0] += 60.0
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_a_strong_resolved_object_refreshes_the_coarse_gates(rng):
    """Kept coarse gates cannot follow a resolved aircraft that grows: after a frame whose
    levels l >= 1 gave more than gate_refresh_z, the next frame computes new coarse gates
    (those of a fresh frame); the full level's are kept until the gate_every-th frame. On a
    sky without such an object both are kept."""
    cfg = C.ClutterConfig(enabled=True, gate_every=4)
    cl = cfg.level_config()
    for contrast, refreshed in ((20.0, True), (0.0, False)):
        f = C.ClutterFilter(cfg)
        for k in range(4):
            img = _gauss_sky(rng, (256, 320), 3.0 + 0.5 * k, contrast, 40 + 16 * k)
            f.step(img, bottom_hat(img))
            if k == 0:
                first = f._kept
                continue
            assert f._kept.mask0 is first.mask0
            q1 = cv2.pyrDown(img)
            for m, m_first, q in zip(f._kept.coarse, first.coarse, (q1, cv2.pyrDown(q1))):
                if refreshed:
                    np.testing.assert_array_equal(m.m, gates._level_mask(q, q.shape, cl).m)
                else:
                    assert m is m_first
            assert (f._kept.resolved_z > cfg.gate_refresh_z) == refreshed
        assert f.gate_updates == 1


def test_kept_gates_refresh_and_reset(rng):
    cfg = C.ClutterConfig(enabled=True, gate_every=4)                # with the pyramid levels
    a = _blob_sky(rng, shape=(256, 320), blob=(100, 120, 112, 124), cloud=(220, 0, 320, 90))
    b = _blob_sky(rng, shape=(256, 320), blob=(140, 60, 152, 64), cloud=(180, 0, 320, 200))
    f = C.ClutterFilter(cfg)
    f.step(a, bottom_hat(a))
    kept = f.step(b, bottom_hat(b))
    fresh = C.clutter_measure(b, bottom_hat(b), cfg)
    assert not np.array_equal(kept, fresh)
    np.testing.assert_array_equal(f.step(b, bottom_hat(b), refresh=True), fresh)
    f.reset()
    np.testing.assert_array_equal(f.step(b, bottom_hat(b)), fresh)
    e = Enhancer(EnhanceConfig(clutter=cfg))
    e.step(a)
    np.testing.assert_array_equal(e.step(b, refresh=True), fresh)
    e.reset()
    np.testing.assert_array_equal(e.step(b), fresh)


def test_kept_gates_follow_a_new_frame_size(rng):
    f = C.ClutterFilter(C.ClutterConfig(enabled=True, gate_every=5))
    a, b = _sky(rng, shape=(96, 128)), _sky(rng, shape=(128, 160))
    f.step(a, bottom_hat(a))
    np.testing.assert_array_equal(f.step(b, bottom_hat(b)),
                                  C.clutter_measure(b, bottom_hat(b), f.cfg))


def test_gate_every_is_validated():
    with pytest.raises(ConfigError, match="gate_every"):
        C.ClutterConfig(gate_every=0)
    with pytest.raises(ConfigError, match="gate_refresh_z"):
        C.ClutterConfig(gate_refresh_z=-1.0)


def _spotted_level(rng, shape, spots):
    """A level output: |noise| plus ``spots`` small 3x5 raised patches of random height."""
    a = np.abs(rng.normal(0, 0.8, shape)).astype(np.float32)
    for _ in range(spots):
        y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        a[max(0, y - 1):y + 2, max(0, x - 2):x + 3] += rng.uniform(2, 8)
    return a


@pytest.mark.parametrize("spots", [0, 1, 3, 400])
def test_peaks_above_equals_peaks_where_it_matters(rng, spots):
    """The bounding-box shortcut gives _peaks' values wherever they exceed delta."""
    a = _spotted_level(rng, (60, 80), spots)
    full = levels._peaks(a)
    got = levels._peaks_above(a, 3.0)
    if got is None:
        assert (a <= 3.0).all() and (full <= 3.0).all()
        return
    hot = full > 3.0
    np.testing.assert_array_equal(got > 3.0, hot)
    np.testing.assert_array_equal(got[hot], full[hot])
    # the point form used on the 2x2 fast path: the same pixels (row-major) and values
    pts = levels._peak_points(a, 3.0)
    ys, xs = np.nonzero(hot)
    if pts is None:
        assert not hot.any()
    else:
        np.testing.assert_array_equal(pts[0], xs)
        np.testing.assert_array_equal(pts[1], ys)
        np.testing.assert_array_equal(pts[2], full[hot])


@pytest.mark.parametrize("spots", [0, 1, 3, 400])
def test_add_resolved_fast_path_equals_the_upsampled_maximum(rng, spots):
    """z = max(z, up_0(P(acc)) - delta) with up_0 the 2x2 block copy, written out directly."""
    acc = _spotted_level(rng, (30, 40), spots)
    z = rng.uniform(0, 4, (60, 80)).astype(np.float32)
    P = levels._peaks(acc)
    ref = np.maximum(z, np.kron(P, np.ones((2, 2), np.float32)) - 3.0)
    got = z.copy()
    strength = levels._add_resolved(got, acc, 3.0)
    np.testing.assert_array_equal(got, ref)
    assert strength == pytest.approx(max(float(P.max()) - 3.0, 0.0))


# --- the fused fast path: z = g Y without the gain image -----------------------------------------


@pytest.mark.parametrize("shape", [(96, 128), (256, 320)])
@pytest.mark.parametrize("decimate", [2, 4])
def test_fused_z_equals_the_gain_times_y_to_the_bit(rng, shape, decimate):
    """For a uint8 Y on the fast path, z from :func:`cfar._z_half` (the gates applied to Y as a
    0/255 mask) equals Y times the gain :func:`cfar._gain_half` to the bit, on a worker thread
    too, and the generic path's gain (full-resolution gates) within rounding."""
    from concurrent.futures import ThreadPoolExecutor

    H, W = shape
    img = _sky(rng, shape=shape, target=(30, 40), cloud=(W // 2, 10, W, H // 2))
    Y = enhance(img, as_float=False)
    cfg = C.ClutterConfig(enabled=True, scales=0, cfar_decimate=decimate)
    mask = gates._level_mask(img, Y.shape, cfg)
    assert mask.half and 0.0 < mask.m.mean() < 1.0          # gated and clear sky both
    want = Y.astype(np.float32) * cfar._gain_half(Y, mask, cfg, {})
    np.testing.assert_array_equal(cfar._z_half(Y, mask, cfg, {}, None, np.empty(Y.shape, np.float32)), want)
    with ThreadPoolExecutor(1) as pool:
        z = cfar._z_half(Y, mask, cfg, {}, pool, np.full(Y.shape, np.nan, np.float32))
    np.testing.assert_array_equal(z, want)
    m_full = cv2.resize(mask.m, (W, H), interpolation=cv2.INTER_NEAREST)
    np.testing.assert_array_equal(mask.m8, (255 * m_full).astype(np.uint8))
    slow = _cfar_reference(Y.astype(np.float32), _mask_reference(img, cfg), cfg)
    np.testing.assert_allclose(z, slow, rtol=1e-4, atol=1e-5)
    assert ((z == 0) == (slow == 0)).all()


def test_front_end_output_is_reused_only_once_let_go(rng):
    """:class:`ClutterFilter` writes each frame's z into an array no caller holds: a kept z is
    never overwritten, one let go is written again."""
    f = C.ClutterFilter(C.ClutterConfig(enabled=True))
    imgs = [_sky(rng, shape=(96, 128), target=(30 + k, 40)) for k in range(3)]
    z0 = f.step(imgs[0], bottom_hat(imgs[0]))
    keep, addr0 = z0.copy(), z0.__array_interface__["data"][0]
    z1 = f.step(imgs[1], bottom_hat(imgs[1]))
    assert z1 is not z0 and np.array_equal(z0, keep)        # z0 still held: not written
    np.testing.assert_array_equal(z1, C.clutter_measure(imgs[1], bottom_hat(imgs[1]), f.cfg))
    del z0
    z2 = f.step(imgs[2], bottom_hat(imgs[2]))
    assert z2.__array_interface__["data"][0] == addr0       # z0 let go: its array again
    np.testing.assert_array_equal(z2, C.clutter_measure(imgs[2], bottom_hat(imgs[2]), f.cfg))
    assert not np.array_equal(z1, z2)
