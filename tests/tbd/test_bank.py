"""HMM filter bank (Algorithm 10.3): loop reference, directional patches, branch choice."""

from __future__ import annotations

import numpy as np
import pytest

from _tbd_helpers import LoopHMM, moving_dot_frames
from saa.tbd import HMMFilterBank, TBDConfig
from saa.tbd.base import DIRECTIONS


def test_matches_loop_reference_over_many_frames(rng):
    shape = (12, 16)
    cfg = TBDConfig(filter="bank")
    fast = HMMFilterBank(cfg, shape)
    refs = [LoopHMM(shape, T, eps=cfg.mixing, beta=cfg.beta) for T in fast.patches]
    frames, _ = moving_dot_frames(shape, 30, start_xy=(2, 5), velocity_xy=(0.4, 0.1),
                                  amplitude=2.5, sigma=1.0, rng=rng)
    for Y in frames:
        out = fast.step(Y)
        res = [r.step(Y) for r in refs]
        gammas = [g for g, _, _ in res]
        best = int(np.argmax(gammas))
        np.testing.assert_allclose(fast.gammas, gammas, atol=1e-4)
        assert out.statistic == pytest.approx(max(gammas), abs=1e-4)
        assert out.branch == best
        np.testing.assert_allclose(out.posterior, res[best][1], rtol=2e-4, atol=1e-9)
        assert out.log_norm == pytest.approx(res[best][2], abs=1e-4)


def test_patches_are_directional_probability_patches():
    f = HMMFilterBank(TBDConfig(patch_px=5), (8, 8))
    a, b = np.mgrid[-2:3, -2:3]
    for T, (_, (dy, dx)) in zip(f.patches, DIRECTIONS):
        assert T.shape == (5, 5)
        assert T.sum() == pytest.approx(1.0)
        mean_a, mean_b = (T * a).sum(), (T * b).sum()
        # mean motion points along the branch direction, nothing across it
        along = mean_a * dy + mean_b * dx
        across = mean_a * dx - mean_b * dy
        assert along > 0.2 and abs(across) < 1e-12


@pytest.mark.parametrize("branch", range(4))
def test_branch_matching_the_motion_wins(branch):
    dy, dx = DIRECTIONS[branch][1]
    shape = (48, 48)
    f = HMMFilterBank(TBDConfig(), shape)
    rng = np.random.default_rng(branch)
    frames, truth = moving_dot_frames(shape, 40, start_xy=(24 - 10 * dx, 24 - 10 * dy),
                                      velocity_xy=(0.5 * dx, 0.5 * dy), amplitude=3.0,
                                      sigma=1.0, rng=rng)
    for Y in frames:
        out = f.step(Y)
    assert out.branch == branch
    assert np.argmax(f.gammas) == branch
    assert np.hypot(out.location_xy[0] - truth[-1][0], out.location_xy[1] - truth[-1][1]) <= 1.0


def test_posterior_follows_noise_free_moving_dot():
    shape = (30, 60)
    f = HMMFilterBank(TBDConfig(), shape)
    for k in range(40):
        Y = np.zeros(shape, np.float32)
        Y[12, 5 + k] = 1.0
        out = f.step(Y)
        assert out.location_xy == (5.0 + k, 12.0)
