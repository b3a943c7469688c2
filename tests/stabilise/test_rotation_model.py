"""The rotation model, the IMU check and the camera-IMU calibration, against direct equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.errors import ConfigError
from saa.core.types import Transform, affine_points
from saa.stabilise import StabiliseConfig, Stabiliser
from saa.stabilise.monitor import diagnose, name_axes
from saa.stabilise.rotation import (
    kabsch,
    project,
    raw_to_ref,
    rays,
    rigid_of_rotation,
    robust_rotation,
    rotation_from_rigid,
    rotation_from_rotvec,
)
from saa.tbd.base import warp_state

CAM = Camera.from_hfov(51, 320, 240)


def test_homography_transform_round_trip_and_points_loop(rng):
    H = raw_to_ref(CAM.K, rotation_from_rotvec([0.02, -0.03, 0.01]))
    tf = Transform(H)
    p = rng.uniform([0, 0], [320, 240], (20, 2))
    np.testing.assert_allclose(tf.to_raw(tf.to_ref(p)), p, atol=1e-9)
    direct = []
    for x, y in p:  # the projective map written out
        q = H @ np.array([x, y, 1.0])
        direct.append(q[:2] / q[2])
    np.testing.assert_allclose(affine_points(H, p), direct, atol=1e-12)


def test_raw_to_ref_is_the_ray_rotation(rng):
    R = rotation_from_rotvec([0.01, 0.02, -0.015])
    p_ref = rng.uniform([0, 0], [320, 240], (30, 2))
    p_raw = project(CAM.K, rays(CAM.K, p_ref) @ R.T)  # v = R u
    np.testing.assert_allclose(affine_points(raw_to_ref(CAM.K, R), p_raw), p_ref, atol=1e-9)


def test_kabsch_and_robust_rotation_recover_the_rotation(rng):
    R = rotation_from_rotvec([-0.02, 0.01, 0.03])
    P = rng.uniform([0, 0], [320, 240], (80, 2))
    Q = project(CAM.K, rays(CAM.K, P) @ R.T)
    np.testing.assert_allclose(kabsch(rays(CAM.K, P), rays(CAM.K, Q)), R, atol=1e-12)
    Q[:20] += rng.uniform(5, 20, (20, 2))  # a quarter of the vectors on a moving object
    Rh, inl = robust_rotation(P, Q, CAM.K)
    assert Rh is not None and inl[20:].all() and not inl[:20].any()
    np.testing.assert_allclose(Rh, R, atol=1e-9)


def test_rigid_and_rotation_are_inverse_and_move_the_principal_point():
    R = rotation_from_rigid(12.0, -7.0, 0.01, CAM.K)
    np.testing.assert_allclose(project(CAM.K, R[:, 2][None])[0], [CAM.cx + 12.0, CAM.cy - 7.0], atol=1e-9)
    np.testing.assert_allclose(rigid_of_rotation(R, CAM.K), (12.0, -7.0, 0.01), atol=1e-12)


def test_warp_state_homography_matches_a_loop_and_affine_path_is_bitwise(rng):
    img = rng.uniform(0, 1, (24, 32)).astype(np.float32)
    A = np.array([[1.0, 0.01, 1.5], [-0.01, 1.0, -0.5]])
    np.testing.assert_array_equal(warp_state(img, np.vstack([A, [0, 0, 1]])), warp_state(img, A))
    H = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.002, 0.0, 1.0]])
    out = warp_state(img, H)
    Hi = np.linalg.inv(H)
    for (y, x) in [(5, 7), (12, 20), (18, 3)]:  # out(p) = img(H^-1 p), bilinear
        q = Hi @ [x, y, 1.0]
        u, v = q[0] / q[2], q[1] / q[2]
        x0, y0 = math.floor(u), math.floor(v)
        a, b = u - x0, v - y0
        ref = ((1 - a) * (1 - b) * img[y0, x0] + a * (1 - b) * img[y0, x0 + 1] + (1 - a) * b * img[y0 + 1, x0]
               + a * b * img[y0 + 1, x0 + 1])
        assert abs(out[y, x] - ref) < 2e-3


@pytest.mark.parametrize("P_body, words", [
    (np.diag([-1.0, 1.0, 1.0]), "roll reversed"),
    (np.diag([-1.0, -1.0, 1.0]), "roll and pitch reversed"),
    (np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), "90 deg about yaw"),
])
def test_diagnosis_names_axis_faults(rng, P_body, words):
    from saa.core.geometry import R_BODY_FROM_CAM as B
    A = B.T @ P_body @ B  # camera axes
    r_imu = rng.normal(0, 0.01, (40, 3))
    t = np.arange(40) / 15.0
    name, res = diagnose(t, t - 0.1, np.arange(40) // 4, r_imu @ A.T, r_imu, 300.0)
    assert words in name and res["axes"] < 0.1 * res["none"]
    assert words in name_axes(A)


def test_diagnosis_names_offset_and_bias(rng):
    t = np.arange(60) / 15.0
    ep = np.arange(60) // 6
    tr = t[(ep * 6)]
    w = np.cumsum(np.cumsum(rng.normal(0, 0.001, (200, 3)), axis=0), axis=0)  # smooth attitude, 30 Hz knots
    tk = np.arange(200) / 30.0 - 1.0
    at = lambda s: np.stack([np.interp(s, tk, w[:, i]) for i in range(3)], axis=1)
    r_img = at(t) - at(tr)
    r_imu = at(t - 0.08) - at(tr - 0.08)  # the record lags by 80 ms
    name, res = diagnose(t, tr, ep, r_img, r_imu, 300.0)
    assert "time offset" in name and "lags" in name
    # sampled at 15 fps, the shifted record is interpolated between frames: the value is "about"
    assert 40 <= int(name.split("about ")[1].split(" ms")[0]) <= 100 and res["offset"] < 0.5 * res["none"]
    name, _ = diagnose(t, tr, ep, r_img, at(t + 0.05) - at(tr + 0.05), 300.0)  # and an IMU that leads
    assert "leads" in name
    b = np.radians([0.3, -0.4, 0.5])
    name, _ = diagnose(t, tr, ep, r_img, r_img + b * (t - tr)[:, None], 300.0)
    assert name.startswith("bias") and "0.71 deg/s" in name


def test_mount_rotation_matches_procrustes_and_ignores_offset_and_drift(rng):
    """The linearised fit against orthogonal Procrustes (SVD) on the same vectors, written out."""
    from saa.core.geometry import rot_x, rot_z
    from saa.stabilise.monitor import mount_rotation

    n = 90
    t = np.arange(n) / 15.0
    ep = np.arange(n) // 30
    a = np.cumsum(rng.normal(0, 0.004, (n, 3)), axis=0)
    M = rot_z(np.radians(0.7)) @ rot_x(np.radians(1.8))
    b = a @ M.T
    U, _, Vt = np.linalg.svd((b - b.mean(0)).T @ (a - a.mean(0)))
    M_ref = U @ Vt
    ang_ref = np.degrees(np.arccos((np.trace(M_ref) - 1) / 2))
    W = np.array([300.0, 300.0, 150.0])
    drift = np.outer(t - t[ep * 30], [1e-3, -2e-3, 5e-4]) + 0.01 * ep[:, None]  # offset + drift per epoch
    ang, chi2, _ = mount_rotation(t, ep, b + drift + rng.normal(0, 1e-5, (n, 3)), a, W)
    assert abs(ang - ang_ref) < 0.05 and chi2 > 1e3
    ang0, chi0, _ = mount_rotation(t, ep, a + drift + rng.normal(0, 1e-4, (n, 3)), a, W)
    assert ang0 < 0.5 and chi0 < 25.0


def test_auto_warns_of_a_boresight_error_and_not_of_a_good_mount():
    for fault, warned in (("boresight-2", True), ("", False)):
        cam, frames = _flight(fault, 8.0)
        st = Stabiliser(StabiliseConfig(method="auto"), cam)
        for f in frames:
            st.estimate(f)
        assert st.monitor.state == "verified"
        assert any("boresight" in w for w in st.warnings) == warned, (fault, st.monitor.mount_deg, st.warnings)


def test_no_mount_warning_on_motion_too_small_to_measure_it():
    """A pixel of jitter, the frames replayed in a loop (as `saa bench` steps them): the image
    estimate's own errors fit as a rotation of degrees; the check must stay silent."""
    from saa.bench.stabilise import jitter_flight

    fl = jitter_flight(16, seed=3, sky="cloudy", jitter_deg=0.0534, roll_jitter_deg=0.0267)
    st = Stabiliser(StabiliseConfig(method="auto"), fl.camera)
    st.step(fl.frames[0])
    for k in range(90):
        st.step(fl.frames[1 + k % 15])
    assert st.monitor.state == "verified" and st.warnings == []


