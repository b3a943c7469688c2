"""Simulator truth against the camera model, rendered contrast and SNR, jitter, determinism."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.core.geometry import R_BODY_FROM_CAM, ned_from_body, rot_y
from saa.io.flight import Truth
from saa.io.source import StateLog, open_source
from saa.sim import STATE_EXTRA, SimSource, Simulator, make_scenario, write_flight
from saa.core.types import Command

QUIET = dict(clouds=0.0, imu_noise_deg=0.0)


def read_state(path: Path) -> dict[str, np.ndarray]:
    with open(path / "state.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_truth_is_the_camera_projection_of_the_geometry(tmp_path: Path) -> None:
    scn = make_scenario("two-intruders", duration_s=3.0, jitter_px=3.0, camera_pitch_deg=2.0, **QUIET)
    sim = Simulator(scn, seed=4)
    for k in range(scn.n_frames):  # a commanded turn: bank shows in the camera attitude
        sim.step(Command(active=True, heading_cmd_deg=-25.0 if k > 5 else 0.0))
    cam = sim.camera
    st = {name: np.array([row[i] for row in sim.state_rows], dtype=float)
          for i, name in enumerate(("frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad") + STATE_EXTRA)}
    assert np.degrees(st["true_roll_rad"]).min() < -10.0
    assert len(sim.truth) == 2 * scn.n_frames
    n_in = 0
    for tt in sim.truth:
        k = tt.frame
        R = ned_from_body(st["true_roll_rad"][k], st["true_pitch_rad"][k], st["true_yaw_rad"][k]) \
            @ rot_y(math.radians(2.0)) @ R_BODY_FROM_CAM
        own = np.array([st["north_m"][k], st["east_m"][k], -st["alt_m"][k]])
        p, _, _ = sim.intruders[tt.target_id - 1].state(tt.time_s)
        x, y, vis = cam.project((R.T @ (p - own))[None])
        assert tt.in_image == int(vis[0])
        if not vis[0]:
            assert math.isnan(tt.x) and math.isnan(tt.y) and tt.visible == 0
            continue
        n_in += 1
        assert tt.x == pytest.approx(x[0], abs=1e-6)
        assert tt.y == pytest.approx(y[0], abs=1e-6)
        assert tt.range_m == pytest.approx(np.linalg.norm(p - own), rel=1e-9)
        lam, dl = cam.pixel_to_los([x[0]], [y[0]])
        assert tt.bearing_deg == pytest.approx(math.degrees(lam[0]), abs=1e-6)
        assert tt.elevation_deg == pytest.approx(math.degrees(dl[0]), abs=1e-6)
    assert n_in >= scn.n_frames


def twin_frames(scn_a, scn_b, seed: int, n: int):
    a, b = Simulator(scn_a, seed=seed), Simulator(scn_b, seed=seed)
    for _ in range(n):
        fa, ta = a.step()
        fb, _ = b.step()
        yield fa.image.astype(np.float64), fb.image.astype(np.float64), ta[0]


@pytest.mark.parametrize("name,contrast", [("head-on", -0.35), ("overtaking", 0.3)])
def test_rendered_contrast_matches_truth(name: str, contrast: float) -> None:
    kw = dict(duration_s=20.0, read_noise_grey=0.0, shot_gain=0.0, vignetting=0.6, jitter_px=1.0, **QUIET)
    with_t = make_scenario(name, contrast=contrast, **kw)
    without = make_scenario(name, contrast=0.0, **kw)
    for k, (a, b, tt) in enumerate(twin_frames(with_t, without, 7, 8)):
        d = a - b
        xi, yi = int(round(tt.x)), int(round(tt.y))
        win = d[yi - 12:yi + 13, xi - 12:xi + 13]
        peak = win.min() if contrast < 0 else win.max()
        assert peak == pytest.approx(tt.contrast_grey, abs=1.0)
        assert np.count_nonzero(d) == np.count_nonzero(win)  # nothing rendered elsewhere
        assert math.copysign(1, tt.contrast_grey) == math.copysign(1, contrast)


def test_snr_matches_measured_noise() -> None:
    kw = dict(duration_s=10.0, jitter_px=0.5, **QUIET)
    noisy = make_scenario("head-on", read_noise_grey=2.0, shot_gain=0.03, **kw)
    clean = make_scenario("head-on", read_noise_grey=0.0, shot_gain=0.0, **kw)
    diffs, sds = [], []
    for a, b, tt in twin_frames(noisy, clean, 11, 12):
        xi, yi = int(round(tt.x)), int(round(tt.y))
        diffs.append((a - b)[yi - 20:yi + 21, xi - 20:xi + 21].ravel())
        sds.append(abs(tt.contrast_grey) / tt.snr)  # the noise sd the truth used
        assert tt.snr_db == pytest.approx(20 * math.log10(tt.snr))
    measured = np.std(np.concatenate(diffs))
    # measured difference = noise + quantisation of both images (2 x 1/12)
    assert measured == pytest.approx(math.sqrt(np.mean(sds) ** 2 + 2 / 12), rel=0.05)


def test_snr_option_holds_the_peak_snr() -> None:
    scn = make_scenario("two-intruders", snr=3.0, duration_s=4.0, **QUIET)
    sim = Simulator(scn, seed=2)
    rows = [r for _, tr in sim.frames() for r in tr]
    assert all(r.snr == pytest.approx(3.0, rel=1e-4) for r in rows if r.visible)
    assert all(r.contrast_grey < 0 for r in rows if r.visible)
    far = make_scenario("head-on", duration_s=1.0, **QUIET)  # physical contrast: a dim target at 1.6 km
    assert 1.0 < Simulator(far, seed=2).step()[1][0].snr < 10.0


def test_jitter_in_pixels_matches_the_attitude_record() -> None:
    scn = make_scenario("no-intruder", width=512, height=384, clouds=0.6, jitter_px=3.0, cloud_drift_dps=0.0,
                        camera_pitch_deg=20.0,  # clouds fill the frame
                        imu_noise_deg=0.0, imu_bias_deg=0.5, read_noise_grey=0.5, shot_gain=0.0, duration_s=2.0)
    sim = Simulator(scn, seed=5)
    cam = sim.camera
    frames = [f for f, _ in sim.frames()]
    mount = rot_y(math.radians(20.0)) @ R_BODY_FROM_CAM
    R = [ned_from_body(f.attitude.roll, f.attitude.pitch, f.attitude.yaw) @ mount for f in frames]
    ref = frames[0].image.astype(np.float32)
    win = cv2.createHanningWindow(ref.shape[::-1], cv2.CV_32F)
    errs, moves = [], []
    for k in range(1, len(frames)):
        # predicted: where the centre of frame k sits in frame 0, from the IMU record and the camera model
        los = R[0].T @ R[k] @ cam.los_vector([cam.cx], [cam.cy])[0]
        x0, y0, _ = cam.project(los[None])
        pred = np.array([cam.cx - x0[0], cam.cy - y0[0]])  # image motion from frame 0 to frame k
        (dx, dy), _ = cv2.phaseCorrelate(ref, frames[k].image.astype(np.float32), win)
        errs.append(np.hypot(dx - pred[0], dy - pred[1]))
        moves.append(np.hypot(*pred))
    assert np.max(moves) > 3.0  # the jitter really moves the image
    assert np.median(errs) < 0.15 and np.max(errs) < 0.5


def test_imu_record_bias_noise_and_time_offset() -> None:
    fps = 15.0
    scn = make_scenario("no-intruder", width=128, height=96, imu_noise_deg=0.0, imu_bias_deg=0.3,
                        imu_offset_s=2 / fps, jitter_px=2.0, duration_s=2.0, clouds=0.0)
    sim = Simulator(scn, seed=9)
    list(sim.frames())
    st = np.array(sim.state_rows, dtype=float)
    imu, true = st[:, 2:5], st[:, 5:8]
    assert np.allclose(imu[2:] - true[:-2], sim.imu.bias, atol=1e-9)  # lags by two frames, plus the bias
    noisy = Simulator(make_scenario("no-intruder", width=128, height=96, imu_noise_deg=0.1, duration_s=4.0,
                                    clouds=0.0), seed=9)
    list(noisy.frames())
    st = np.array(noisy.state_rows, dtype=float)
    e = st[:, 2:5] - st[:, 5:8] - noisy.imu.bias
    assert np.std(e) == pytest.approx(math.radians(0.1), rel=0.15)


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    scn = make_scenario("two-intruders", duration_s=0.4, clouds=0.3, horizon=True, width=320, height=240)
    a = write_flight(scn, tmp_path / "a", seed=3)
    b = write_flight(scn, tmp_path / "b", seed=3)
    c = write_flight(scn, tmp_path / "c", seed=4)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) == 3 + 6
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert (a / "frames/000003.png").read_bytes() != (c / "frames/000003.png").read_bytes()


def test_flight_folder_reads_back(tmp_path: Path) -> None:
    scn = make_scenario("no-intruder", duration_s=0.5, width=200, height=150)
    out = write_flight(scn, tmp_path / "f", seed=1)
    assert (out / "truth.csv").read_text().strip().split(",")[:6] == ["frame", "time_s", "target_id", "x", "y", "range_m"]
    assert len((out / "truth.csv").read_text().strip().splitlines()) == 1  # header only
    src = open_source(out)
    frames = list(src)
    assert len(frames) == scn.n_frames and frames[0].image.shape == (150, 200)
    assert src.fps == 15.0 and src.camera().hfov_deg == pytest.approx(51.0)
    log = StateLog.read(out / "state.csv")
    assert frames[3].attitude == log.at_frame(3)


def test_clouds_occlude_intruders_beyond_them() -> None:
    base = dict(duration_s=0.5, clouds=1.0, jitter_px=0.0)
    hidden = Simulator(make_scenario("head-on", cloud_range_m=800.0, **base), seed=1)
    shown = Simulator(make_scenario("head-on", cloud_range_m=5000.0, **base), seed=1)
    for _ in range(5):
        h, s = hidden.step()[1][0], shown.step()[1][0]
        assert h.visible == 0 and h.occlusion > 0.9 and h.snr < 0.5 and h.in_image == 1
        assert s.visible == 1 and s.occlusion == 0.0 and s.snr > 1.0
    assert math.isfinite(h.x)  # in the image, just hidden
    # the default cloud layer hides intruders above it, not below
    layer = dict(clouds=1.0, cloud_base_m=200.0, jitter_px=0.0, duration_s=0.2)
    above = Simulator(make_scenario("head-on", vmd_m=300.0, **layer), seed=1).step()[1][0]
    below = Simulator(make_scenario("head-on", vmd_m=100.0, **layer), seed=1).step()[1][0]
    assert above.in_image == below.in_image == 1
    assert above.visible == 0 and above.occlusion > 0.9
    assert below.visible == 1 and below.occlusion == 0.0


def test_closed_loop_command_turns_the_ownship() -> None:
    scn = make_scenario("head-on", width=320, height=240, **QUIET)
    sim = Simulator(scn, seed=1)
    hold = Simulator(scn, seed=1)
    for _ in range(45):
        f, tr = sim.step(Command(active=True, heading_cmd_deg=30.0))
        g, _ = hold.step(Command(active=False, heading_cmd_deg=30.0))
    assert math.degrees(sim.ownship.heading) > 15.0 and sim.ownship.bank > 0
    assert hold.ownship.heading == 0.0
    assert tr[0].bearing_deg < -10.0  # the intruder moves left as we turn right
    plain = Simulator(scn, seed=1)
    for _ in range(45):
        p, _ = plain.step()
    assert np.array_equal(p.image, g.image)
    while not sim.done:
        sim.step(Command(active=True, heading_cmd_deg=30.0))
    assert sim.done and sim.min_range_m[0] > 150.0  # the turn avoided the collision


def test_reset_replays_the_same_flight() -> None:
    sim = Simulator(make_scenario("turning-intruder", width=160, height=120, duration_s=0.4), seed=6)
    first = [(f.image.copy(), t[0]) for f, t in sim.frames()]
    sim.reset()
    again = [(f.image, t[0]) for f, t in sim.frames()]
    assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(first, again))
    assert sim.meta["seed"] == 6 and sim.meta["scenario"]["name"] == "turning-intruder"


def test_sim_source_matches_the_flight_folder(tmp_path: Path) -> None:
    scn = make_scenario("head-on", width=160, height=120, duration_s=0.4, clouds=0.2)
    out = write_flight(scn, tmp_path / "f", seed=8)
    disk, live = open_source(out), SimSource(scn, seed=8)
    a, b = list(disk), list(live)
    assert len(a) == len(b) == live.n_frames == 6
    assert all(np.array_equal(x.image, y.image) for x, y in zip(a, b))
    assert all(abs(x.attitude.yaw - y.attitude.yaw) < 1e-5 for x, y in zip(a, b))  # state.csv has 6 digits
    assert live.camera() == disk.camera() and live.fps == disk.fps
    assert len(live.sim.truth) == 6


def test_integrated_contrast_follows_projected_area() -> None:
    scn = make_scenario("head-on", jitter_px=0.0, clouds=0.0, visibility_m=8000.0)
    sim = Simulator(scn, seed=0)
    traj = sim.intruders[0]
    R = (ned_from_body(0.0, 0.0, 0.0) @ R_BODY_FROM_CAM).T
    areas, ranges = [], []
    for t in (0.0, 16.0):  # 1600 m and 800 m
        own = np.array([25.0 * t, 0.0, -300.0])
        bg = np.full(sim.camera.shape, 180.0, np.float32)
        tt = sim._target(0, traj, t, bg, R, own)
        C = -0.35 * math.exp(-3.912 * tt.range_m / 8000.0)
        assert float(np.sum(bg - 180.0)) == pytest.approx(180.0 * C * tt.area_px, rel=1e-4)
        areas.append(tt.area_px)
        ranges.append(tt.range_m)
    # a distant head-on aircraft: projected area ~ (b f / R)^2 x (union of the bars' shape)
    # within 3 %: where thin parts share a fine cell, their union is taken as independent
    assert areas[1] / areas[0] == pytest.approx((ranges[0] / ranges[1]) ** 2, rel=0.03)
