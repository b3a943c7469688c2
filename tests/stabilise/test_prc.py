"""Projection correlation: window, detrend, 1-D sub-pixel shift in closed form, image motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.frame import Frame
from saa.stabilise.prc import (PRCEstimator, correlate_shift, correlate_shifts, detrend, projections,
                               raised_cosine, ref_spectrum)

from _stab_helpers import render


def fourier_shift(x: np.ndarray, s: float) -> np.ndarray:
    """``x(k - s)`` exactly, for a periodic band-limited ``x`` (phase ramp)."""
    n = len(x)
    f = np.fft.rfftfreq(n)
    return np.fft.irfft(np.fft.rfft(x) * np.exp(-2j * np.pi * f * s), n)


def band_limited(rng: np.random.Generator, n: int) -> np.ndarray:
    X = np.fft.rfft(rng.standard_normal(n))
    X[len(X) // 6:] = 0.0  # content below 1/6 cycles per sample
    return np.fft.irfft(X, n)


def test_raised_cosine_hand_values_and_shift():
    w = raised_cosine(4)
    np.testing.assert_allclose(w, [0.5 * (1 - math.cos(2 * math.pi * (k + 0.5) / 4)) for k in range(4)])
    # a window moved by s equals the formula at k - s, and is zero past its end
    ws = raised_cosine(10, 2.5)
    k = np.arange(10) - 2.5 + 0.5
    ref = np.where((k >= 0) & (k <= 10), 0.5 * (1 - np.cos(2 * np.pi * k / 10)), 0.0)
    np.testing.assert_allclose(ws, ref)
    assert ws[0] == 0.0 and ws[1] == 0.0


def test_detrend_removes_lines_exactly():
    k = np.arange(200, dtype=float)
    np.testing.assert_allclose(detrend(3.0 + 0.7 * k, 12.0), 0.0, atol=1e-9)
    np.testing.assert_allclose(detrend(3.0 + 0.7 * k, 0.0), 0.0, atol=1e-9)


@pytest.mark.parametrize("s", [-7.3, -2.5, -0.41, 0.0, 0.13, 0.5, 1.77, 6.02])
def test_known_subpixel_shift_recovered(rng, s):
    """cur(k) = ref(k - s) (Fourier-exact sub-pixel shift): the estimate is s within 0.01 px."""
    n = 512
    x = band_limited(rng, n)
    ref, cur = detrend(x, 20.0), detrend(fourier_shift(x, s), 20.0)
    w = raised_cosine(n)
    est, ncc = correlate_shift(ref * w, cur, max_shift_px=32)
    assert abs(est - s) < 0.01
    assert ncc > 0.95


def test_second_pass_removes_window_bias(rng):
    n, s = 512, 6.4
    x = band_limited(rng, n)
    w = raised_cosine(n)
    ref, cur = detrend(x, 20.0) * w, detrend(fourier_shift(x, s), 20.0)
    one, _ = correlate_shift(ref, cur, max_shift_px=32, passes=1)
    two, _ = correlate_shift(ref, cur, max_shift_px=32, passes=2)
    assert abs(two - s) < abs(one - s)
    assert abs(two - s) < 0.01


def test_shift_outside_search_range_is_nan(rng):
    n = 256
    x = band_limited(rng, n)
    w = raised_cosine(n)
    est, ncc = correlate_shift(detrend(x, 10) * w, detrend(fourier_shift(x, 20.0), 10), max_shift_px=5)
    assert math.isnan(est) and ncc == 0.0


def test_batched_correlation_equals_one_by_one(rng):
    n = 300
    xs = np.stack([band_limited(rng, n) for _ in range(4)])
    shifts = np.array([-3.2, 0.4, 1.1, 7.9])
    w = raised_cosine(n)
    ref = detrend(xs, 15.0) * w
    cur = detrend(np.stack([fourier_shift(x, s) for x, s in zip(xs, shifts)]), 15.0)
    sh, q = correlate_shifts(ref_spectrum(ref, 32), cur, max_shift_px=32, s0=np.zeros(4))
    for i in range(4):
        one, qi = correlate_shift(ref[i], cur[i], max_shift_px=32)
        assert sh[i] == pytest.approx(one, abs=1e-9) and q[i] == pytest.approx(qi, abs=1e-9)
    np.testing.assert_allclose(sh, shifts, atol=0.02)
    np.testing.assert_allclose(raised_cosine(n, np.array([0.0, 2.5]))[1], raised_cosine(n, 2.5))
    np.testing.assert_allclose(detrend(xs, 15.0)[2], detrend(xs[2], 15.0))


def test_projections_are_strip_means():
    img = np.arange(48, dtype=np.uint8).reshape(6, 8)
    p = projections(img, n_strips=2, detrend_sigma_px=0.0)
    left = img[:, :4].mean(axis=1)
    np.testing.assert_allclose(p.rows[0], detrend(left, 0.0), atol=1e-5)
    np.testing.assert_allclose(p.xk, [1.5, 5.5])
    np.testing.assert_allclose(p.yk, [1.0, 4.0])


@pytest.mark.parametrize("tx, ty", [(0.0, 0.0), (1.37, -0.62), (-4.2, 3.05)])
def test_image_translation_recovered(texture, tx, ty):
    cam_c = (159.5, 119.5)
    est = PRCEstimator(cam_c, rotation=False)
    est.set_reference(Frame(0, 0.0, render(texture, 0, 0, 0, seed=1)))
    m = est.measure(Frame(1, 0.1, render(texture, tx, ty, 0, seed=2)))
    assert m.ok and m.confidence > 0.5
    assert abs(m.tx - tx) < 0.05 and abs(m.ty - ty) < 0.05


def test_image_rotation_recovered(texture):
    cam_c = (159.5, 119.5)
    th = math.radians(0.6)
    est = PRCEstimator(cam_c, rotation=True, n_strips=4)
    est.set_reference(Frame(0, 0.0, render(texture, 0, 0, 0, seed=1)))
    m = est.measure(Frame(1, 0.1, render(texture, 0.8, -0.5, th, seed=2)))
    assert m.ok
    assert abs(m.theta - th) < math.radians(0.1)
    assert abs(m.tx - 0.8) < 0.15 and abs(m.ty + 0.5) < 0.15
    # without the rotation option the angle is not estimated at all
    est0 = PRCEstimator(cam_c, rotation=False)
    est0.set_reference(Frame(0, 0.0, render(texture, 0, 0, 0, seed=1)))
    assert est0.measure(Frame(1, 0.1, render(texture, 0.8, -0.5, th, seed=2))).theta == 0.0


def test_strip_normal_equations_match_lstsq(rng):
    from saa.stabilise.prc import solve_strips
    xk, yk = np.array([100.0, 300.0, 500.0]), np.array([80.0, 240.0, 400.0])
    c = (300.0, 240.0)
    dy = 0.7 + 0.002 * (xk - c[0]) + rng.normal(0, 0.05, 3)
    dx = -1.2 - 0.002 * (yk - c[1]) + rng.normal(0, 0.05, 3)
    wy, wx = rng.uniform(0.2, 1, 3), rng.uniform(0.2, 1, 3)
    A = np.zeros((6, 3))
    A[:3, 1], A[:3, 2] = 1.0, xk - c[0]
    A[3:, 0], A[3:, 2] = 1.0, -(yk - c[1])
    sw = np.sqrt(np.concatenate([wy, wx]))
    ref, *_ = np.linalg.lstsq(A * sw[:, None], np.concatenate([dy, dx]) * sw, rcond=None)
    np.testing.assert_allclose(solve_strips(dy, wy, xk, dx, wx, yk, c, True), ref, atol=1e-12)
