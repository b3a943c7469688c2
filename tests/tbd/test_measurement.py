"""Measurement model B: closed-form likelihood ratio, robust scale, local scale, clipping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from saa.core.errors import ConfigError
from saa.tbd.measurement import Measurement, MeasurementConfig, likelihood_ratio, robust_scale


def test_gaussian_likelihood_ratio_closed_form(rng):
    Y = (5.0 + 2.0 * rng.standard_normal((64, 64))).astype(np.float32)
    m, s = robust_scale(Y)
    for mu in (1.0, 3.0):
        b, sigma = likelihood_ratio(Y, snr=mu, llr_max=40.0)
        assert sigma == s
        z = (Y.astype(np.float64) - m) / s
        want = stats.norm.pdf(z, loc=mu) / stats.norm.pdf(z, loc=0.0)
        np.testing.assert_allclose(b, want, rtol=2e-5)
        assert b.dtype == np.float32


def test_robust_scale_ignores_outliers(rng):
    Y = rng.normal(10.0, 2.0, (200, 200)).astype(np.float32)
    Y[50:60, 50:60] = 500.0           # a bright blob (clutter or a target)
    m, s = robust_scale(Y, stride_px=1)
    assert m == pytest.approx(10.0, abs=0.05)
    assert s == pytest.approx(2.0, rel=0.03)   # 4-sigma clipping trims the tails a little


def test_robust_scale_of_a_flat_frame_is_floored():
    m, s = robust_scale(np.zeros((10, 10), np.float32))
    assert m == 0.0 and s > 0.0


def test_center_false_uses_y_over_sigma(rng):
    Y = np.abs(rng.standard_normal((32, 32))).astype(np.float32)
    _, s = robust_scale(Y)
    b, _ = likelihood_ratio(Y, snr=2.0, center=False)
    np.testing.assert_allclose(b, np.exp(2.0 * Y / s - 2.0), rtol=2e-5)


def test_clip_prevents_overflow_and_zeros(rng):
    Y = rng.random((64, 64)).astype(np.float32)
    Y[3, 3] = 1e30
    Y[4, 4] = -1e30
    b, _ = likelihood_ratio(Y, snr=3.0, clip=40.0, llr_max=40.0, stride_px=1)
    assert np.isfinite(b).all() and b.min() > 0
    assert b[3, 3] == pytest.approx(np.exp(40.0), rel=1e-5)
    assert b[4, 4] == pytest.approx(np.exp(-40.0), rel=1e-5)


def test_llr_max_caps_single_pixel_evidence(rng):
    """The robust cap: ln b = min(mu z - mu^2/2, llr_max), the rest untouched."""
    Y = rng.standard_normal((64, 64)).astype(np.float32)
    Y[10, 10] = 50.0
    m, s = robust_scale(Y)
    for cap in (9.0, 5.0):
        b, _ = likelihood_ratio(Y, snr=3.0, llr_max=cap)
        e = np.minimum(3.0 * (Y.astype(np.float64) - m) / s - 4.5, cap)
        np.testing.assert_allclose(b, np.exp(e), rtol=2e-5)
        assert b[10, 10] == pytest.approx(np.exp(cap), rel=1e-5)


def test_local_scale_follows_the_background(rng):
    """Left half noise sigma 1, right half sigma 4: the local model standardises each half."""
    Y = rng.standard_normal((256, 512)).astype(np.float32)
    Y[:, 256:] *= 4.0
    b, _ = likelihood_ratio(Y, snr=1.0, scale="local", tile_px=64)
    z = np.log(b) + 0.5  # mu = 1: ln b = z - 1/2
    # away from the seam the standardised output has unit spread on both sides
    assert z[:, :200].std() == pytest.approx(1.0, rel=0.1)
    assert z[:, 312:].std() == pytest.approx(1.0, rel=0.1)
    bg, _ = likelihood_ratio(Y, snr=1.0, scale="global")
    assert (np.log(bg) + 0.5)[:, :200].std() < 0.6   # one global scale cannot


def test_measurement_object_matches_function(rng):
    Y = rng.random((20, 30)).astype(np.float32)
    cfg = MeasurementConfig(snr=2.0, stride_px=2)
    got = Measurement(cfg)(Y).copy()
    want, _ = likelihood_ratio(Y, snr=2.0, stride_px=2, sigma_floor=cfg.sigma_floor)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("kwargs", [{"model": "poisson"}, {"snr": 0.0}, {"scale": "tile"},
                                    {"tile_px": 4}, {"stride_px": 0}, {"clip": 100.0},
                                    {"center": "yes"}, {"llr_max": 0.0}])
def test_bad_config_raises(kwargs):
    with pytest.raises(ConfigError):
        MeasurementConfig(**kwargs)


def test_noise_scale_floor_stops_a_collapse_on_smooth_video():
    """Codec-smoothed sky: the morphology output is 0 almost everywhere; a 1-grey-level
    speck must not become a many-sigma event (``sigma_floor``)."""
    Y = np.zeros((64, 64), np.float32)
    Y[::9, ::7] = 0.02  # a few rounding crumbs
    Y[30, 30] = 1.0
    b_floor, s_floor = likelihood_ratio(Y, snr=3.0, stride_px=1, sigma_floor=0.5)
    b_none, s_none = likelihood_ratio(Y, snr=3.0, stride_px=1, sigma_floor=0.0)
    assert s_floor == 0.5 and s_none < 0.05
    assert np.log(b_floor[30, 30]) == pytest.approx(3.0 * 1.0 / 0.5 - 4.5, abs=1e-4)  # z = 2: weak evidence
    assert np.log(b_none[30, 30]) == pytest.approx(9.0)  # capped at llr_max: "certain"
