"""Tile-local HMM filter: loop reference of the recursion, clutter capture, multi-target, detector path."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from saa.detect.detector import Detector, DetectorConfig
from saa.core.errors import ConfigError
from saa.tbd import HMMFilterBank, TBDConfig, make_filter
from saa.tbd.base import gaussian_kernel
from saa.tbd.local import LocalHMMFilter, positive_scale
from saa.detect.tiles import local_detections
from _tbd_helpers import loop_predict


def _noise(rng, shape):
    return np.abs(rng.normal(0, 1, shape)).astype(np.float32)


class _LoopLocal:
    """Obvious per-tile loop reference of one tiling (offset o, tile n) of the module docstring."""

    def __init__(self, cfg, shape, offset):
        H, W = shape
        n = cfg.tile_px
        self.n, self.o = n, offset
        self.ty = -(-(H + offset) // n)
        self.tx = -(-(W + offset) // n)
        self.CH, self.CW = self.ty * n, self.tx * n
        self.k = gaussian_kernel(cfg.patch_px, 0.0, cfg.spread_px)
        self.eps, self.beta, self.cfg = cfg.mixing, cfg.beta, cfg
        self.alpha = np.full((self.CH, self.CW), 1.0 / (n * n))
        self.gamma = np.zeros((self.ty, self.tx))

    def step(self, Y):
        H, W = Y.shape
        mc = self.cfg.measurement
        m, s = positive_scale(Y, stride_px=max(1, mc.stride_px // 2), clip_sigma=mc.clip_sigma)
        mu = mc.snr
        b = np.ones((self.CH, self.CW))
        e = np.clip(mu * (Y.astype(np.float64) - m) / s - mu * mu / 2, -mc.clip, min(mc.clip, mc.llr_max))
        b[self.o:self.o + H, self.o:self.o + W] = np.exp(e)
        pred = loop_predict(self.alpha, np.outer(self.k, self.k), self.eps, uniform=1.0 / (self.n * self.n))
        u = b * pred
        n = self.n
        for t in range(self.ty):
            for c in range(self.tx):
                blk = u[t * n:(t + 1) * n, c * n:(c + 1) * n]
                N = blk.sum()
                self.gamma[t, c] = self.beta * self.gamma[t, c] + (1 - self.beta) * np.log(N)
                self.alpha[t * n:(t + 1) * n, c * n:(c + 1) * n] = blk / N


def test_matches_loop_reference(rng):
    cfg = TBDConfig(filter="local", tile_px=8)
    shape = (12, 20)                                   # not whole tiles: padding is exercised
    f = LocalHMMFilter(cfg, shape)
    refs = [_LoopLocal(cfg, shape, 0), _LoopLocal(cfg, shape, 4)]
    for k in range(6):
        Y = _noise(rng, shape)
        Y[5, 3 + k] += 4.0
        f.step(Y)
        for r in refs:
            r.step(Y)
    for g, r in zip(f.grids, refs):
        np.testing.assert_allclose(g.gamma[0], r.gamma, rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(g.u[0], r.alpha, rtol=2e-3, atol=1e-7)


def test_every_tile_belief_sums_to_one(rng):
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (40, 56))
    for _ in range(5):
        f.step(_noise(rng, (40, 56)))
    for g in f.grids:
        s = g.sums(g.u[0])
        np.testing.assert_allclose(s, 1.0, rtol=1e-4)


def test_clutter_point_does_not_capture_the_belief(rng):
    """A strong persistent point captures the global bank; the local filter still finds the target."""
    shape = (64, 128)
    cfg_b, cfg_l = TBDConfig(filter="bank"), TBDConfig(filter="local", tile_px=32)
    bank, loc = HMMFilterBank(cfg_b, shape), LocalHMMFilter(cfg_l, shape)
    for k in range(25):
        Y = _noise(rng, shape)
        Y[16, 20] += 15.0                                # clutter
        Y[48, 100] += 3.5                                # dim target
        ob, ol = bank.step(Y), loc.step(Y)
    assert ob.location_xy == (20.0, 16.0)               # the chapter's bank follows the clutter
    det = local_detections(ol, 2.0, max_targets=3)
    xy = np.round(det.xy).tolist()
    assert [20.0, 16.0] in xy and [100.0, 48.0] in xy   # both are reported, each in its tile


def test_target_on_tile_corner_is_found_by_staggered_tiling(rng):
    shape = (64, 64)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=32), shape)
    for _ in range(20):
        Y = _noise(rng, shape)
        Y[31:33, 31:33] += 3.0                           # spread over the four-tile corner
        out = f.step(Y)
    g0, g1 = f.grids
    # the staggered tiling holds the whole target in one tile: more evidence
    assert g1.gamma.max() > g0.gamma.max()
    det = local_detections(out, 1.0)
    assert np.abs(det.xy[0] - 31.5).max() <= 1.0


def test_target_free_statistic_stays_below_a_dim_target(rng):
    shape = (96, 128)
    free = LocalHMMFilter(TBDConfig(filter="local", tile_px=32), shape)
    tgt = LocalHMMFilter(TBDConfig(filter="local", tile_px=32), shape)
    s_free, s_tgt = [], []
    for _ in range(40):
        Y = _noise(rng, shape)
        s_free.append(free.step(Y).statistic)
        Y = Y.copy()
        Y[40, 70] += 3.0
        s_tgt.append(tgt.step(Y).statistic)
    assert max(s_free) < 0.5 * min(s_tgt[20:])


def test_detector_per_tile_path_and_threshold():
    shape = (32, 64)
    rng = np.random.default_rng(0)
    f = make_filter(TBDConfig(filter="local", tile_px=16), shape)
    for _ in range(15):
        Y = np.abs(rng.normal(0, 1, shape)).astype(np.float32)
        Y[8, 5] += 6.0
        Y[20, 50] += 6.0
        out = f.step(Y)
    d = Detector(DetectorConfig(threshold=5.0), filter="local").step(out)
    assert sorted(np.round(d.xy).tolist()) == [[5.0, 8.0], [50.0, 20.0]]
    assert (d.score > 5.0).all() and d.statistic == out.statistic
    d1 = Detector(DetectorConfig(threshold=5.0, max_targets=1), filter="local").step(out)
    assert len(d1) == 1
    none = Detector(DetectorConfig(threshold=1e6), filter="local").step(out)
    assert len(none) == 0


def test_a_lost_target_is_not_declared_on_the_statistic_memory_alone(rng):
    """When a target vanishes its tile's statistic stays above the threshold for several
    frames (memory 1 / (1 - beta)); the recent-evidence test (``DetectorConfig.recent_llr_min``)
    stops the declarations within a few frames (r halves each frame once the evidence is
    gone), while the target was declared on every frame before."""
    shape = (64, 128)
    f = make_filter(TBDConfig(filter="local", tile_px=32), shape)
    on = Detector(DetectorConfig(threshold=4.0), filter="local")
    off = Detector(DetectorConfig(threshold=4.0, recent_llr_min=-np.inf), filter="local")
    n_on, n_off = [], []
    for k in range(40):
        Y = _noise(rng, shape)
        if k < 30:
            Y[20, 40] += 6.0
        out = f.step(Y)
        a, b = on.step(out), off.step(out)
        if 12 <= k < 30:
            assert len(a) == len(b) == 1 and np.allclose(a.xy, [[40.0, 20.0]], atol=1.0)
        if k >= 30:
            n_on.append(len(a))
            n_off.append(len(b))
    # r halves each frame once the evidence is gone: at most log2(r_30 / 1) frames more
    assert sum(n_on[4:]) == 0, n_on
    assert sum(n_off) >= sum(n_on) + 3, (n_off, n_on)   # the memory alone keeps declaring
    with pytest.raises(ConfigError, match="recent_llr_min"):
        DetectorConfig(recent_llr_min=float("nan"))


def test_shift_moves_the_belief(rng):
    shape = (48, 64)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    for _ in range(12):
        Y = _noise(rng, shape)
        Y[20, 20] += 6.0
        f.step(Y)
    M = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, 2.0]])
    f.shift(M)
    for g in f.grids:
        s = g.sums(g.u[0])
        np.testing.assert_allclose(s[s > 0], 1.0, rtol=1e-4)
        n, cy, cx = g.tile, g.off + 22, g.off + 23
        blk = g.u[0][cy // n * n:(cy // n + 1) * n, cx // n * n:(cx // n + 1) * n]
        assert g.u[0][cy, cx] == pytest.approx(blk.max(), rel=1e-6)   # moved by (3, 2)


def test_bank_patch_variant_runs(rng):
    f = LocalHMMFilter(TBDConfig(filter="local", local_patch="bank", tile_px=16), (32, 48))
    for k in range(10):
        Y = _noise(rng, (32, 48))
        Y[10, 5 + k // 2] += 5.0
        out = f.step(Y)
    det = local_detections(out, 1.0)
    assert np.abs(det.xy[0] - [9.0, 10.0]).max() <= 1.5


def test_bad_config():
    with pytest.raises(ConfigError, match="tile_px"):
        TBDConfig(filter="local", tile_px=4)
    with pytest.raises(ConfigError, match="local_patch"):
        TBDConfig(filter="local", local_patch="square")


def test_declarations_closer_than_a_tile_merge():
    from saa.tbd.local import LocalTBDOutput

    P = np.zeros((64, 128), np.float32)
    out = LocalTBDOutput(statistic=9.0, posterior=P, location_xy=(10.0, 10.0), tile_px=32,
                         tile_statistic=np.array([9.0, 8.0, 7.0]),
                         tile_xy=np.array([[10.0, 10.0], [40.0, 12.0], [100.0, 50.0]]),
                         tile_branch=np.zeros(3, np.int64))
    d = local_detections(out, 5.0, min_separation_px=8.0, refine="none")
    assert d.xy.tolist() == [[10.0, 10.0], [100.0, 50.0]]        # 30 px < one tile: merged
    assert d.score.tolist() == [9.0, 7.0]


def _positive_scale_ref(Y, stride_px, clip_sigma):
    """Obvious sigma clipping of the positive values in float64 (boolean masks, np.mean/std)."""
    v = Y[::stride_px, ::stride_px].astype(np.float64).ravel()
    sel = v[v > 0]
    if sel.size < 2:
        return 1.0, 1.0
    m, s = sel.mean(), sel.std()
    for _ in range(2):
        keep = v[(v > max(m - clip_sigma * s, 1e-30)) & (v <= m + clip_sigma * s)]
        if keep.size < 2:
            break
        m, s = keep.mean(), keep.std()
    return m, max(s, 1e-6 * max(1.0, abs(m)))


@pytest.mark.parametrize("stride, shape", [(1, (97, 131)), (2, (97, 131)), (3, (97, 131)),
                                           (2, (96, 128)), (4, (96, 128))])   # whole factors: the resize path
def test_positive_scale_matches_reference(rng, stride, shape):
    Y = np.abs(rng.normal(1.0, 2.0, shape)).astype(np.float32)
    Y[rng.random(Y.shape) < 0.3] = 0.0                  # gated pixels
    Y[rng.random(Y.shape) < 0.05] *= -1.0               # negative values are ignored too
    Y[10, 10] = 400.0                                   # an outlier the clipping removes
    got = positive_scale(Y, stride_px=stride, clip_sigma=3.0)
    np.testing.assert_allclose(got, _positive_scale_ref(Y, stride, 3.0), rtol=1e-9)
    assert positive_scale(np.zeros((8, 8), np.float32)) == (1.0, 1.0)


def test_tile_broadcasts_equal_the_expanded_factor_image(rng):
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=8), (20, 28))
    g = f.grids[1]                                       # offset tiling: a padded canvas
    u = rng.random(g.cshape, dtype=np.float32)
    t = rng.random((g.ty, g.tx))
    ref = u * np.kron(t.astype(np.float32), np.ones((8, 8), np.float32))   # obvious expansion
    np.testing.assert_array_equal(g.tile_product(u, t), ref)
    np.testing.assert_array_equal(g.tile_product(u, t), u * g.expand(t))
    with ThreadPoolExecutor(max_workers=1) as pool:                # lower tile rows on a thread
        np.testing.assert_array_equal(g.tile_product(u, t, pool), ref)
    g.scale_tiles(u, t)
    np.testing.assert_array_equal(u, ref)


def test_worker_thread_tiling_gives_the_sequential_results(rng):
    cfg = TBDConfig(filter="local", tile_px=16)
    seq = LocalHMMFilter(cfg, (48, 80), parallel=False)
    par = LocalHMMFilter(cfg, (48, 80), parallel=True)
    assert not LocalHMMFilter(cfg, (256, 256)).parallel              # sequential unless asked
    for k in range(8):
        Y = _noise(rng, (48, 80))
        Y[20, 10 + k] += 5.0
        a, b = seq.step(Y), par.step(Y)
        np.testing.assert_array_equal(a.tile_statistic, b.tile_statistic)
        np.testing.assert_array_equal(a.posterior, b.posterior)
    for ga, gb in zip(seq.grids, par.grids):
        np.testing.assert_array_equal(ga.u[0], gb.u[0])


def test_tile_sums_equal_an_explicit_loop(rng):
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (40, 56))
    for g in f.grids:
        u = rng.random(g.cshape).astype(np.float32)
        ref = np.array([[u[a * g.tile:(a + 1) * g.tile, c * g.tile:(c + 1) * g.tile].astype(np.float64).sum()
                         for c in range(g.tx)] for a in range(g.ty)])
        np.testing.assert_allclose(g.sums(u), ref, rtol=1e-12)
        np.testing.assert_allclose(g.sums(u[:, ::-1]), g.sums(u[:, ::-1].copy()), rtol=1e-12)


@pytest.mark.parametrize("shape", [(40, 56), (48, 64), (33, 47)])
def test_image_part_tile_sums_equal_an_explicit_loop(rng, shape):
    """image_sums: each tile's sum over the pixels of the image (the padding left out)."""
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    H, W = shape
    for g in f.grids:
        u = rng.random(g.cshape).astype(np.float32)
        ref = np.zeros((g.ty, g.tx))
        for i in range(g.cshape[0]):
            for j in range(g.cshape[1]):
                if g.off <= i < g.off + H and g.off <= j < g.off + W:
                    ref[i // g.tile, j // g.tile] += float(u[i, j])
        np.testing.assert_allclose(g.image_sums(u), ref, rtol=1e-9, atol=1e-9)


def test_posterior_sums_to_one_over_the_image(rng):
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (40, 56))
    for k in range(6):
        Y = _noise(rng, (40, 56))
        Y[30, 40] += 5.0
        out = f.step(Y)
        assert abs(float(out.posterior.astype(np.float64).sum()) - 1.0) < 1e-5
    assert out.location_xy == (40.0, 30.0)


def test_kept_outputs_keep_their_posterior(rng):
    """The posterior canvases are reused only once no output holds them: every kept output's
    posterior stays what it was, and equals a fresh filter's run to the bit."""
    cfg = TBDConfig(filter="local", tile_px=16)
    Ys = [_noise(rng, (48, 64)) for _ in range(6)]
    for Y in Ys:
        Y[20, 30] += 5.0
    f, g = LocalHMMFilter(cfg, (48, 64)), LocalHMMFilter(cfg, (48, 64))
    kept = []
    for k, Y in enumerate(Ys):
        out = f.step(Y)
        if k % 2 == 0:
            kept.append((out, out.posterior.copy()))        # every other output kept
        ref = g.step(Y).posterior.copy()                   # the other filter's let go at once
        np.testing.assert_array_equal(out.posterior, ref)
        del out
    for out, post in kept:
        np.testing.assert_array_equal(out.posterior, post)
