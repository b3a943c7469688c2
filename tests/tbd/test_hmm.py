"""HMM filter (Algorithm 10.1): loop reference, moving dot, detection, long-run numerics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _tbd_helpers import LoopHMM, moving_dot_frames
from saa.tbd import HMMFilter, TBDConfig


def test_matches_loop_reference_over_many_frames(rng):
    shape = (12, 16)
    cfg = TBDConfig(filter="hmm")
    fast = HMMFilter(cfg, shape)
    ref = LoopHMM(shape, fast.patch, eps=cfg.mixing, beta=cfg.beta, snr=cfg.measurement.snr)
    frames, _ = moving_dot_frames(shape, 40, start_xy=(2, 3), velocity_xy=(0.3, 0.2),
                                  amplitude=2.5, sigma=1.0, rng=rng)
    for Y in frames:
        out = fast.step(Y)
        gamma, alpha, logn = ref.step(Y)
        np.testing.assert_allclose(out.posterior, alpha, rtol=2e-4, atol=1e-9)
        assert out.statistic == pytest.approx(gamma, abs=1e-4)
        assert out.log_norm == pytest.approx(logn, abs=1e-4)
        iy, ix = np.unravel_index(np.argmax(alpha), alpha.shape)
        assert out.location_xy == (float(ix), float(iy))


def test_patch_is_a_symmetric_probability_patch():
    T = HMMFilter(TBDConfig(filter="hmm", patch_px=5), (8, 8)).patch
    assert T.shape == (5, 5)
    assert T.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(T, T[::-1, ::-1])
    np.testing.assert_allclose(T, T.T)
    assert T.argmax() == 12  # staying put is the most likely move


def test_posterior_follows_noise_free_moving_dot():
    shape = (40, 50)
    f = HMMFilter(TBDConfig(filter="hmm"), shape)
    for k in range(30):
        Y = np.zeros(shape, np.float32)
        x, y = 5 + k, 30 - k // 2
        Y[y, x] = 10.0  # grey levels: well above the noise-scale floor
        out = f.step(Y)
        assert out.location_xy == (float(x), float(y))
        assert out.posterior[y, x] > 0.9
        assert out.posterior.sum() == pytest.approx(1.0, rel=1e-4)


def test_statistic_rises_with_target_and_stays_low_without(rng):
    shape = (48, 64)
    stats = {}
    for amp in (0.0, 3.0):
        f = HMMFilter(TBDConfig(filter="hmm"), shape)
        frames, _ = moving_dot_frames(shape, 60, start_xy=(10, 20), velocity_xy=(0.4, 0.1),
                                      amplitude=amp, sigma=1.0, rng=rng)
        g = [f.step(Y).statistic for Y in frames]
        stats[amp] = g
    # with a target gamma climbs; ln N_k > 0 on average once locked on
    assert np.mean(stats[3.0][-20:]) > np.mean(stats[0.0][-20:]) + 1.0
    assert stats[3.0][-1] > stats[3.0][5]


def test_no_underflow_or_overflow_over_10000_frames(rng):
    shape = (12, 16)
    f = HMMFilter(TBDConfig(filter="hmm"), shape)
    lo = math.inf
    for k in range(10_000):
        Y = np.abs(rng.normal(0.0, 1.0, shape)).astype(np.float32)
        if 5000 <= k < 7000:
            Y[6, 8] += 8.0  # a strong target for a while: b hits its clip
        out = f.step(Y)
        lo = min(lo, float(out.posterior.min()))
        assert math.isfinite(out.statistic) and math.isfinite(out.log_norm)
    assert lo > 0.0
    assert out.posterior.sum() == pytest.approx(1.0, rel=1e-4)
    assert np.isfinite(out.posterior).all()
