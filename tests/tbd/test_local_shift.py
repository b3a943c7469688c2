"""Re-basing the tile-local filter: the tile statistics move with the belief peaks they belong to."""

from __future__ import annotations

import numpy as np
import pytest

from saa.detect.tiles import local_detections
from saa.tbd import TBDConfig
from saa.tbd.local import LocalHMMFilter, carry_statistics, tile_peaks


def _noise(rng, shape):
    return np.abs(rng.normal(0, 1, shape)).astype(np.float32)


def _canvas_map(M, off):
    """The image map ``M`` (2x3 or 3x3) in canvas pixels (padding ``off`` on both sides), 3x3."""
    M3 = np.vstack([M, [0.0, 0.0, 1.0]]) if np.shape(M) == (2, 3) else np.asarray(M, float)
    T = np.array([[1.0, 0, off], [0, 1.0, off], [0, 0, 1.0]])
    return T @ M3 @ np.linalg.inv(T)


def _carry_reference(g, M3, u, stat, shape, key):
    """Obvious loop over the old tiles: peak pixel, its image under ``M3``, the new tile there;
    the largest ``key`` (then the highest peak) wins a new tile; tiles given none take the old
    statistics' median."""
    H, W = shape
    n, o = g.tile, g.off
    best = {}
    img = np.full(u.shape, -1.0)
    img[o:o + H, o:o + W] = u[o:o + H, o:o + W]             # peaks in the image part only
    for ty in range(g.ty):
        for tx in range(g.tx):
            blk = img[ty * n:(ty + 1) * n, tx * n:(tx + 1) * n]
            i, j = np.unravel_index(int(np.argmax(blk)), blk.shape)
            q = M3 @ np.array([tx * n + j, ty * n + i, 1.0])
            x, y = q[0] / q[2], q[1] / q[2]
            if not (o - 0.5 <= x < o + W - 0.5 and o - 0.5 <= y < o + H - 0.5):
                continue
            d = (int(np.floor((y + 0.5) / n)), int(np.floor((x + 0.5) / n)))
            rank = (key[ty, tx], blk[i, j])
            if d not in best or rank > best[d][0]:
                best[d] = (rank, stat[ty, tx])
    out = np.full(stat.shape, np.median(stat))
    for d, (_, s) in best.items():
        out[d] = s
    return out


def _run(f, rng, shape, targets, k=15):
    for _ in range(k):
        Y = _noise(rng, shape)
        for y, x in targets:
            Y[y, x] += 6.0
        out = f.step(Y)
    return out


MAPS = [
    np.array([[1.0, 0.0, 21.0], [0.0, 1.0, -3.0]]),                       # a pan into the next tile
    np.array([[1.0, 0.0, -0.4], [0.0, 1.0, 0.7]]),                        # sub-pixel
    np.array([[0.9998, -0.0175, 9.3], [0.0175, 0.9998, -12.6]]),          # roll + shift
    np.array([[1.0, 0.0005, 6.0], [-0.0005, 1.0, 14.0], [2e-5, -1e-5, 1.0]]),   # homography
]


@pytest.mark.parametrize("M", MAPS)
@pytest.mark.parametrize("patch", ["hmm", "bank"])
def test_statistics_follow_the_loop_reference(M, patch):
    rng = np.random.default_rng(3)
    shape = (48, 80)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16, local_patch=patch), shape)
    _run(f, rng, shape, [(20, 20), (30, 60)])
    before = [(g, [u.copy() for u in g.u], g.gamma.copy(), g.ln_avg.copy()) for g in f.grids]
    f.shift(M)
    for g, us, gamma, ln_avg in before:
        M3 = _canvas_map(M, g.off)
        for r, u in enumerate(us):
            np.testing.assert_array_equal(g.gamma[r], _carry_reference(g, M3, u, gamma[r], shape, gamma[r]))
            np.testing.assert_array_equal(g.ln_avg[r], _carry_reference(g, M3, u, ln_avg[r], shape, gamma[r]))


