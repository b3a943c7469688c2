"""The stage: contract for every method, fallback on blue sky, round trip, re-basing, config."""

from __future__ import annotations

import dataclasses

import numpy as np

from saa.core.types import affine_points
import pytest

from saa.bench.stabilise import jitter_flight
from saa.core.errors import ConfigError
from saa.core.frame import Frame
from saa.stabilise import METHODS, StabiliseConfig, Stabiliser
from saa.stabilise.base import grid_points
from saa.stabilise.imu import apply_homography
from saa.core.validate import from_mapping

SMALL = dict(width=320, height=240, jitter_deg=0.3, roll_jitter_deg=0.15)


@pytest.fixture(scope="module")
def cloudy():
    return jitter_flight(12, seed=5, sky="cloudy", **SMALL)


@pytest.fixture(scope="module")
def blue():
    return jitter_flight(12, seed=5, sky="blue", **SMALL)


def run(fl, cfg):
    st = Stabiliser(cfg, fl.camera)
    return st, [st.step(f) for f in fl.frames]


def residual_px(fl, tfs) -> float:
    """RMS over a grid and the frames of |estimated raw->ref - true raw->ref| (px)."""
    g = grid_points(fl.camera.width, fl.camera.height, 6)
    ref, errs = 0, []
    for k, tf in enumerate(tfs):
        if k == 0 or tf.rebase is not None:
            ref = k
            continue
        errs.append(tf.to_ref(g) - apply_homography(fl.true_raw_to_frame(k, ref), g))
    return float(np.sqrt(np.mean(np.sum(np.array(errs) ** 2, axis=-1))))


@pytest.mark.parametrize("method", METHODS)
def test_contract(cloudy, method):
    cfg = StabiliseConfig(method=method)
    st, out = run(cloudy, cfg)
    for (img, tf), f in zip(out, cloudy.frames):
        assert img.dtype == np.uint8 and img.shape == f.image.shape
        assert tf.matrix.shape in ((2, 3), (3, 3)) and 0.0 <= tf.confidence <= 1.0
        assert f.image.flags.writeable  # input untouched (and still ours)
    # reset restores the initial behaviour; same input, same output (deterministic)
    st.reset()
    again = [st.step(f) for f in cloudy.frames]
    for (a, ta), (b, tb) in zip(out, again):
        assert np.array_equal(a, b) and np.array_equal(ta.matrix, tb.matrix) and ta.ok == tb.ok
    fresh = [Stabiliser(cfg, cloudy.camera).step(f) for f in cloudy.frames[:1]]
    assert np.array_equal(fresh[0][1].homography, np.eye(3))


def test_inputs_are_not_mutated(cloudy):
    f = cloudy.frames[3]
    before = f.image.copy()
    st = Stabiliser(StabiliseConfig(method="prc"), cloudy.camera)
    st.step(cloudy.frames[0])
    st.step(f)
    assert np.array_equal(f.image, before)


@pytest.mark.parametrize("method, tol", [("prc", 0.3), ("flow", 0.3), ("imu", 0.5), ("auto", 0.3)])
def test_cloudy_residual_small(cloudy, method, tol):
    st, out = run(cloudy, StabiliseConfig(method=method))
    assert all(tf.ok for _, tf in out)
    none = residual_px(cloudy, [Stabiliser(StabiliseConfig(method="none"), cloudy.camera).step(f)[1]
                                for f in cloudy.frames])
    res = residual_px(cloudy, [tf for _, tf in out])
    assert none > 1.0       # there is jitter to remove
    assert res < tol


def test_blue_sky_image_methods_say_so_and_auto_falls_back(blue):
    for method in ("prc", "flow"):
        _, out = run(blue, StabiliseConfig(method=method))
        assert all(tf.confidence < 0.3 for _, tf in out[1:])
        assert not any(tf.ok for _, tf in out[1:])
    st, out = run(blue, StabiliseConfig(method="auto"))
    assert all(tf.ok and tf.method == "imu" for _, tf in out[1:])
    assert residual_px(blue, [tf for _, tf in out]) < 0.5


