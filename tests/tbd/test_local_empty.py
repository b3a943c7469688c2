"""Tile-local filter with empty tile rows held at the prior (``TBDConfig.local_skip_empty``):
a loop reference of the rule, equality with the exact filter where no tile row is empty, and
bounds on what the rule changes where some are."""

from __future__ import annotations

import math

import numpy as np

from saa.tbd import TBDConfig
from saa.tbd.base import gaussian_kernel
from saa.tbd.local import LocalHMMFilter, positive_scale
from _tbd_helpers import loop_predict


def _noise(rng, shape):
    return np.abs(rng.normal(0, 1, shape)).astype(np.float32)


class _LoopSkip:
    """Obvious loop reference of one tiling with the rule of ``saa.tbd.local`` ("Empty tile rows"):
    tile rows outside the band from the first to the last tile row holding a non-zero input pixel
    keep the prior ``1 / A`` (before the prediction and after the update) and take
    ``N = sum_{p in t} b(p) / A``, the normaliser of the prior belief; the band is exact."""

    def __init__(self, cfg, shape, offset):
        H, W = shape
        n = cfg.tile_px
        self.n, self.o = n, offset
        self.ty, self.tx = -(-(H + offset) // n), -(-(W + offset) // n)
        self.CH, self.CW = self.ty * n, self.tx * n
        self.k = gaussian_kernel(cfg.patch_px, 0.0, cfg.spread_px)
        self.eps, self.beta, self.cfg = cfg.mixing, cfg.beta, cfg
        self.alpha = np.full((self.CH, self.CW), 1.0 / (n * n))
        self.gamma = np.zeros((self.ty, self.tx))

    def step(self, Y):
        H, W = Y.shape
        n, o, A = self.n, self.o, float(self.n * self.n)
        mc = self.cfg.measurement
        m, s = positive_scale(Y, stride_px=max(1, mc.stride_px // 2), clip_sigma=mc.clip_sigma)
        mu = mc.snr
        b = np.ones((self.CH, self.CW))
        e = np.clip(mu * (Y.astype(np.float64) - m) / s - mu * mu / 2, -mc.clip, min(mc.clip, mc.llr_max))
        b[o:o + H, o:o + W] = np.exp(e)
        rows = [i for i in range(H) if np.any(Y[i] != 0)]
        band = set(range((rows[0] + o) // n, (rows[-1] + o) // n + 1)) if rows else set()
        for t in range(self.ty):
            if t not in band:
                self.alpha[t * n:(t + 1) * n] = 1.0 / A
        pred = loop_predict(self.alpha, np.outer(self.k, self.k), self.eps, uniform=1.0 / A)
        u = b * pred
        for t in range(self.ty):
            for c in range(self.tx):
                sl = (slice(t * n, (t + 1) * n), slice(c * n, (c + 1) * n))
                if t in band:
                    N = u[sl].sum()
                    self.alpha[sl] = u[sl] / N
                else:
                    N = b[sl].sum() / A
                    self.alpha[sl] = 1.0 / A
                self.gamma[t, c] = self.beta * self.gamma[t, c] + (1 - self.beta) * math.log(N)


def test_empty_rows_match_the_loop_reference(rng):
    """Empty rows above and below the sky band, a target moving in it; the band changes."""
    cfg = TBDConfig(filter="local", tile_px=8, local_skip_empty=True)
    shape = (28, 20)                                     # tilings of 4 tile rows, padded
    f = LocalHMMFilter(cfg, shape)
    refs = [_LoopSkip(cfg, shape, 0), _LoopSkip(cfg, shape, 4)]
    for k in range(6):
        Y = _noise(rng, shape)
        Y[:6] = 0.0
        Y[18 - 3 * (k % 3):] = 0.0                        # the lower edge moves: rows leave and return
        Y[10, 3 + k] += 4.0
        f.step(Y)
        for r in refs:
            r.step(Y)
    for g, r in zip(f.grids, refs):
        np.testing.assert_allclose(g.gamma[0], r.gamma, rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(g.u[0], r.alpha, rtol=2e-3, atol=1e-7)


def test_without_empty_rows_the_results_are_the_exact_filters_to_the_bit(rng):
    shape = (48, 80)
    exact = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    skip = LocalHMMFilter(TBDConfig(filter="local", tile_px=16, local_skip_empty=True), shape)
    for k in range(6):
        Y = _noise(rng, shape)
        Y[::16] = 0.0                                    # empty rows inside tiles: no tile row empty
        Y[20, 10 + k] += 5.0
        a, b = exact.step(Y), skip.step(Y)
        np.testing.assert_array_equal(a.tile_statistic, b.tile_statistic)
        np.testing.assert_array_equal(a.posterior, b.posterior)
    for ga, gb in zip(exact.grids, skip.grids):
        np.testing.assert_array_equal(ga.u[0], gb.u[0])
        np.testing.assert_array_equal(ga.gamma, gb.gamma)


def test_empty_rows_change_the_sky_tiles_little_and_cannot_raise_the_ground(rng):
    """Ground on the lower 40 % of the frame: the tiles of the sky band keep the exact filter's
    statistics within 1e-3 (they differ only through the 2 px of belief read beyond the band);
    a held tile's ``ln N`` is at most 0 (``b(0) < 1``), so its statistic never rises."""
    shape, n = (160, 192), 32
    exact = LocalHMMFilter(TBDConfig(filter="local", tile_px=n), shape)
    skip = LocalHMMFilter(TBDConfig(filter="local", tile_px=n, local_skip_empty=True), shape)
    for k in range(12):
        Y = _noise(rng, shape)
        Y[96:] = 0.0
        Y[40, 50 + k] += 4.0
        before = [g.gamma.copy() for g in skip.grids]
        a, b = exact.step(Y), skip.step(Y)
        assert abs(a.statistic - b.statistic) < 1e-6
        for ge, gs, g0 in zip(exact.grids, skip.grids, before):
            r1 = (96 - 1 + gs.off) // n + 1              # the band: tile rows [0, r1)
            np.testing.assert_allclose(gs.gamma[0, :r1 - 1], ge.gamma[0, :r1 - 1], atol=1e-3)
            held = gs.gamma[0, r1:]
            assert np.all(held <= 0.9 * g0[0, r1:] + 1e-12)
            assert np.all(gs.log_norm[0, r1:] <= 0.0)
            np.testing.assert_array_equal(gs.u[0][r1 * n:], np.float32(1.0 / (n * n)))


def test_an_all_zero_input_holds_every_tile_at_the_prior(rng):
    shape = (64, 96)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=32, local_skip_empty=True), shape)
    Y = _noise(rng, shape)
    f.step(Y)
    out = f.step(np.zeros(shape, np.float32))
    for g in f.grids:
        np.testing.assert_array_equal(g.u[0], np.float32(1.0 / 32 ** 2))
    assert abs(float(out.posterior.astype(np.float64).sum()) - 1.0) < 1e-5
    for _ in range(8):                                   # and starts again from the prior
        Y = _noise(rng, shape)
        Y[10, 10] += 6.0
        out = f.step(Y)
    assert out.location_xy == (10.0, 10.0)