def test_a_target_keeps_its_evidence_in_its_new_tile():
    """Moved 21 px right by a re-basing, the target's tile statistic is in the tile it moved to,
    it is declared there on the very next frame, and the tile it left declares nothing."""
    rng = np.random.default_rng(5)
    shape = (48, 80)
    cfg = TBDConfig(filter="local", tile_px=16)
    f = LocalHMMFilter(cfg, shape)
    out = _run(f, rng, shape, [(20, 20)])
    g = f.grids[0]
    old = g.gamma[0, 20 // 16, 20 // 16]
    assert old > 2.0
    f.shift(np.array([[1.0, 0.0, 21.0], [0.0, 1.0, 0.0]]))
    assert g.gamma[0, 20 // 16, 41 // 16] == old                     # the evidence moved with it
    assert g.gamma[0, 20 // 16, 20 // 16] < 0.5 * old                # the tile it left: background
    Y = _noise(rng, shape)
    Y[20, 41] += 6.0
    det = local_detections(f.step(Y), 0.5 * old)
    assert len(det) == 1 and np.abs(det.xy[0] - [41.0, 20.0]).max() <= 1.0


def test_identity_keeps_every_statistic():
    rng = np.random.default_rng(7)
    shape = (48, 80)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    _run(f, rng, shape, [(20, 20)])
    keep = [(g.gamma.copy(), g.ln_avg.copy(), g.log_norm.copy()) for g in f.grids]
    f.shift(np.eye(3))
    for g, (gamma, ln_avg, log_norm) in zip(f.grids, keep):
        np.testing.assert_array_equal(g.gamma, gamma)
        np.testing.assert_array_equal(g.ln_avg, ln_avg)
        np.testing.assert_array_equal(g.log_norm, log_norm)


def test_tile_peaks_are_each_tiles_argmax():
    rng = np.random.default_rng(1)
    shape = (40, 56)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    _run(f, rng, shape, [(9, 30)], k=6)
    g = f.grids[1]
    xy, val = tile_peaks(g, g.u[0])
    n = g.tile
    for t in range(g.ty * g.tx):
        a, c = divmod(t, g.tx)
        img = np.full(g.cshape, -1.0)
        img[g.off:g.off + shape[0], g.off:g.off + shape[1]] = g.u[0][g.off:g.off + shape[0], g.off:g.off + shape[1]]
        blk = img[a * n:(a + 1) * n, c * n:(c + 1) * n]
        i, j = np.unravel_index(int(np.argmax(blk)), blk.shape)
        assert tuple(xy[t]) == (c * n + j, a * n + i) and val[t] == blk[i, j]


def test_statistics_of_peaks_moved_out_of_the_image_are_dropped():
    rng = np.random.default_rng(2)
    shape = (48, 80)
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), shape)
    _run(f, rng, shape, [(20, 20)])
    g = f.grids[0]
    xy, val = tile_peaks(g, g.u[0])
    gamma = g.gamma[0].copy()
    far = _canvas_map(np.array([[1.0, 0.0, 500.0], [0.0, 1.0, 0.0]]), g.off)
    (moved,) = carry_statistics(g, far, xy, val, (gamma,), shape)
    np.testing.assert_array_equal(moved, np.full(gamma.shape, np.median(gamma)))


def test_the_strongest_evidence_wins_a_tile_not_the_highest_peak():
    """Two peaks land in one tile: the target's (statistic 7, peak 0.5) and a noise tile's
    (statistic 0.3, peak 0.9: one noise pixel holds most of a noise tile's belief)."""
    f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (48, 80))
    g = f.grids[0]
    rows, cols = np.divmod(np.arange(g.ty * g.tx), g.tx)
    xy = np.column_stack([cols * 16 + 8.0, rows * 16 + 8.0])
    val = np.full(len(xy), 0.01)
    gamma = np.zeros(g.ty * g.tx)
    t, u = 1 * g.tx + 1, 1 * g.tx + 2                   # neighbours in tile row 1
    xy[t], val[t], gamma[t] = (31.0, 24.0), 0.5, 7.0     # the target, at its tile's right edge
    xy[u], val[u], gamma[u] = (32.0, 24.0), 0.9, 0.3     # noise, at its tile's left edge
    M = _canvas_map(np.array([[1.0, 0.0, 8.0], [0.0, 1.0, 0.0]]), g.off)
    (moved,) = carry_statistics(g, M, xy, val, (gamma.reshape(g.ty, g.tx),), (48, 80))
    assert moved[1, 2] == 7.0 and moved[1, 1] == 0.0
