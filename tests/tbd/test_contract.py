"""One contract for every TBD filter: shapes, bad input, reset, determinism, shift, SNR 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.enhance.morphology import bottom_hat
from saa.core.errors import ConfigError
from saa.tbd import FILTERS, TBDConfig, TBDFilter, TBDOutput, TemporalFilter, make_filter

SHAPE = (24, 32)


def _frames(seed, n=15, shape=SHAPE):
    r = np.random.default_rng(seed)
    out = []
    for k in range(n):
        Y = np.abs(r.normal(0, 1, shape)).astype(np.float32)
        Y[10, 5 + k] += 3.0
        out.append(Y)
    return out


def _sky(rng, shape, n, snr, *, sigma=2.0, speed_px=0.3):
    """uint8 sky: background gradient, Gaussian noise sigma, a dark dot snr*sigma deep."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    base = 140.0 + 30.0 * yy / H + 10.0 * xx / W
    for k in range(n):
        img = base + rng.normal(0, sigma, shape)
        if snr:
            img[H // 2, int(W // 4 + speed_px * k)] -= snr * sigma
        yield np.clip(np.round(img), 0, 255).astype(np.uint8)


@pytest.fixture(params=list(FILTERS.builtin))
def name(request):
    return request.param


def test_output_shape_and_types(name):
    f = make_filter(TBDConfig(filter=name), SHAPE)
    assert isinstance(f, TBDFilter) and isinstance(f, TemporalFilter) and f.shape == SHAPE
    out = f.step(_frames(0)[0])
    assert isinstance(out, TBDOutput)
    assert out.posterior.shape == SHAPE and out.posterior.dtype == np.float32
    assert isinstance(out.statistic, float) and math.isfinite(out.statistic)
    x, y = out.location_xy
    assert 0 <= x < SHAPE[1] and 0 <= y < SHAPE[0]
    assert isinstance(out.branch, int)
    assert math.isnan(out.log_norm) == (name == "viterbi")
    if name != "viterbi":
        assert out.posterior.sum() == pytest.approx(1.0, rel=1e-4)


@pytest.mark.parametrize("bad,match", [
    (np.zeros((24, 31), np.float32), "shape"),
    (np.zeros((24, 32, 3), np.float32), "2-D"),
    (np.full(SHAPE, "x"), "real-valued"),
    (np.full(SHAPE, np.nan, np.float32), "NaN"),
])
def test_bad_input_raises_clearly_and_keeps_state(name, bad, match):
    f = make_filter(TBDConfig(filter=name), SHAPE)
    ref = make_filter(TBDConfig(filter=name), SHAPE)
    fr = _frames(1)
    f.step(fr[0]), ref.step(fr[0])
    with pytest.raises(ValueError, match=match):
        f.step(bad)
    a, b = f.step(fr[1]), ref.step(fr[1])
    np.testing.assert_array_equal(a.posterior, b.posterior)


def test_bad_shape_raises(name):
    with pytest.raises(ValueError):
        make_filter(TBDConfig(filter=name), (0, 5))


def test_reset_restores_initial_behaviour(name):
    f = make_filter(TBDConfig(filter=name), SHAPE)
    fr = _frames(2)
    first = [f.step(Y) for Y in fr]
    f.reset()
    again = [f.step(Y) for Y in fr]
    for a, b in zip(first, again):
        assert a.statistic == b.statistic and a.location_xy == b.location_xy
        np.testing.assert_array_equal(a.posterior, b.posterior)


def test_same_input_same_output_and_input_untouched(name):
    fr = _frames(3)
    copies = [Y.copy() for Y in fr]
    f, g = make_filter(TBDConfig(filter=name), SHAPE), make_filter(TBDConfig(filter=name), SHAPE)
    for Y, C in zip(fr, copies):
        a, b = f.step(Y), g.step(Y)
        np.testing.assert_array_equal(a.posterior, b.posterior)
        assert a.statistic == b.statistic
        np.testing.assert_array_equal(Y, C)


def test_output_is_not_overwritten_by_later_steps(name):
    f = make_filter(TBDConfig(filter=name), SHAPE)
    fr = _frames(4)
    out = f.step(fr[0])
    keep = out.posterior.copy()
    f.step(fr[1])
    np.testing.assert_array_equal(out.posterior, keep)


def test_shift_moves_the_belief(name):
    f = make_filter(TBDConfig(filter=name), SHAPE)
    fr = _frames(5, n=10)
    for Y in fr:
        out = f.step(Y)
    x, y = out.location_xy
    f.shift(np.array([[1.0, 0, -3.0], [0, 1.0, 2.0]]))   # old ref -> new ref: x-3, y+2
    Y = np.abs(np.random.default_rng(9).normal(0, 1, SHAPE)).astype(np.float32)
    Y[int(y) + 2, int(x) - 3 + 1] += 3.0                   # target continues in new coordinates
    moved = f.step(Y)
    assert abs(moved.location_xy[0] - (x - 3 + 1)) <= 1 and abs(moved.location_xy[1] - (y + 2)) <= 1
    with pytest.raises(ValueError):
        f.shift(np.eye(4))


def test_identity_shift_changes_nothing(name):
    f, g = make_filter(TBDConfig(filter=name), SHAPE), make_filter(TBDConfig(filter=name), SHAPE)
    fr = _frames(6)
    for Y in fr[:5]:
        f.step(Y), g.step(Y)
    f.shift(np.eye(2, 3))
    a, b = f.step(fr[5]), g.step(fr[5])
    np.testing.assert_allclose(a.posterior, b.posterior, rtol=1e-5, atol=1e-9)


def test_statistic_separates_snr3_target_from_empty_sky(name):
    """Raw uint8 sky, dark dot 3 sigma deep, bottom-hat, filter: mean gamma of frames 30-59."""
    shape = (48, 64)
    res = {0.0: [], 3.0: []}
    for snr in res:
        for seed in range(4):
            rng = np.random.default_rng(1000 * seed + int(snr))
            f = make_filter(TBDConfig(filter=name), shape)
            g = [f.step(bottom_hat(img)).statistic for img in _sky(rng, shape, 60, snr)]
            res[snr].append(float(np.mean(g[30:])))
    absent, present = np.array(res[0.0]), np.array(res[3.0])
    spread = max(absent.std(), 1e-3)
    assert present.min() > absent.max() + 3 * spread, (present, absent)


def test_no_underflow_over_10000_frames(name, rng):
    shape = (12, 16)
    f = make_filter(TBDConfig(filter=name), shape)
    for k in range(10_000):
        Y = np.abs(rng.normal(0, 1, shape)).astype(np.float32)
        if k >= 9000:
            Y[5, 5] += 10.0
        out = f.step(Y)
        if k % 1000 == 999:
            assert math.isfinite(out.statistic) and np.isfinite(out.posterior).all()
    if name != "viterbi":
        assert out.posterior.min() > 0 and out.posterior.sum() == pytest.approx(1.0, rel=1e-4)
    assert out.location_xy == (5.0, 5.0)


@pytest.mark.parametrize("kwargs", [{"filter": "kalman"}, {"beta": 1.0}, {"viterbi_beta": 0.0},
                                    {"patch_px": 4}, {"mixing": 0.0}, {"bias_px": 3.0}])
def test_bad_config_raises(kwargs):
    with pytest.raises(ConfigError):
        TBDConfig(**kwargs)
