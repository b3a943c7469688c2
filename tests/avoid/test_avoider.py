"""Tests of the bearing-based avoidance law (saa.avoid.avoider)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.avoid.avoider import (
    AvoidConfig,
    Avoider,
    command_row,
    error_function,
    interaction_matrix,
    interaction_matrix_px,
    limit_heading,
    select_threat,
    turn_sense,
    vertical_sense,
    waypoint_ne,
    yaw_rate_command,
)
from saa.core.camera import Camera
from saa.core.errors import ConfigError
from saa.core.geometry import rot_y
from saa.core.types import Alert, Track

CAM = Camera.from_hfov(51.0, 1024, 768)
DEG = math.pi / 180


def track(bearing_deg: float, elevation_deg: float = 0.0, tid: int = 1) -> Track:
    b, e = bearing_deg * DEG, elevation_deg * DEG
    x, y = CAM.los_to_pixel(b, e)
    return Track(tid, np.array([float(x), float(y)]), b, e, 0.0, 0.0, np.zeros(2), "confirmed", 10, 0, 10)


def warn(tid: int = 1, level: str = "warning", ttc: float = float("nan")) -> Alert:
    return Alert(tid, level, "test", ttc_s=ttc)


# --------------------------------------------------------------------------- error function
def test_error_function_maximum_at_lambda_d():
    lam = np.linspace(-0.8, 0.8, 16001)
    for lam_d in (0.0, 0.2, -0.445):
        g = error_function(lam, phi_max=0.5, lambda_d=lam_d, c=15.0)
        assert lam[np.argmax(g)] == pytest.approx(lam_d, abs=1e-4)
        assert float(error_function(lam_d, phi_max=0.5, lambda_d=lam_d, c=15.0)) == pytest.approx(0.5)
        assert np.all(g <= 0.5 + 1e-15) and np.all(g > 0)


def test_error_function_symmetric_and_monotone():
    d = np.linspace(0.0, 1.0, 501)
    lam_d = 0.1
    right = error_function(lam_d + d, phi_max=1.0, lambda_d=lam_d, c=7.0)
    left = error_function(lam_d - d, phi_max=1.0, lambda_d=lam_d, c=7.0)
    np.testing.assert_allclose(right, left, rtol=1e-12)
    assert np.all(np.diff(right) < 0)  # strictly decreasing away from lambda_d


def test_error_function_is_exponential_of_squared_offset():
    # Closed form, by a direct loop: ln(Gamma / Phi_max) = -c (lambda - lambda_d)^2.
    lam = np.linspace(-1.0, 1.0, 41)
    phi, lam_d, c = 0.4, -0.05, 12.0
    g = error_function(lam, phi_max=phi, lambda_d=lam_d, c=c)
    ref = np.array([phi * math.exp(-c * (v - lam_d) ** 2) for v in lam])
    np.testing.assert_allclose(g, ref, rtol=1e-12)
    # ln Gamma is an exact quadratic in lambda: third differences vanish, second are -2c h^2.
    lg = np.log(g)
    h = lam[1] - lam[0]
    np.testing.assert_allclose(np.diff(lg, 2), -2 * c * h * h, rtol=1e-9)


def test_error_function_gain_sets_decay():
    edge = 25.5 * DEG
    assert float(error_function(edge, phi_max=1.0, c=15.0)) == pytest.approx(0.05, abs=0.002)
    assert float(error_function(edge, phi_max=1.0, c=30.0)) < float(error_function(edge, phi_max=1.0, c=15.0))


# --------------------------------------------------------------------------- interaction matrix
def _normalised(p):
    return np.array([p[0] / p[2], p[1] / p[2]])


@pytest.mark.parametrize("point", [(0.0, 0.0, 50.0), (12.0, -5.0, 40.0), (-20.0, 8.0, 90.0)])
def test_interaction_matrix_matches_finite_differences(point):
    # A static point seen by a moving camera: p_dot = -v - w x p (camera frame).
    p = np.array(point)
    L = interaction_matrix(*_normalised(p), depth=p[2])
    h = 1e-6
    num = np.zeros((2, 6))
    for k in range(6):
        tw = np.zeros(6)
        tw[k] = 1.0
        v, w = tw[:3], tw[3:]
        p2 = p + h * (-v - np.cross(w, p))
        num[:, k] = (_normalised(p2) - _normalised(p)) / h
    np.testing.assert_allclose(L, num, atol=1e-5)


def test_interaction_matrix_closed_form_and_pinv():
    x, y, Z = 0.3, -0.2, 10.0
    L = interaction_matrix(x, y, Z)
    expect = np.array([[-0.1, 0, 0.03, -0.06, -1.09, -0.2], [0, -0.1, -0.02, 1.04, 0.06, -0.3]])
    np.testing.assert_allclose(L, expect, atol=1e-12)
    # Pseudo-inverse of a full-row-rank 2x6 matrix: L^T (L L^T)^-1.
    np.testing.assert_allclose(np.linalg.pinv(L), L.T @ np.linalg.inv(L @ L.T), atol=1e-12)
    Lpx = interaction_matrix_px(CAM, math.atan(x), math.atan(-y), Z)
    np.testing.assert_allclose(Lpx, np.diag([CAM.fx, CAM.fy]) @ L, rtol=1e-12)
    with pytest.raises(ValueError, match="depth"):
        interaction_matrix(0.0, 0.0, 0.0)


def test_yaw_rate_on_horizon_is_eta_gamma():
    for b in (-20.0, -3.0, 0.0, 7.0, 24.0):
        r = yaw_rate_command(b * DEG, 0.0, CAM, gamma=0.3, sense=1, eta=0.6)
        assert r == pytest.approx(0.18, rel=1e-12)
        assert yaw_rate_command(b * DEG, 0.0, CAM, gamma=0.3, sense=-1, eta=0.6) == pytest.approx(-0.18)


def test_yaw_rate_is_the_pseudo_inverse_of_the_yaw_column_bit_for_bit():
    """``-eta * pinv(L_psi) @ e`` written with the interaction matrix and np.linalg.pinv."""
    rng = np.random.default_rng(4)
    cams = (CAM, Camera(1024, 768, 900.0, 1100.0, 511.5, 383.5))
    for k in range(3000):
        cam = cams[k % 2]
        b, e = rng.uniform(-1.2, 1.2), (0.0 if k % 7 == 0 else rng.uniform(-0.6, 0.6))
        gamma = 0.0 if k % 11 == 0 else rng.uniform(-1.0, 1.0)
        sense, eta = int(rng.choice([-1, 1])), rng.uniform(0.1, 2.0)
        x = math.tan(b)
        L_psi = interaction_matrix_px(cam, b, e)[:, 4]
        err = sense * gamma * np.array([cam.fx * (1.0 + x * x), 0.0])
        want = float(-eta * (np.linalg.pinv(L_psi.reshape(2, 1)) @ err)[0])
        got = yaw_rate_command(b, e, cam, gamma=gamma, sense=sense, eta=eta)
        assert repr(got) == repr(want)


@pytest.mark.parametrize("fy_scale", [1.0, 1.3])
def test_yaw_rate_off_horizon_matches_closed_form(fy_scale):
    cam = Camera(1024, 768, 1000.0, 1000.0 * fy_scale, 511.5, 383.5)
    b, e = 15 * DEG, 12 * DEG
    x, y = math.tan(b), -math.tan(e)
    fx, fy = cam.fx, cam.fy
    w = fx**2 * (1 + x * x) ** 2 / (fx**2 * (1 + x * x) ** 2 + fy**2 * x * x * y * y)
    r = yaw_rate_command(b, e, cam, gamma=0.2, sense=-1, eta=0.5)
    assert r == pytest.approx(-0.5 * 0.2 * w, rel=1e-12)
    assert 0 < w < 1


def test_yaw_turn_moves_target_away_from_centre():
    # The sign chain: a target right of centre -> turn left -> its bearing grows.
    b = 5 * DEG
    s = turn_sense(b)
    r = yaw_rate_command(b, 0.0, CAM, gamma=0.3, sense=s, eta=1.0)
    assert s == -1 and r < 0
    # Yaw by r*dt about body z (camera Y): the bearing of a fixed point changes by -r*dt.
    dt = 0.01
    p_cam = np.array([math.tan(b), 0.0, 1.0])
    p_new = rot_y(-r * dt) @ p_cam  # camera rotated by +r dt about Y: points rotate by -r dt
    assert math.atan2(p_new[0], p_new[2]) == pytest.approx(b - r * dt, abs=1e-9)
    assert math.atan2(p_new[0], p_new[2]) > b


def test_yaw_rate_rejects_bad_sense():
    with pytest.raises(ValueError, match="sense"):
        yaw_rate_command(0.0, 0.0, CAM, gamma=0.1, sense=0, eta=1.0)


# --------------------------------------------------------------------------- rules and limits
def test_turn_and_vertical_sense_rules():
    assert turn_sense(-10 * DEG) == 1  # target left -> turn right
    assert turn_sense(10 * DEG) == -1  # target right -> turn left
    assert turn_sense(0.5 * DEG, dead_ahead=1 * DEG) == 1  # dead ahead -> right
    assert turn_sense(-0.5 * DEG, dead_ahead=1 * DEG) == 1
    assert turn_sense(0.0) == 1
    assert turn_sense(12 * DEG, lambda_d=15 * DEG) == 1  # away from lambda_d, not from the centre
    assert vertical_sense(2 * DEG, threshold=0.5 * DEG) == -1
    assert vertical_sense(-2 * DEG, threshold=0.5 * DEG) == 1
    assert vertical_sense(0.1 * DEG, threshold=0.5 * DEG, climb_when_level=False) == 0


def test_limit_heading():
    assert limit_heading(0.0, 1.0, 0.1, rate_max=0.2, heading_max=1.0) == pytest.approx(0.02)
    assert limit_heading(0.0, -1.0, 0.1, rate_max=0.2, heading_max=1.0) == pytest.approx(-0.02)
    assert limit_heading(0.99, 0.2, 0.1, rate_max=0.2, heading_max=1.0) == 1.0
    assert limit_heading(0.5, 0.05, 0.1, rate_max=0.2, heading_max=1.0) == pytest.approx(0.505)


def test_waypoint_at_commanded_bearing():
    wp = waypoint_ne([10.0, 20.0], math.radians(90), math.radians(-30), 200.0)
    b = math.atan2(wp[1] - 20.0, wp[0] - 10.0)
    assert math.degrees(b) == pytest.approx(60.0)
    assert np.hypot(wp[0] - 10, wp[1] - 20) == pytest.approx(200.0)


def run_frames(av, n, dt, tracks_fn, alerts_fn, t0=0.0):
    out = []
    for k in range(n):
        t = t0 + k * dt
        out.append(av.step(t, tracks_fn(k), alerts_fn(k)))
    return out


def test_avoider_magnitude_and_rate_limits():
    cfg = AvoidConfig(phi_max_deg=60, eta_per_s=5.0, heading_rate_max_dps=10.0, heading_max_deg=40.0,
                      escape_heading_deg=0.0)
    av = Avoider(cfg, CAM)
    dt = 0.1
    cmds = run_frames(av, 200, dt, lambda k: [track(0.0)], lambda k: [warn()])  # target stays dead ahead
    h = np.array([c.heading_cmd_deg for c in cmds])
    assert np.max(np.abs(np.diff(h))) <= 10.0 * dt + 1e-9
    assert np.max(np.diff(h)) == pytest.approx(1.0)  # the rate limit binds
    assert np.max(np.abs(h)) == pytest.approx(40.0)  # the magnitude limit binds
    assert all(c.active for c in cmds) and h[-1] > 0  # dead ahead -> right


def test_avoider_turns_away_and_latches():
    av = Avoider(AvoidConfig(), CAM)
    c = run_frames(av, 10, 0.1, lambda k: [track(-8.0)], lambda k: [warn()])
    assert c[-1].heading_cmd_deg > 0 and c[-1].track_id == 1  # target left -> right
    # The target drifts to the other side: the sense stays latched (no reversal).
    c2 = run_frames(av, 10, 0.1, lambda k: [track(+3.0)], lambda k: [warn()], t0=1.0)
    assert all(b.heading_cmd_deg >= a.heading_cmd_deg for a, b in zip(c2, c2[1:]))
    av.reset()
    c3 = run_frames(av, 10, 0.1, lambda k: [track(+8.0)], lambda k: [warn()])
    assert c3[-1].heading_cmd_deg < 0


def test_avoider_vertical_escape():
    av = Avoider(AvoidConfig(climb_rate_mps=3.0), CAM)
    assert av.step(0.0, [track(0.0, 3.0)], [warn()]).climb_cmd_mps == -3.0  # above -> descend
    av.reset()
    assert av.step(0.0, [track(0.0, -3.0)], [warn()]).climb_cmd_mps == 3.0
    av2 = Avoider(AvoidConfig(climb_rate_mps=0.0), CAM)
    assert av2.step(0.0, [track(0.0, -3.0)], [warn()]).climb_cmd_mps == 0.0


def test_avoider_returns_to_course_after_hold():
    cfg = AvoidConfig(hold_s=2.0, return_rate_dps=5.0, escape_heading_deg=0.0)  # the law alone
    av = Avoider(cfg, CAM)
    dt = 0.1
    run_frames(av, 30, dt, lambda k: [track(-2.0)], lambda k: [warn()])
    h0 = av.heading_cmd
    assert h0 > 0
    cmds = run_frames(av, 200, dt, lambda k: [], lambda k: [], t0=3.0)
    t = 3.0 + dt * np.arange(200)
    h = np.array([c.heading_cmd_deg for c in cmds])
    hold = t - 3.0 < 2.0 - 1e-9
    np.testing.assert_allclose(h[hold], math.degrees(h0))  # held
    assert all(c.active and "holding" in c.reason for c, m in zip(cmds, hold) if m)
    assert cmds[int(np.argmax(~hold))].climb_cmd_mps == 0.0
    ret = np.diff(h[~hold])
    assert np.all(ret <= 0) and np.min(ret) >= -5.0 * dt - 1e-9
    assert h[-1] == 0.0 and not cmds[-1].active and math.isnan(cmds[-1].waypoint_bearing_deg)


def test_avoider_acts_on_configured_level():
    adv = [warn(level="advisory")]
    c = run_frames(Avoider(AvoidConfig(), CAM), 5, 0.1, lambda k: [track(0.0)], lambda k: adv)
    assert not any(x.active for x in c) and c[-1].heading_cmd_deg == 0.0
    c = run_frames(Avoider(AvoidConfig(act_on="advisory"), CAM), 5, 0.1, lambda k: [track(0.0)], lambda k: adv)
    assert c[-1].active and c[-1].heading_cmd_deg > 0
    # An alert without its track, or level 'none', does nothing.
    c = run_frames(Avoider(AvoidConfig(), CAM), 5, 0.1, lambda k: [track(0.0, tid=2)],
                   lambda k: [warn(1), warn(2, "none")])
    assert not any(x.active for x in c)


def test_select_threat_prefers_warning_then_ttc():
    tr = [track(-5.0, tid=1), track(3.0, tid=2), track(10.0, tid=3)]
    al = [warn(1, "advisory", 5.0), warn(2, "warning", 20.0), warn(3, "warning", 9.0)]
    assert select_threat(tr, al, act_on="advisory")[0].track_id == 3
    assert select_threat(tr, al[:2], act_on="advisory")[0].track_id == 2
    assert select_threat(tr, al[:1], act_on="warning") is None


def test_law_drives_target_to_the_edge():
    # Ideal own-ship that follows the heading command; a far target at a fixed
    # absolute bearing of 2 deg right: the turn (left) stops near the image edge.
    av = Avoider(AvoidConfig(heading_max_deg=90.0), CAM)
    dt = 1 / 15
    for k in range(600):
        lam = 2 * DEG - av.heading_cmd
        cmd = av.step(k * dt, [track(math.degrees(lam))], [warn()])
    assert cmd.heading_cmd_deg < -15
    lam_end = 2 * DEG - av.heading_cmd
    assert abs(lam_end) > 18 * DEG  # pushed out towards the 25.5 deg edge
    assert cmd.gamma < 0.15 * math.radians(30)


def test_reset_restores_initial_behaviour():
    av = Avoider(AvoidConfig(), CAM)
    first = run_frames(av, 20, 0.1, lambda k: [track(4.0)], lambda k: [warn()])
    av.reset()
    again = run_frames(av, 20, 0.1, lambda k: [track(4.0)], lambda k: [warn()])
    assert first == again


def test_config_validation():
    with pytest.raises(ConfigError, match=r"avoid.phi_max_deg: must be in \(0, 90\], got 0"):
        AvoidConfig(phi_max_deg=0)
    with pytest.raises(ConfigError, match="avoid.act_on"):
        AvoidConfig(act_on="sometimes")
    with pytest.raises(ConfigError, match="avoid.c_per_rad2"):
        AvoidConfig(c_per_rad2=-1.0)


def test_command_row():
    av = Avoider(AvoidConfig(), CAM)
    av.step(0.0, [track(0.0)], [warn()])
    cmd = av.step(0.1, [track(0.0)], [warn()])
    row = command_row(1, 0.1, cmd)
    assert list(row)[:3] == ["frame", "time_s", "heading_cmd_deg"]
    assert row["active"] == 1 and row["gamma_deg"] == pytest.approx(30.0)


def test_coasting_and_tentative_tracks_not_acted_on():
    coast = Track(1, np.array([511.5, 383.5]), 0.0, 0.0, 0.0, 0.0, np.zeros(2), "coasting")
    tent = Track(2, np.array([511.5, 383.5]), 0.0, 0.0, 0.0, 0.0, np.zeros(2), "tentative")
    al = [warn(1), warn(2)]
    assert select_threat([coast, tent], al, act_on="warning") is None
    assert select_threat([coast, tent], al, act_on="warning", coasting=True)[0].track_id == 1
    assert select_threat([coast, tent], al, act_on="warning", keep_id=1)[0].track_id == 1
    assert select_threat([coast, tent], al, act_on="warning", keep_id=2) is None  # tentative: never
    av = Avoider(AvoidConfig(escape_heading_deg=0.0), CAM)  # the law alone (the escape ramps on in holding)
    run_frames(av, 10, 0.1, lambda k: [track(-3.0, tid=7)], lambda k: [warn(7)])
    h = av.heading_cmd
    cmds = run_frames(av, 10, 0.1, lambda k: [coast], lambda k: [warn(1)], t0=1.0)
    assert av.heading_cmd == h and "holding" in cmds[-1].reason  # another coasting track: held, not integrated
    c = av.step(2.0, [track(-3.0, tid=7)], [warn(7)])
    assert c.active and "turn right" in c.reason and av.heading_cmd > h  # resumes
    h = av.heading_cmd
    coast7 = Track(7, np.array([511.5, 383.5]), -3.0 * DEG, 0.0, 0.0, 0.0, np.zeros(2), "coasting")
    cmds = run_frames(av, 5, 0.1, lambda k: [coast7], lambda k: [warn(7)], t0=2.1)
    assert all(c.active and "turn right" in c.reason for c in cmds) and av.heading_cmd > h  # its own threat coasting: still acting


def test_sense_memory_keeps_the_turn_direction():
    cfg = AvoidConfig(hold_s=0.5, return_rate_dps=30.0, sense_memory_s=10.0)
    av = Avoider(cfg, CAM)
    run_frames(av, 5, 0.1, lambda k: [track(-4.0)], lambda k: [warn()])  # left target -> right turn
    cmds = run_frames(av, 40, 0.1, lambda k: [], lambda k: [], t0=0.5)
    assert not cmds[-1].active  # back on course, idle
    c = run_frames(av, 5, 0.1, lambda k: [track(+4.0)], lambda k: [warn()], t0=5.0)  # seen again, other side
    assert c[-1].heading_cmd_deg > 0  # still right: no reversal within the memory
    run_frames(av, 40, 0.1, lambda k: [], lambda k: [], t0=5.5)
    c = run_frames(av, 5, 0.1, lambda k: [track(+4.0)], lambda k: [warn()], t0=30.0)  # a new encounter
    assert c[-1].heading_cmd_deg < 0


def _miss_after_turn(sense: int, p0_ne, v_intr_ne, *, own_speed=25.0, rate_dps=6.0, turn_deg=30.0,
                     t_end=30.0, dt=0.05) -> float:
    """Closest horizontal approach when the own-ship (north at own_speed) turns by turn_deg at t=0."""
    psi, own, intr, best = 0.0, np.zeros(2), np.asarray(p0_ne, float), math.inf
    for _ in range(int(t_end / dt)):
        psi = min(psi + math.radians(rate_dps) * dt, math.radians(turn_deg))
        own = own + own_speed * dt * np.array([math.cos(sense * psi), math.sin(sense * psi)])
        intr = intr + dt * np.asarray(v_intr_ne, float)
        best = min(best, float(np.hypot(*(intr - own))))
    return best


def test_turn_against_the_drift_widens_the_miss():
    """Intruder 3 deg left but drifting right, passing 60 m to the right in 20 s: turning away
    from its side (right) crosses its path; the drift rule turns left and widens the miss."""
    v_intr = np.array([-25.0, 5.6])  # relative velocity (-50, 5.6) with the own-ship at 25 m/s north
    p0 = np.array([1000.0, 60.0 - 20.0 * 5.6])  # CPA at (0, +60) relative, t = 20 s
    bearing = math.atan2(p0[1], p0[0])
    r0 = float(np.hypot(*p0))
    drift = (5.6 * p0[0] + 50.0 * p0[1]) / r0 ** 2  # (p x v_rel) / r^2, positive right
    assert bearing < -2 * DEG and drift > 0
    s = turn_sense(bearing, drift=drift, drift_std=drift / 5, pass_sigma=2.0)
    assert s == -1 and turn_sense(bearing) == 1  # the drift overrides the side rule
    no_turn = _miss_after_turn(s, p0, v_intr, turn_deg=0.0)
    assert no_turn == pytest.approx(60.0, abs=1.0)
    for turn in (5.0, 10.0, 20.0, 45.0):
        assert _miss_after_turn(s, p0, v_intr, turn_deg=turn) > max(no_turn, _miss_after_turn(-s, p0, v_intr, turn_deg=turn))
    assert _miss_after_turn(-s, p0, v_intr, turn_deg=10.0) < 0.5 * no_turn  # the side rule's small turn is worse
    assert turn_sense(bearing, drift=drift, drift_std=drift, pass_sigma=2.0) == 1  # too uncertain: side rule


# --------------------------------------------------------------------------- well-clear escape
def test_escape_heading_floor_is_the_rate_limited_ramp():
    # A target 70 deg right: Gamma = 30 deg exp(-15 (70 deg)^2) ~ 6e-9 rad, so the law alone
    # barely turns; the escape holds |psi_c| >= min(rate_max t, psi_e), t from the conflict's start.
    cfg = AvoidConfig(escape_heading_deg=80.0, heading_max_deg=85.0, heading_rate_max_dps=12.0, hold_s=2.0)
    av = Avoider(cfg, CAM)
    dt = 0.1
    cmds = run_frames(av, 50, dt, lambda k: [track(70.0)], lambda k: [warn()])
    h = np.array([c.heading_cmd_deg for c in cmds])
    want = -np.minimum(12.0 * dt * np.arange(50), 80.0)  # left: away from a target on the right
    np.testing.assert_allclose(h, want, atol=1e-6)
    # Holding (the target left the field of view): the ramp goes on to psi_e.
    cmds = run_frames(av, 20, dt, lambda k: [], lambda k: [], t0=5.0)
    h2 = np.array([c.heading_cmd_deg for c in cmds])
    np.testing.assert_allclose(h2, -np.minimum(12.0 * dt * np.arange(50, 70), 80.0), atol=1e-6)
    assert all("holding" in c.reason for c in cmds) and h2[-1] == -80.0
    # Returning: back to course at return_rate, the floor gone; the next conflict ramps from 0 again.
    cmds = run_frames(av, 300, dt, lambda k: [], lambda k: [], t0=6.5)
    assert cmds[-1].heading_cmd_deg == 0.0 and not cmds[-1].active


def test_escape_heading_zero_is_the_law_alone():
    law = Avoider(AvoidConfig(escape_heading_deg=0.0), CAM)
    esc = Avoider(AvoidConfig(), CAM)
    a = run_frames(law, 40, 0.1, lambda k: [track(-20.0)], lambda k: [warn()])
    b = run_frames(esc, 40, 0.1, lambda k: [track(-20.0)], lambda k: [warn()])
    ha, hb = (np.array([c.heading_cmd_deg for c in x]) for x in (a, b))
    # the law alone: eta Gamma(-20 deg) on the horizon, 0.6 x 30 deg x exp(-15 (20 deg)^2) = 2.93 deg/s
    rate = 0.6 * 30.0 * math.exp(-15.0 * (20 * DEG) ** 2)
    np.testing.assert_allclose(ha, rate * 0.1 * np.arange(40), atol=1e-9)
    np.testing.assert_allclose(hb, np.minimum(12.0 * 0.1 * np.arange(40), 90.0), atol=1e-9)  # the escape's ramp
    with pytest.raises(ConfigError, match="avoid.escape_heading_deg"):
        AvoidConfig(escape_heading_deg=100.0, heading_max_deg=90.0)