def test_config_validates_mount():
    with pytest.raises(ConfigError, match="imu_mount"):
        StabiliseConfig(imu_mount=(1.0, 0, 0, 0, 2.0, 0, 0, 0, 1.0))
    with pytest.raises(ConfigError, match="imu_mount"):
        StabiliseConfig(imu_mount=(1.0, 0.0))
    assert StabiliseConfig(imu_mount=[-1, 0, 0, 0, 1, 0, 0, 0, 1]).imu_mount[0] == -1.0


def _flight(fault, seconds=10.0):
    from saa.sim import Simulator, make_scenario

    scn = make_scenario("no-intruder", clouds=0.6, duration_s=seconds, fps=15, jitter_walk_px=2.0,
                        roll_osc_deg=0.6, cloud_drift_dps=0.0, imu_noise_deg=0.01, imu_fault=fault,
                        width=320, height=240)
    sim = Simulator(scn, seed=2)
    return sim.camera, [f for f, _ in sim.frames()]


@pytest.mark.parametrize("fault", ["sign-roll-pitch", "mount-90"])
def test_auto_warns_once_naming_the_fault_and_uses_the_image(fault):
    cam, frames = _flight(fault, 6.0)
    st = Stabiliser(StabiliseConfig(method="auto"), cam)
    tfs = [st.estimate(f) for f in frames]
    assert len(st.warnings) == 1
    assert ("roll and pitch reversed" if fault == "sign-roll-pitch" else "90 deg about yaw") in st.warnings[0]
    assert all(tf.method == StabiliseConfig().auto_image for tf in tfs[-30:])


