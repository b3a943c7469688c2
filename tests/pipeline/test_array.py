"""Tests of the camera array (saa.pipeline.array): mounts, the stabiliser's mount, fusion."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.geometry import R_BODY_FROM_CAM, body_from_cam, ned_from_body
from saa.core.types import Alert, Track
from saa.pipeline.array import ID_STRIDE, array_yaws_deg, fuse_tracks, imu_mount_for
from saa.stabilise.imu import rotation_from_rotvec, rotvec


def _track(tid, b, e=0.0):
    return Track(tid, np.zeros(2), b, e, 1e-3, 0.0, np.full(2, 1e-4), "confirmed")


def test_array_yaws_abut_on_the_nose():
    for n in range(1, 6):
        y = np.array(array_yaws_deg(n, 51.0))
        assert len(y) == n and y.sum() == pytest.approx(0.0)
        np.testing.assert_allclose(np.diff(y), 51.0)  # edge to edge: no gap, no overlap
    with pytest.raises(ValueError):
        array_yaws_deg(0, 51.0)


def test_body_bearing_is_camera_bearing_plus_yaw():
    # a level direction at body azimuth a: in the camera turned by yaw its bearing atan(X/Z) is a - yaw
    for yaw in np.radians([-51.0, 0.0, 51.0, 100.0]):
        for a in yaw + np.radians([-20.0, 0.0, 13.0]):
            d_body = np.array([math.cos(a), math.sin(a), 0.0])
            d = body_from_cam(yaw).T @ d_body
            assert math.atan2(d[0], d[2]) + yaw == pytest.approx(a, abs=1e-12)
            assert math.atan2(-d[1], d[2]) == pytest.approx(0.0, abs=1e-12)


def test_imu_mount_maps_the_forward_rotation_to_the_side_camera():
    """Camera i's rotation between two attitudes, built directly, equals the forward camera's
    rotation vector turned by the mount correction."""
    rng = np.random.default_rng(1)
    for yaw in np.radians([-51.0, 51.0, 102.0]):
        M = np.array(imu_mount_for(yaw)).reshape(3, 3)
        np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-12)
        C_i = body_from_cam(yaw)
        for _ in range(5):
            a0, a1 = rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)
            R0 = R_BODY_FROM_CAM.T @ ned_from_body(*a1).T @ (R_BODY_FROM_CAM.T @ ned_from_body(*a0).T).T
            Ri = C_i.T @ ned_from_body(*a1).T @ (C_i.T @ ned_from_body(*a0).T).T
            np.testing.assert_allclose(rotation_from_rotvec(M @ rotvec(R0)), Ri, atol=1e-9)
    assert imu_mount_for(0.0) == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def test_fuse_tracks_body_frame_ids_and_duplicates():
    yaws = np.radians(array_yaws_deg(3, 51.0))
    t0, t1, t2 = _track(1, 0.1), _track(1, -0.2), _track(2, math.radians(25.0))
    a0 = Alert(1, "none", "")
    a2 = Alert(2, "warning", "", ttc_s=10.0)
    # camera 2 (right) sees an aircraft at its -25.6 deg = body +25.4 deg: the same as camera 1's track 2
    dup = _track(7, math.radians(25.4) - yaws[2])
    tracks, alerts = fuse_tracks([([t1], []), ([t0, t2], [a0, a2]), ([dup], [Alert(7, "none", "")])], yaws)
    bearings = sorted(round(math.degrees(t.bearing), 6) for t in tracks)
    assert len(tracks) == 3  # the duplicate merged
    assert bearings == sorted(round(v, 6) for v in (math.degrees(-0.2) - 51.0, math.degrees(0.1), 25.0))
    ids = {t.track_id for t in tracks}
    assert ids == {1, ID_STRIDE + 1, ID_STRIDE + 2}
    warn = [a for a in alerts if a.level == "warning"]
    assert len(warn) == 1 and warn[0].track_id == ID_STRIDE + 2  # the warning's track kept, renamed
    # one camera at yaw 0: the camera's own tracks and alerts, untouched
    tr, al = fuse_tracks([([t0, t2], [a0, a2])], (0.0,))
    assert tr[0] is t0 and tr[1] is t2 and al == [a0, a2]


def test_array_pipeline_of_one_forward_camera_is_the_pipeline():
    from saa.pipeline.array import ArrayPipeline
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline
    from saa.sim import make_scenario
    from saa.sim.simulator import Simulator

    scn = make_scenario("head-on", duration_s=0.6, clouds=0.1)
    scn = dataclasses.replace(scn, width=256, height=192)
    sim = Simulator(scn, seed=3)
    frames = [f for f, _ in sim.frames()]
    a = ArrayPipeline(PipelineConfig(), sim.camera, (0.0,))
    p = Pipeline(PipelineConfig(), sim.camera)
    for f in frames:
        ra, rp = a.step([f]), p.step(f)
        assert repr(ra.command) == repr(rp.command)
        assert [t.track_id for t in ra.tracks] == [t.track_id for t in rp.tracks]


def test_simulator_side_camera_sees_the_side():
    from saa.sim import make_scenario
    from saa.sim.simulator import Simulator

    scn = dataclasses.replace(make_scenario("head-on", duration_s=0.2, clouds=0.0), jitter_px=0.0)
    fwd, right = Simulator(scn, seed=1), Simulator(scn, seed=1, camera_yaw_deg=51.0)
    p = fwd.intruders[0].state(0.0)[0] - fwd.ownship.position
    az = math.degrees(math.atan2(p[1], p[0]))
    t_f, t_r = fwd.step()[1][0], right.step()[1][0]
    assert t_f.bearing_deg == pytest.approx(az, abs=1e-6)
    assert t_r.bearing_deg == pytest.approx(az - 51.0, abs=1e-6)
    assert Camera.from_hfov(51.0, 64, 48).hfov_deg == pytest.approx(51.0)


def test_side_camera_stabiliser_verifies_the_imu_through_the_mount():
    """A camera turned 51 deg, rolling: told the mount, its stabiliser finds the IMU agreeing with
    the image and combines them; not told, the IMU record does not fit its image motion."""
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline
    from saa.sim import make_scenario
    from saa.sim.simulator import Simulator

    scn = dataclasses.replace(make_scenario("head-on", duration_s=2.0, clouds=0.3), width=320, height=240,
                              roll_osc_deg=3.0, roll_osc_hz=0.5)
    choice = {}
    for told in (True, False):
        sim = Simulator(scn, seed=2, camera_yaw_deg=51.0)
        cfg = PipelineConfig()
        if told:
            cfg = cfg.with_stage("stabilise", imu_mount=imu_mount_for(math.radians(51.0)))
        p = Pipeline(cfg, sim.camera)
        for f, _ in sim.frames():
            p.step(f)
        choice[told] = p.stabiliser.last_choice
    assert choice[True] == "prc+imu" and choice[False] != "prc+imu"