def test_auto_combines_image_and_imu_on_clouds(cloudy):
    _, out = run(cloudy, StabiliseConfig(method="auto"))
    assert {tf.method for _, tf in out[1:]} == {StabiliseConfig().auto_image + "+imu"}
    _, out = run(cloudy, StabiliseConfig(method="auto", combine=False, auto_image="flow"))
    assert {tf.method for _, tf in out[1:]} == {"flow"}


def test_positions_in_the_stabilised_frame_map_back_to_raw(cloudy):
    """A dark dot drawn in the raw frame is found in the stabilised frame; to_raw brings it back."""
    st = Stabiliser(StabiliseConfig(method="flow"), cloudy.camera)
    st.step(cloudy.frames[0])
    f = cloudy.frames[4]
    raw = f.image.astype(np.float32)
    xy_raw = np.array([201.3, 87.6])
    yy, xx = np.mgrid[0:raw.shape[0], 0:raw.shape[1]]
    raw -= 80.0 * np.exp(-((xx - xy_raw[0]) ** 2 + (yy - xy_raw[1]) ** 2) / (2 * 1.2 ** 2))
    img, tf = st.step(Frame(f.index, f.time_s, np.clip(raw, 0, 255).astype(np.uint8), f.attitude))
    assert tf.ok and not np.allclose(tf.homography, np.eye(3))
    # locate the dot in the stabilised frame: intensity-weighted centroid of the dip near its peak
    ref_guess = tf.to_ref(xy_raw)[0]
    x0, y0 = (int(round(v)) for v in ref_guess)
    patch = img[y0 - 6:y0 + 7, x0 - 6:x0 + 7].astype(float)
    wgt = np.clip(np.median(patch) - patch, 0, None)
    wgt[wgt < 0.3 * wgt.max()] = 0
    py, px = np.mgrid[y0 - 6:y0 + 7, x0 - 6:x0 + 7]
    found_ref = np.array([(wgt * px).sum() / wgt.sum(), (wgt * py).sum() / wgt.sum()])
    back = tf.to_raw(found_ref)[0]
    assert np.hypot(*(back - xy_raw)) < 0.25
    # and the algebra is exact
    pts = np.random.default_rng(1).uniform(0, 300, (20, 2))
    np.testing.assert_allclose(tf.to_raw(tf.to_ref(pts)), pts, atol=1e-9)
    np.testing.assert_allclose(tf.to_ref(tf.to_raw(pts)), pts, atol=1e-9)


def test_stabilised_frames_line_up_with_the_reference(cloudy):
    st, out = run(cloudy, StabiliseConfig(method="prc"))
    ref = out[0][0].astype(float)
    m = 20
    raw_err = np.mean([np.abs(f.image.astype(float) - ref)[m:-m, m:-m].mean() for f in cloudy.frames[1:]])
    stab_err = np.mean([np.abs(img.astype(float) - ref)[m:-m, m:-m].mean() for img, _ in out[1:]])
    assert stab_err < 0.6 * raw_err


def best_rigid(fl, k, j, g):
    """The rigid motion closest to the true homography raw k -> frame j, applied to ``g``
    (what a 2x3 transform can achieve at best; the perspective floor is left out)."""
    from saa.stabilise.base import rigid_ref_to_raw
    from saa.stabilise.flow import solve_rigid
    c = (fl.camera.cx, fl.camera.cy)
    q = apply_homography(fl.true_raw_to_frame(k, j), g)
    A = rigid_ref_to_raw(*solve_rigid(g, q, c), c)
    return g @ A[:, :2].T + A[:, 2]


