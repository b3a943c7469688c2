"""Tracker: estimation, own-rotation removal, association, life cycle, contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.errors import ConfigError
from saa.core.frame import Attitude
from saa.core.geometry import R_BODY_FROM_CAM, ned_from_body
from saa.track import Tracker, TrackerConfig
from saa.core.types import Detections

CAM = Camera.from_hfov(51.0, 1024, 768)
FPS = 15.0


def pixel_of_ned(u_ned: np.ndarray, att: Attitude) -> np.ndarray:
    """Pixel of a fixed NED direction seen with attitude ``att``."""
    r = ned_from_body(att.roll, att.pitch, att.yaw) @ R_BODY_FROM_CAM
    x, y, vis = CAM.project((r.T @ u_ned)[None])
    assert vis[0]
    return np.array([x[0], y[0]])


def ned_dir(az: float, el: float) -> np.ndarray:
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])


def dets(xy, score=None) -> Detections:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    s = np.ones(len(xy)) if score is None else np.asarray(score, float)
    return Detections(xy, s)


def test_ids_start_at_one_and_stationary_camera_target_converges(rng):
    trk = Tracker(TrackerConfig(), CAM)
    truth = np.array([700.0, 250.0])
    lam, dl = CAM.pixel_to_los([truth[0]], [truth[1]])
    for k in range(150):
        out = trk.step(k / FPS, dets(truth + rng.normal(0, 0.7, 2)), None)
    assert trk.frame == "camera"
    assert [t.track_id for t in out] == [1]
    t = out[0]
    assert t.status == "confirmed"
    # error well inside a few sigma, and sigma well below the single-measurement noise
    assert abs(t.bearing - lam[0]) < 4 * t.angle_std[0]
    assert abs(t.elevation - dl[0]) < 4 * t.angle_std[1]
    assert t.angle_std[0] < 0.5 * 0.7 / CAM.fx
    assert abs(t.bearing_rate) < 4 * t.rate_std[0] and abs(t.elevation_rate) < 4 * t.rate_std[1]
    assert np.allclose(t.xy, truth, atol=0.5)


def test_constant_rate_in_level_frame_is_recovered(rng):
    att = Attitude(0.02, 0.05, 1.0)
    rate = (0.010, -0.004)  # rad/s azimuth, elevation
    trk = Tracker(TrackerConfig(), CAM)
    for k in range(120):
        t = k / FPS
        u = ned_dir(1.05 + rate[0] * t, 0.02 + rate[1] * t)
        out = trk.step(t, dets(pixel_of_ned(u, att) + rng.normal(0, 0.7, 2)), att)
    assert trk.frame == "level"
    (tr,) = out
    assert abs(tr.bearing_rate - rate[0]) < 4 * tr.rate_std[0]
    assert abs(tr.elevation_rate - rate[1]) < 4 * tr.rate_std[1]
    assert tr.rate_std[0] < 2e-3


def test_own_rotation_removed_for_a_static_target(rng):
    """A fixed direction seen while yawing at 0.1 rad/s: ~zero rate in level, ~ -yaw rate in camera."""
    u = ned_dir(0.3, 0.01)
    yaw_rate = 0.1
    results = {}
    for mode in ("level", "camera"):
        trk = Tracker(TrackerConfig(frame=mode, accel_noise_mradps2=3.0), CAM)
        r = np.random.default_rng(1)
        for k in range(60):
            t = k / FPS
            att = Attitude(0.0, 0.0, 0.3 - 0.2 + yaw_rate * t)
            out = trk.step(t, dets(pixel_of_ned(u, att) + r.normal(0, 0.5, 2)), att)
        results[mode] = out[0]
    lev, cam = results["level"], results["camera"]
    assert abs(lev.bearing_rate) < 4 * lev.rate_std[0] and abs(lev.bearing_rate) < 2e-3
    assert cam.bearing_rate == pytest.approx(-yaw_rate, rel=0.1)
    # the camera-frame angles reported are the same in both modes (this frame's eq. 10.4)
    assert lev.bearing == pytest.approx(cam.bearing, abs=3e-3)


def _crossing_run(backend: str, seed: int, n_frames: int = 90, clutter: int = 4):
    r = np.random.default_rng(seed)
    trk = Tracker(TrackerConfig(backend=backend), CAM)
    history = []
    for k in range(n_frames):
        a = np.array([300.0 + 5.0 * k, 380.0 + 0.5 * k])
        b = np.array([750.0 - 5.0 * k, 420.0 - 0.5 * k])
        truth = np.stack([a, b])
        xy = truth + r.normal(0, 0.7, (2, 2))
        cl = r.uniform([0, 0], [1023, 767], (clutter, 2))
        out = trk.step(k / FPS, dets(np.vstack([xy, cl]), r.uniform(1, 2, 2 + clutter)), None)
        history.append((truth, out))
    return history


def test_two_crossing_targets_in_clutter_keep_their_ids():
    history = _crossing_run("lean", 3)
    owner: dict[int, int] = {}
    for truth, out in history:
        for tr in out:
            d = np.linalg.norm(truth - tr.xy, axis=1)
            if d.min() < 5.0:
                owner.setdefault(tr.track_id, int(np.argmin(d)))
                assert owner[tr.track_id] == int(np.argmin(d)), "ID switch"
    truth, out = history[-1]
    ids = {tr.track_id: tr for tr in out}
    assert sorted(owner.values()) == [0, 1]  # each target got exactly one track for the run
    assert all(tid in ids for tid in owner)
    false = {tr.track_id for _, o in history for tr in o} - set(owner)
    assert len(false) <= 1  # 4 clutter points/frame rarely pass 4-of-6 confirmation


def test_backends_agree():
    lean = _crossing_run("lean", 5, n_frames=25, clutter=2)
    ss = _crossing_run("stonesoup", 5, n_frames=25, clutter=2)
    for (_, a), (_, b) in zip(lean, ss):
        assert [t.track_id for t in a] == [t.track_id for t in b]
        for ta, tb in zip(a, b):
            assert np.allclose(ta.xy, tb.xy, atol=1e-5)
            # same numbers to a thousandth of their own uncertainty (finite-difference Jacobians)
            assert abs(ta.bearing_rate - tb.bearing_rate) < 1e-3 * ta.rate_std[0]
            assert abs(ta.elevation_rate - tb.elevation_rate) < 1e-3 * ta.rate_std[1]
            assert np.allclose(ta.rate_std, tb.rate_std, rtol=1e-5)


def test_m_of_n_confirmation_and_deletion_timing():
    cfg = TrackerConfig(confirm_m=3, confirm_n=5, report_tentative=True, max_coast_s=0.5)
    trk = Tracker(cfg, CAM)
    p = np.array([512.0, 384.0])
    dt = 0.125
    pattern = [True, True, False, True, True, False, False, False, False, False]
    status = []
    for k, hit in enumerate(pattern):
        out = trk.step(k * dt, dets(p if hit else np.zeros((0, 2))), None)
        status.append([(t.track_id, t.status) for t in out])
    assert status[0] == [(-1, "tentative")]
    assert status[2] == [(-1, "tentative")]
    assert status[3] == [(1, "confirmed")]  # third hit in the first five frames
    assert status[5] == [(1, "coasting")]
    # last hit at k=4 (t=0.5); coasting while t - 0.5 <= 0.5, i.e. up to k=8
    assert status[8] == [(1, "coasting")]
    assert status[9] == []


def test_tentative_deleted_when_m_of_n_unreachable():
    trk = Tracker(TrackerConfig(confirm_m=3, confirm_n=5, report_tentative=True), CAM)
    p = np.array([100.0, 100.0])
    seq = [trk.step(k * 0.1, dets(p if k == 0 else np.zeros((0, 2))), None) for k in range(4)]
    assert [len(s) for s in seq] == [1, 1, 1, 0]  # after 3 misses 1 + 1 remaining < 3


def test_tentative_not_reported_by_default_and_ids_not_consumed_by_clutter(rng):
    trk = Tracker(TrackerConfig(), CAM)
    for k in range(30):
        out = trk.step(k / FPS, dets(rng.uniform([0, 0], [1023, 767], (3, 2))), None)
        assert all(t.status != "tentative" for t in out)
    for k in range(30, 40):
        out = trk.step(k / FPS, dets([[400.0, 400.0]]), None)
    assert 1 in [t.track_id for t in out]


def test_contract_reset_determinism_empty_and_no_mutation(rng):
    xy = rng.uniform([0, 0], [1023, 767], (20, 3, 2))
    xy[:, 0] = [500.0, 300.0]
    frames = [Detections(xy[k], np.ones(3)) for k in range(20)]
    copies = [f.xy.copy() for f in frames]
    trk = Tracker(TrackerConfig(), CAM)
    first = [trk.step(k / FPS, f, Attitude(0, 0, 0.1)) for k, f in enumerate(frames)]
    trk.reset()
    second = [trk.step(k / FPS, f, Attitude(0, 0, 0.1)) for k, f in enumerate(frames)]
    other = Tracker(TrackerConfig(), CAM)
    third = [other.step(k / FPS, f, Attitude(0, 0, 0.1)) for k, f in enumerate(frames)]
    key = lambda run: [[(t.track_id, tuple(t.xy), t.bearing_rate) for t in o] for o in run]  # noqa: E731
    assert key(first) == key(second) == key(third)
    assert all(np.array_equal(f.xy, c) for f, c in zip(frames, copies))
    assert len(first[-1]) >= 1
    empty = Tracker(TrackerConfig(), CAM)
    assert empty.step(0.0, Detections.empty(), None) == []
    assert empty.step(0.1, Detections(np.array([[np.nan, 1.0]]), [1.0]), None) == []


def test_bad_input_raises_clear_errors():
    trk = Tracker(TrackerConfig(), CAM)
    trk.step(1.0, Detections.empty(), None)
    with pytest.raises(ValueError, match="backwards"):
        trk.step(0.5, Detections.empty(), None)
    with pytest.raises(ValueError, match="finite"):
        trk.step(float("nan"), Detections.empty(), None)
    with pytest.raises(ConfigError, match="track.confirm_m"):
        TrackerConfig(confirm_m=7, confirm_n=5)
    with pytest.raises(ConfigError, match="track.backend"):
        TrackerConfig(backend="magic")


def test_coasting_track_leaving_the_image_is_deleted():
    trk = Tracker(TrackerConfig(confirm_m=2, confirm_n=2, max_coast_s=5.0), CAM)
    for k in range(30):  # moving right at 8 px/frame towards the edge
        out = trk.step(k / FPS, dets([[700.0 + 8.0 * k, 300.0]]), None)
    assert out and out[0].xy[0] > 900
    alive = []
    for k in range(30, 50):
        out = trk.step(k / FPS, Detections.empty(), None)
        alive.append(bool(out))
    assert alive[0] and not alive[-1]  # coasts, then leaves the image (before max_coast_s)
    for k in range(50, 52):
        out = trk.step(k / FPS, Detections.empty(), None)
    assert out == []


def test_manoeuvre_adaptation_keeps_a_near_miss_longer():
    """A 40 m miss at 50 m/s: bearing atan(d / r) accelerates as 2 d v^2 / r^3 near CPA
    (60 mrad/s^2 at 150 m). Bearing at which the first track is lost, with and without."""
    def lost_at(cfg):
        r = np.random.default_rng(7)
        trk = Tracker(cfg, CAM)
        for k in range(int(17.6 * FPS)):
            t = k / FPS
            lam = math.atan2(40.0, 900.0 - 50.0 * t)
            x, _ = CAM.los_to_pixel([lam], [0.0])
            out = trk.step(t, dets([[x[0] + r.normal(0, 0.7), 383.5 + r.normal(0, 0.7)]]), None)
            if any(tr.track_id != 1 for tr in out):
                return math.degrees(lam)
        return 90.0
    adaptive, fixed = lost_at(TrackerConfig()), lost_at(TrackerConfig(max_q_scale=1.0))
    assert adaptive > 15.0 and adaptive > fixed + 3.0  # followed to ~140 m instead of ~200 m


def test_heading_through_south_wraps_cleanly(rng):
    """Yaw crossing +pi -> -pi: the level-frame azimuth wraps, the track and its zero rate do not."""
    u = ned_dir(math.pi - 0.01, 0.0)
    trk = Tracker(TrackerConfig(), CAM)
    for k in range(60):
        t = k / FPS
        att = Attitude(0.0, 0.0, float(np.angle(np.exp(1j * (math.pi - 0.1 + 0.05 * t)))))
        out = trk.step(t, dets(pixel_of_ned(u, att) + rng.normal(0, 0.5, 2)), att)
    assert [tr.track_id for tr in out] == [1]
    assert abs(out[0].bearing_rate) < 4 * out[0].rate_std[0]
