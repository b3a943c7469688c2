"""Inertial stabilisation: the chapter's pixel shifts in closed form, rotation, time alignment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.frame import Attitude, Frame
from saa.io.source import StateLog
from saa.stabilise.imu import IMUEstimator, apply_homography, attitude_motion, homography_between

CAM = Camera.from_hfov(51.0, 1024, 768)
ZERO = Attitude(0.0, 0.0, 0.0)


def test_identity_attitude_is_identity_homography():
    a = Attitude(0.1, -0.05, 2.0)
    np.testing.assert_allclose(homography_between(CAM, a, a), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("dphi_deg", [-0.8, 0.05, 0.3])
def test_pitch_moves_the_scene_down_by_f_tan(dphi_deg):
    """Chapter: rho_i = f tan(phi_k - phi_0); pitch up moves the scene down (y grows)."""
    d = math.radians(dphi_deg)
    H = homography_between(CAM, ZERO, Attitude(0.0, d, 0.0))  # reference pixels -> raw pixels
    x, y = apply_homography(H, [[CAM.cx, CAM.cy]])[0]
    assert x == pytest.approx(CAM.cx, abs=1e-9)
    assert y - CAM.cy == pytest.approx(CAM.fy * math.tan(d), rel=1e-9)
    # the rigid fit over the frame: the chapter's shift, grown by the perspective
    # stretch dy/dphi = f (1 + (y - cy)^2 / f^2) averaged over the rows (<= 1 + (cy/f)^2)
    tx, ty, th = attitude_motion(CAM, Attitude(0.0, d, 0.0), ZERO)
    ratio = ty / (CAM.fy * math.tan(d))
    assert 1.0 < ratio < 1.0 + (CAM.cy / CAM.fy) ** 2
    assert abs(tx) < 1e-9 and abs(th) < 1e-9
    # and it fits the true homography better than the chapter's shift does
    from saa.stabilise.base import grid_points, rigid_ref_to_raw
    g = grid_points(CAM.width, CAM.height, 9)
    true = apply_homography(H, g)
    fit = g @ rigid_ref_to_raw(tx, ty, th, (CAM.cx, CAM.cy))[:, :2].T + rigid_ref_to_raw(tx, ty, th, (CAM.cx, CAM.cy))[:, 2]
    chap = g + [0.0, CAM.fy * math.tan(d)]
    assert np.sqrt(np.mean((fit - true) ** 2)) < np.sqrt(np.mean((chap - true) ** 2))


@pytest.mark.parametrize("dpsi_deg", [-0.5, 0.2])
def test_yaw_moves_the_scene_left_by_f_tan(dpsi_deg):
    d = math.radians(dpsi_deg)
    H = homography_between(CAM, ZERO, Attitude(0.0, 0.0, d))
    x, y = apply_homography(H, [[CAM.cx, CAM.cy]])[0]
    assert x - CAM.cx == pytest.approx(-CAM.fx * math.tan(d), rel=1e-9)
    assert y == pytest.approx(CAM.cy, abs=1e-9)


def test_roll_is_an_image_rotation_by_minus_roll():
    """Right wing down (roll > 0) turns the scene anticlockwise on screen: theta = -roll."""
    d = math.radians(0.7)
    tx, ty, th = attitude_motion(CAM, Attitude(d, 0.0, 0.0), ZERO)
    assert th == pytest.approx(-d, rel=1e-6)
    assert abs(tx) < 1e-6 and abs(ty) < 1e-6


def test_estimator_is_relative_to_the_reference_attitude():
    est = IMUEstimator(CAM)
    base = Attitude(0.02, 0.1, 1.5)   # flying with some bank and pitch, heading 86 deg
    est.set_reference(Frame(0, 0.0, np.zeros((768, 1024), np.uint8), base))
    m = est.measure(Frame(1, 0.1, np.zeros((768, 1024), np.uint8), base))
    assert m.ok and abs(m.tx) < 1e-9 and abs(m.ty) < 1e-9 and abs(m.theta) < 1e-12
    assert not est.measure(Frame(2, 0.2, np.zeros((768, 1024), np.uint8), None)).ok


def test_time_alignment_interpolates_the_log_with_the_offset():
    t = np.arange(0, 2, 0.01)
    pitch = 0.01 * t   # rad, a steady pitch rate
    log = StateLog(np.arange(len(t)), t, np.zeros_like(t), pitch, np.zeros_like(t))
    img = np.zeros((768, 1024), np.uint8)
    est = IMUEstimator(CAM, log=log, offset_s=0.05)
    assert est.attitude(Frame(0, 0.5, img)).pitch == pytest.approx(0.01 * 0.55)
    est.set_reference(Frame(0, 0.5, img))
    m = est.measure(Frame(1, 1.0, img))
    want = attitude_motion(CAM, Attitude(0.0, 0.01 * 1.05, 0.0), Attitude(0.0, 0.01 * 0.55, 0.0))
    assert (m.tx, m.ty, m.theta) == pytest.approx(want, abs=1e-9)
    unaligned = IMUEstimator(CAM, log=log)
    unaligned.set_reference(Frame(0, 0.5, img))
    assert unaligned.attitude(Frame(1, 1.0, img)).pitch == pytest.approx(0.01 * 1.0)


def test_offset_without_a_log_uses_the_last_frames():
    img = np.zeros((8, 8), np.uint8)
    cam = Camera.from_hfov(51.0, 8, 8)
    est = IMUEstimator(cam, offset_s=0.05)
    a0 = est.attitude(Frame(0, 0.0, img, Attitude(0.0, 0.0, 0.0)))
    a1 = est.attitude(Frame(1, 0.1, img, Attitude(0.0, 0.1, 0.0)))
    assert a0.pitch == 0.0
    assert a1.pitch == pytest.approx(0.15)   # extrapolated half a frame ahead