@pytest.mark.parametrize("method, tol", [("prc", 0.4), ("flow", 0.3), ("imu", 0.3)])
def test_rebase_on_a_slow_turn_maps_old_reference_to_new(method, tol):
    """(PRC gets more room: on a 320x240 frame its strips average few pixels.)"""
    # narrow lens (little perspective); 4 deg/s of yaw: about 5 px per frame; re-base past 20 px
    fl = jitter_flight(24, seed=5, sky="cloudy", turn_dps=4.0, width=320, height=240, hfov_deg=17.0,
                       jitter_deg=0.03, roll_jitter_deg=0.03, imu_noise_deg=0.0)
    st, out = run(fl, StabiliseConfig(method=method, rebase_shift_px=20.0))
    rebased = [k for k, (_, tf) in enumerate(out) if tf.rebase is not None]
    assert len(rebased) >= 3 and st.n_rebases == len(rebased)
    g = grid_points(fl.camera.width, fl.camera.height, 6, 0.0)
    prev = 0
    for k, (_, tf) in enumerate(out[1:], start=1):
        assert tf.ok
        if tf.rebase is None:
            continue
        assert np.array_equal(tf.homography, np.eye(3))
        # old reference (frame prev) -> new reference (frame k), against the truth
        got = affine_points(tf.rebase, g)
        assert np.sqrt(np.mean(np.sum((got - best_rigid(fl, prev, k, g)) ** 2, axis=1))) < tol
        prev = k
    # between re-bases, each frame maps into its reference
    prev = 0
    for k, (_, tf) in enumerate(out[1:], start=1):
        if tf.rebase is not None:
            prev = k
            continue
        err = tf.to_ref(g) - best_rigid(fl, k, prev, g)
        assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < tol


def test_lost_image_method_reacquires_after_max_failures(blue):
    st, out = run(blue, StabiliseConfig(method="prc", max_failures=3))
    rebases = [k for k, (_, tf) in enumerate(out) if tf.rebase is not None]
    assert rebases == [3, 6, 9]
    assert not any(out[k][1].ok for k in rebases)


def test_bad_image_is_misuse(cloudy):
    st = Stabiliser(StabiliseConfig(), cloudy.camera)
    with pytest.raises(ValueError, match="camera is 320x240"):
        st.step(Frame(0, 0.0, np.zeros((10, 10), np.uint8)))
    with pytest.raises(ValueError, match="uint8"):
        st.step(Frame(0, 0.0, np.zeros((240, 320), np.float32)))


@pytest.mark.parametrize("field, value", [
    ("method", "fft"), ("auto_image", "imu"), ("min_confidence", 1.5), ("prc_strips", 0),
    ("max_shift_px", 0.5), ("flow_level", 1.5), ("flow_inlier_px", 0.0), ("imu_offset_s", 3.0),
    ("rebase_shift_px", -1.0), ("max_failures", 0), ("combine", "yes"),
])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ConfigError, match=rf"stabilise\.{field}"):
        StabiliseConfig(**{field: value})


def test_config_from_toml_table_rejects_unknown_keys():
    cfg = from_mapping(StabiliseConfig, {"method": "flow", "flow_features": 80}, "stabilise")
    assert cfg.method == "flow" and cfg.flow_features == 80
    with pytest.raises(ConfigError, match="stabilise.colour"):
        from_mapping(StabiliseConfig, {"colour": 1}, "stabilise")
    assert dataclasses.replace(cfg, method="none").method == "none"


def test_auto_rejects_an_image_match_the_imu_contradicts(cloudy):
    """A confident but false image match (a stub that jumps 10 px on one frame) is gated out
    once the IMU has been verified (here after 3 agreeing frames)."""
    from saa.stabilise.base import Motion

    st = Stabiliser(StabiliseConfig(method="auto", verify_frames=3), cloudy.camera)
    real = st._measure_image

    def fooled(frame, m_imu):
        m = real(frame, m_imu)
        return Motion(m.tx + 10.0, m.ty, m.theta, 0.9, True) if frame.index == 5 else m

    st._measure_image = fooled
    out = [st.step(f)[1] for f in cloudy.frames]
    assert out[5].method == "imu" and out[5].ok and st.n_gated == 1
    assert {tf.method for tf in out[1:5] + out[6:]} == {StabiliseConfig().auto_image + "+imu"}
    assert out[5].reason == "image rejected: disagrees with verified imu"
    assert residual_px(cloudy, out) < 0.5
