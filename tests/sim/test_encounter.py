"""Encounter geometry: every named scenario meets its CPA parameters; turns in closed form."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.core.geometry import wrap_pi
from saa.sim import SCENARIOS, IntruderSpec, make_scenario, scenario_from_dict
from saa.sim.encounter import IntruderTrajectory, make_ownship, place_intruder, planned_heading_cmd


def fly(scn, t_end: float, dt: float = 0.02):
    """Own-ship flown open loop by the same dynamics the simulator uses; positions at each step."""
    ship = make_ownship(scn)
    ts, ps, vs = [0.0], [ship.position.copy()], [ship.velocity]
    n = int(round(t_end / dt))
    for k in range(n):
        ship.step(dt, planned_heading_cmd(scn, k * dt), 0.0)
        ts.append((k + 1) * dt)
        ps.append(ship.position.copy())
        vs.append(ship.velocity)
    return np.array(ts), np.array(ps), np.array(vs)


@pytest.mark.parametrize("name", [n for n, s in SCENARIOS.items() if s.intruders])
def test_named_scenarios_meet_cpa(name: str) -> None:
    scn = SCENARIOS[name]
    t_end = max(i.tcpa_s for i in scn.intruders) + 3.0
    ts, own, _ = fly(scn, t_end)
    for spec in scn.intruders:
        traj = place_intruder(scn, spec)
        intr = np.array([traj.state(t)[0] for t in ts])
        rel = intr - own
        dh = np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmin(np.abs(ts - spec.tcpa_s)))
        assert dh[k] == pytest.approx(abs(spec.hmd_m), abs=0.05)
        assert -rel[k, 2] == pytest.approx(spec.vmd_m, abs=1e-6)
        # tcpa is the time of the horizontal minimum
        assert ts[int(np.argmin(dh))] == pytest.approx(spec.tcpa_s, abs=0.05)
        # side of the miss: positive hmd = intruder to the own-ship's right
        psi = planned_heading_cmd(scn, spec.tcpa_s)
        right = rel[k, 0] * -math.sin(psi) + rel[k, 1] * math.cos(psi)
        if abs(spec.hmd_m) > 1:
            assert math.copysign(1, right) == math.copysign(1, spec.hmd_m)
        # approach angle: intruder heading minus own heading at CPA
        _, v_i, _ = traj.state(spec.tcpa_s)
        rel_heading = math.atan2(v_i[1], v_i[0]) - psi
        assert float(wrap_pi(rel_heading - math.radians(spec.approach_deg))) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("name", ["head-on", "converging-45", "converging-90", "overtaking"])
def test_collision_courses_hold_a_constant_bearing_in_view(name: str) -> None:
    scn = SCENARIOS[name]
    ts, own, _ = fly(scn, scn.duration_s)
    traj = place_intruder(scn, scn.intruders[0])
    rel = np.array([traj.state(t)[0] for t in ts]) - own
    az = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    assert np.ptp(az) < 0.01
    assert abs(az[0]) < scn.camera().hfov_deg / 2 - 2  # inside the 51 deg field of view


def test_crossing_sweeps_across_the_image_and_misses() -> None:
    scn = SCENARIOS["crossing"]
    ts, own, _ = fly(scn, scn.duration_s)
    traj = place_intruder(scn, scn.intruders[0])
    rel = np.array([traj.state(t)[0] for t in ts]) - own
    az = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    half = scn.camera().hfov_deg / 2
    inside = np.abs(az) < half
    assert inside.mean() > 0.5
    assert np.ptp(az[inside]) > 0.9 * 2 * half  # edge to edge
    assert np.linalg.norm(rel, axis=1).min() > 350


def test_turn_closed_form_matches_small_step_integration() -> None:
    spec = IntruderSpec(tcpa_s=10.0, speed_mps=30.0, turn_rate_dps=3.0, climb_mps=2.0)
    traj = IntruderTrajectory(spec, np.array([100.0, -50.0, -300.0]), 0.7)
    p, v, _ = traj.state(0.0)
    h = 1e-3
    for _ in range(int(10.0 / h)):  # slow obvious Euler-midpoint integration of the turn
        t = _ * h
        psi = 0.7 + math.radians(3.0) * (t + h / 2 - 10.0)
        vh = math.sqrt(30.0**2 - 2.0**2)
        p = p + h * np.array([vh * math.cos(psi), vh * math.sin(psi), -2.0])
    assert np.allclose(p, traj.p_cpa, atol=1e-4)
    bank = traj.state(3.0)[2][0]
    assert math.tan(bank) == pytest.approx(math.radians(3.0) * 30.0 / 9.80665)


def test_make_scenario_overrides_and_errors() -> None:
    s = make_scenario("two-intruders", wingspan_m=3.0, clouds=0.5, snr=None)
    assert [i.wingspan_m for i in s.intruders] == [3.0, 3.0]
    assert s.clouds == 0.5 and s.name == "two-intruders"
    assert SCENARIOS["two-intruders"].intruders[0].wingspan_m == 10.0  # library untouched
    with pytest.raises(ConfigError, match="unknown name"):
        make_scenario("nope")
    with pytest.raises(ConfigError, match="scenario.bogus"):
        make_scenario("head-on", bogus=1)
    with pytest.raises(ConfigError, match=r"scenario.clouds: must be in \[0, 1\], got 2"):
        make_scenario("head-on", clouds=2)
    with pytest.raises(ConfigError, match="intruder.wingspan_m"):
        make_scenario("head-on", wingspan_m=-1.0)
    with pytest.raises(ConfigError, match="lens"):
        make_scenario("head-on", lens="fisheye")
    with pytest.raises(ConfigError, match="no CPA"):
        place_intruder(SCENARIOS["head-on"], IntruderSpec(approach_deg=0.0, speed_mps=25.0))


def test_defaults_and_round_trip() -> None:
    s = SCENARIOS["head-on"]
    cam = s.camera()
    assert (cam.width, cam.height, s.fps) == (1024, 768, 15.0)
    assert cam.hfov_deg == pytest.approx(51.0)
    closing = s.own_speed_mps + s.intruders[0].speed_mps
    assert closing == pytest.approx(50.0)
    assert s.duration_s <= s.intruders[0].tcpa_s  # ends near, not after, CPA
    assert make_scenario("head-on", lens="narrow17").camera().hfov_deg == pytest.approx(17.0)
    s2 = make_scenario("turning-intruder", snr=4.0, imu_offset_s=0.05)
    assert scenario_from_dict(s2.to_dict()) == s2
    assert SCENARIOS["no-intruder"].intruders == ()
    assert dataclasses.is_dataclass(s) and s.n_frames == 450
