"""Projection correlation on the reduced, pre-aligned frame: each kernel against its obvious form."""

from __future__ import annotations

import numpy as np
import pytest
from test_prc import band_limited, fourier_shift

from saa.bench.stabilise import jitter_flight
from saa.core.frame import Frame
from saa.stabilise.prc import _fast_len, correlate_shift, detrend, raised_cosine
from saa.stabilise.prc_aligned import (
    AlignedPRC,
    ProjectionOperator,
    decimate,
    lag_shifts,
    small_homography,
    strip_edges,
    windows,
)
from saa.stabilise.rotation import rigid_of_rotation, rotation_from_rigid


def test_decimate_is_the_rounded_block_mean(rng):
    img = rng.integers(0, 256, (37, 50)).astype(np.uint8)  # odd height: the last row is left out
    one = decimate(img, 1)
    blocks = img[:36].reshape(18, 2, 25, 2).astype(np.int64).sum(axis=(1, 3))
    np.testing.assert_array_equal(one, (blocks + 2) // 4)
    two = decimate(img, 2)
    b2 = one[:, :24].reshape(9, 2, 12, 2).astype(np.int64).sum(axis=(1, 3))
    np.testing.assert_array_equal(two, (b2 + 2) // 4)
    assert decimate(img, 0) is img


@pytest.mark.parametrize("d", [2, 4])
def test_small_homography_maps_the_small_pixels(rng, d):
    H = np.array([[1.001, 0.002, 3.3], [-0.0015, 0.999, -2.1], [1e-5, -2e-5, 1.0]])
    p = rng.uniform(0, 500, (20, 2))
    q = np.c_[p, np.ones(20)] @ H.T
    q = q[:, :2] / q[:, 2:]
    small = lambda x: (x + 0.5) / d - 0.5
    Hs = small_homography(H, d)
    r = np.c_[small(p), np.ones(20)] @ Hs.T
    np.testing.assert_allclose(r[:, :2] / r[:, 2:], small(q), atol=1e-9)


def test_projection_operator_is_strip_means_detrended(rng):
    img = rng.integers(0, 256, (40, 60)).astype(np.uint8)
    op = ProjectionOperator(img.shape, 3, 2, 4.0, 5.0)
    rows, cols = op(img)
    xe, ye = strip_edges(60, 3, 4.0), strip_edges(40, 2, 4.0)
    np.testing.assert_array_equal(xe, [4, 21, 39, 56])
    for k in range(3):
        mean = np.array([img[y, xe[k]:xe[k + 1]].mean() for y in range(40)])
        np.testing.assert_allclose(rows[k], detrend(mean, 5.0), atol=1e-4)
    for k in range(2):
        mean = np.array([img[ye[k]:ye[k + 1], x].mean() for x in range(60)])
        np.testing.assert_allclose(cols[k], detrend(mean, 5.0), atol=1e-4)
    np.testing.assert_allclose(op.xk, [12.0, 29.5, 47.0])


def test_windows_are_moved_hann_windows_zero_padded():
    w = windows([5, 5, 8], np.array([0.0, 1.5, -2.0]), 12)
    np.testing.assert_allclose(w[0, :5], raised_cosine(5))
    np.testing.assert_allclose(w[1, :5], raised_cosine(5, 1.5))
    np.testing.assert_allclose(w[2, :8], raised_cosine(8, -2.0))
    assert not w[:2, 5:].any() and not w[2, 8:].any()


def test_lag_shifts_agree_with_correlate_shift(rng):
    """The batched kernel against the one-signal correlation of :mod:`saa.stabilise.prc` (signals
    of two lengths in one batch), and both against the true sub-pixel shifts."""
    lengths = [300, 300, 420]
    shifts = [0.37, -2.6, 5.2]
    m = 16
    nfft = _fast_len(max(lengths) + m + 2)
    ref_w, cur = np.zeros((3, nfft)), np.zeros((3, nfft))
    expect = []
    for i, (n, s) in enumerate(zip(lengths, shifts)):
        x = band_limited(rng, n)
        r, c = detrend(x, 12.0), detrend(fourier_shift(x, s), 12.0)
        ref_w[i, :n] = r * raised_cosine(n)
        cur[i, :n] = c
        expect.append(correlate_shift(r * raised_cosine(n), c, max_shift_px=m))
    spec = np.conj(np.fft.rfft(ref_w, axis=1))
    got, ncc = lag_shifts(spec, np.einsum("ij,ij->i", ref_w, ref_w), cur, lengths, nfft, m)
    np.testing.assert_allclose(got, [e[0] for e in expect], atol=2e-3)
    np.testing.assert_allclose(ncc, [e[1] for e in expect], atol=2e-3)
    np.testing.assert_allclose(got, shifts, atol=0.01)
    # past the search range (as test_prc.test_shift_outside_search_range_is_nan): no peak inside
    x = np.exp(-0.5 * ((np.arange(256) - 128.0) / 6.0) ** 2)  # one bump: the correlation rises to the edge
    n2 = _fast_len(256 + 5 + 2)
    r = np.zeros((1, n2))
    r[0, :256] = detrend(x, 10) * raised_cosine(256)
    c = np.zeros((1, n2))
    c[0, :256] = detrend(fourier_shift(x, 20.0), 10)
    far, q = lag_shifts(np.conj(np.fft.rfft(r, axis=1)), np.einsum("ij,ij->i", r, r), c, [256], n2, 5)
    assert np.isnan(far[0]) and q[0] == 0.0


def test_window_bias_of_small_shifts_is_negligible(rng):
    """Why one window pass suffices below half a pixel: the centred window's bias."""
    n = 384
    for s in (0.1, 0.5):
        x = band_limited(rng, n)
        one, _ = correlate_shift(detrend(x, 12.0) * raised_cosine(n), detrend(fourier_shift(x, s), 12.0),
                                 max_shift_px=16, passes=1)
        assert abs(one - s) < 0.001 * max(s, 1.0)


@pytest.fixture(scope="module")
def flight():
    return jitter_flight(6, seed=4, sky="cloudy", width=512, height=384, jitter_deg=0.1, roll_jitter_deg=0.1)


def _true_R(fl, k):
    K = fl.camera.K
    RT = np.linalg.inv(K) @ fl.true_raw_to_frame(k, 0) @ K
    return (RT / np.cbrt(np.linalg.det(RT))).T


@pytest.mark.parametrize("level", [0, 1, 2])
def test_rotation_recovered_from_identity_and_from_a_nearby_start(flight, level):
    """Exact truth (the camera rotation of each frame): the principal point within 0.1 px and the roll
    within 0.15 px at 250 px from it, on every frame, full frame or reduced 2 or 4 times."""
    K = flight.camera.K
    est = AlignedPRC(K, level=level)
    est.set_reference(flight.frames[0])
    errs = []
    for k in range(1, len(flight.frames)):
        R_true = _true_R(flight, k)
        for start in (np.eye(3), R_true @ rotation_from_rigid(0.6, -0.4, 0.001, K)):
            m = est.measure_rotation(flight.frames[k].image, start)
            assert m.ok and m.confidence > 0.5
            tx, ty, th = rigid_of_rotation(m.R @ R_true.T, K)
            errs.append((np.hypot(tx, ty), abs(th) * 250))
    worst = np.max(errs, axis=0)
    assert worst[0] < 0.1 and worst[1] < 0.15


def test_featureless_sky_is_refused_before_any_work():
    fl = jitter_flight(3, seed=4, sky="blue", width=320, height=240)
    est = AlignedPRC(fl.camera.K, level=1)
    est.set_reference(fl.frames[0])
    m = est.measure_rotation(fl.frames[1].image, np.eye(3))
    assert not m.ok and m.confidence == 0.0 and est.passes_used == 0
    assert not AlignedPRC(fl.camera.K).measure(Frame(0, 0.0, fl.frames[1].image)).ok  # no reference


def test_stabiliser_reduces_only_frames_wide_enough():
    from saa.core.camera import Camera
    from saa.stabilise import StabiliseConfig, Stabiliser
    from saa.stabilise.prc import PRCEstimator

    for width, cfg, level, kind in ((1024, {}, 1, AlignedPRC), (640, {}, 0, PRCEstimator),
                                    (2048, {"prc_level": 2}, 2, AlignedPRC), (1024, {"prc_level": 2}, 1, AlignedPRC),
                                    (320, {"prc_min_width_px": 160}, 1, AlignedPRC),
                                    (1024, {"model": "rigid"}, 1, PRCEstimator)):
        st = Stabiliser(StabiliseConfig(method="auto", auto_image="prc", **cfg), Camera.from_hfov(51, width, width * 3 // 4))
        assert st.prc_level == level and isinstance(st._img, kind), (width, cfg)
        if kind is AlignedPRC:
            assert st._img.level == level


def test_stabiliser_with_the_reduced_frame_follows_the_flight():
    """auto on the reduced frame (IMU-started once verified) against the exact truth."""
    from saa.stabilise import StabiliseConfig, Stabiliser

    from test_stabiliser import residual_px

    fl = jitter_flight(12, seed=5, sky="cloudy", width=320, height=240, jitter_deg=0.3, roll_jitter_deg=0.15)
    st = Stabiliser(StabiliseConfig(method="auto", auto_image="prc", verify_frames=3, prc_min_width_px=160),
                    fl.camera)
    assert isinstance(st._img, AlignedPRC)
    tfs = [st.step(f)[1] for f in fl.frames]
    assert st.monitor.state == "verified"
    assert {tf.method for tf in tfs[1:]} == {"prc+imu"}
    assert residual_px(fl, tfs) < 0.08  # the IMU alone: 0.17 px, the full frame: 0.03 px