def test_calibration_recovers_known_mount_errors():
    """Tolerances: signed axis permutation exact; boresight within 1 deg; offset within 10 ms."""
    from saa.stabilise.calibration import calibrate

    cam, frames = _flight("sign-roll")
    c = calibrate(frames, cam)
    assert "roll reversed" in c.description and c.rms_after_px < 0.5 * c.rms_before_px
    cam, frames = _flight("mount-90")
    c = calibrate(frames, cam)
    from saa.core.geometry import R_BODY_FROM_CAM as B
    np.testing.assert_array_equal(B @ c.permutation @ B.T, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    cam, frames = _flight("boresight-2")
    c = calibrate(frames, cam)
    assert abs(c.boresight_deg - 2.0) < 1.0
    cam, frames = _flight("offset-0.08")
    c = calibrate(frames, cam)
    assert abs(c.offset_s - 0.08) < 0.01
    assert "[stabilise]" in c.toml() and "imu_offset_s = 0.0" in c.toml()


def test_warp_takes_the_affine_path_only_where_it_is_exact(rng):
    import cv2

    from saa.stabilise.base import affine_within, warp_to_reference

    img = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 3).astype(np.uint8)
    roll = raw_to_ref(CAM.K, rotation_from_rotvec([0.0, 0.0, 0.01]))  # a pure roll is affine
    assert affine_within(roll, 320, 240) is not None
    ref = cv2.warpPerspective(img, roll, (320, 240), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert np.abs(warp_to_reference(img, roll).astype(int) - ref).max() <= 1
    pan = raw_to_ref(CAM.K, rotation_from_rotvec([0.0, 0.01, 0.0]))  # a pan bends the map: not affine
    assert affine_within(pan, 320, 240) is None


def test_monitor_reports_dropped_values_once_and_not_for_a_source_without_imu():
    from saa.stabilise.monitor import ImuMonitor

    mon = ImuMonitor(300.0)
    for _ in range(60):
        mon.observe_attitude(None)
    assert mon.warnings == []
    for k in range(60):
        mon.observe_attitude(None if k % 4 == 3 else (0.0, 0.0, 0.001 * k))
    assert len(mon.warnings) == 1 and "dropped values" in mon.warnings[0]


def test_cross_det_and_kabsch_match_their_written_out_forms(rng):
    from saa.stabilise.rotation import _cross, _det3

    a, b = rng.normal(size=(7, 5, 3)), rng.normal(size=(7, 5, 3))
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))
    for M in rng.normal(size=(20, 3, 3)):
        assert _det3(M) == pytest.approx(np.linalg.det(M), rel=1e-12, abs=1e-12)
    # Wahba: the rotation maximising sum w v^T R u, searched over reflections written out
    u, v, w = rng.normal(size=(30, 3)), rng.normal(size=(30, 3)), rng.uniform(0.1, 1.0, 30)
    U, _, Vt = np.linalg.svd(sum(wi * np.outer(vi, ui) for ui, vi, wi in zip(u, v, w)))
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    np.testing.assert_allclose(kabsch(u, v, w), R, atol=1e-12)
    assert np.linalg.det(kabsch(u, -v)) == pytest.approx(1.0)
