"""Tests of the closed-loop encounter harness (saa.sim.closedloop) and ``saa closedloop``."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from saa.avoid.avoider import AvoidConfig
from saa.cli import main
from saa.sim.closedloop import (
    ENCOUNTER_SETS,
    NMAC_H_M,
    NMAC_V_M,
    EncounterSpec,
    collision_bearing,
    fly,
    fly_pipeline,
    intruder_speed,
    run_batch,
    sample_encounters,
    separation,
    summarise,
    truth_perceiver,
    wilson,
)


# --------------------------------------------------------------------------- geometry and metrics
def test_separation_closed_form():
    # Own-ship north at 25 m/s; intruder south at 25 m/s, 60 m east and 20 m above: CPA at t = 20 s.
    t = np.arange(0.0, 30.0, 1 / 15)
    own = np.stack([25 * t, 0 * t, -300 + 0 * t], axis=1)
    intr = np.stack([1000 - 25 * t, 60 + 0 * t, -320 + 0 * t], axis=1)
    s = separation(t, own, intr)
    assert s.miss_h_m == pytest.approx(60.0, abs=1e-6)
    assert s.miss_v_m == pytest.approx(20.0, abs=1e-6)
    assert s.t_cpa_s == pytest.approx(20.0, abs=1e-6)
    assert s.nmac and s.lowc
    far = separation(t, own, intr + [0.0, NMAC_H_M + 1.0, 0.0])
    assert not far.nmac and far.lowc
    high = separation(t, own, intr + [0.0, 0.0, -(NMAC_V_M + 1.0)])  # 20 + 31.5 m above
    assert not high.nmac


def test_intruder_speed_and_collision_bearing():
    for own, closing, a_deg in ((25.0, 50.0, 0.0), (25.0, 50.0, 40.0), (50.0, 100.0, 12.0)):
        a = math.radians(a_deg)
        vi = intruder_speed(own, closing, a)
        rel = np.array([-vi * math.cos(a) - own, -vi * math.sin(a)])
        assert np.hypot(*rel) == pytest.approx(closing)
        # On a collision course the intruder lies along -v_rel.
        assert collision_bearing(own, vi, a) == pytest.approx(math.atan2(-rel[1], -rel[0]))
    with pytest.raises(ValueError):
        intruder_speed(25.0, 10.0, math.radians(90.0))


def test_wilson_interval():
    lo, hi = wilson(0, 20)
    assert lo == 0.0 and 0.1 < hi < 0.2
    lo, hi = wilson(10, 20)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)
    assert all(math.isnan(v) for v in wilson(0, 0))


# --------------------------------------------------------------------------- sampling
def test_sampling_is_seeded_and_prefix_stable():
    a = sample_encounters("headon-converging-51", 5, 7)
    b = sample_encounters("headon-converging-51", 3, 7)
    c = sample_encounters("headon-converging-51", 3, 8)
    assert [s.describe() for s in a[:3]] == [s.describe() for s in b]
    assert [s.describe() for s in b] != [s.describe() for s in c]
    with pytest.raises(KeyError):
        sample_encounters("nope", 1, 0)


@pytest.mark.parametrize("name", list(ENCOUNTER_SETS))
def test_open_loop_meets_the_sampled_cpa(name):
    es = ENCOUNTER_SETS[name]
    for sp in sample_encounters(name, 4, 3):
        it = sp.scenario.intruders[0]
        run = fly(sp, None)
        assert run.sep.miss_h_m == pytest.approx(abs(it.hmd_m), abs=1.0)
        assert run.sep.miss_v_m == pytest.approx(abs(it.vmd_m), abs=0.5)
        assert run.sep.t_cpa_s == pytest.approx(it.tcpa_s, abs=0.2)
        assert es.closing_mps[0] - 1e-9 <= sp.closing_mps
        if es.in_view_frac is not None:  # collision bearing inside the lens
            a = math.radians(it.approach_deg - 180.0)
            b = collision_bearing(sp.scenario.own_speed_mps, it.speed_mps, a)
            assert abs(b) <= es.in_view_frac * math.radians(sp.scenario.field_of_view_deg) / 2 + 1e-9
        if name.startswith("headon"):
            assert run.sep.nmac  # the unmitigated baseline is a near mid-air collision
        else:
            assert not run.sep.nmac and not run.sep.lowc
        assert not run.active.any() and np.all(run.heading_cmd_deg == 0)


# --------------------------------------------------------------------------- the loop
def _short(sp: EncounterSpec, **kw) -> EncounterSpec:
    return dataclasses.replace(sp, scenario=dataclasses.replace(sp.scenario, **kw))


def test_truth_loop_avoids_and_respects_dynamics():
    sp = sample_encounters("headon-converging-51", 1, 11)[0]
    without = fly(sp, None)
    with_ = fly(sp, truth_perceiver(sp))
    assert without.sep.nmac and not with_.sep.nmac
    assert math.isfinite(with_.t_first_cmd_s) and with_.tcpa_at_first_cmd_s > 5.0
    # Before the first command both runs fly the same path.
    k0 = int(np.argmax(with_.active))
    np.testing.assert_allclose(with_.own[: k0 + 1], without.own[: k0 + 1], atol=1e-9)
    # The own-ship's track turn rate stays within the bank limit g tan(30 deg) / V.
    v = np.diff(with_.own[:, :2], axis=0)
    psi = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    rate = np.abs(np.diff(psi)) * sp.scenario.fps
    lim = 9.80665 * math.tan(math.radians(30.0)) / sp.scenario.own_speed_mps
    assert rate.max() <= lim * 1.05
    # It turned away (the command moved) and the intruder was not approached closer.
    assert np.abs(with_.heading_cmd_deg).max() > 5.0
    assert with_.sep.min_range_m > without.sep.min_range_m


def test_truth_loop_returns_to_course():
    sp = sample_encounters("headon-converging-51", 1, 11)[0]
    sp = _short(sp, duration_s=sp.t_cpa_s + 30.0)
    run = fly(sp, truth_perceiver(sp, AvoidConfig(hold_s=2.0, hold_past_ttc_s=1.0, return_rate_dps=6.0)))
    assert run.active.any() and not run.active[-1]
    assert run.heading_cmd_deg[-1] == 0.0
    v = run.own[-1, :2] - run.own[-2, :2]
    assert abs(math.degrees(math.atan2(v[1], v[0]))) < 2.0  # flying north again


def test_batch_parallel_matches_serial_and_summary():
    specs = sample_encounters("headon-converging-17", 2, 5)
    serial = run_batch(specs, perception="truth", workers=1)
    par = run_batch(specs, perception="truth", workers=2)
    for (a0, a1), (b0, b1) in zip(serial, par):
        np.testing.assert_array_equal(a1.own, b1.own)
        assert a0.sep == b0.sep and a1.sep == b1.sep
    s = summarise(serial)
    assert s["encounters"] == 2
    assert s["nmac_without"] == 1.0
    assert s["risk_ratio"] == pytest.approx(s["nmac_with"] / s["nmac_without"])
    assert s["nmac_with_count"] == sum(p[1].sep.nmac for p in serial)
    assert len(s["miss_h_m"]["with"]["values"]) == 2 and len(s["details"]) == 2


def test_pipeline_loop_smoke():
    # The whole pipeline in the loop on a small, short encounter: mechanics only.
    sp = sample_encounters("headon-converging-51", 1, 2)[0]
    sp = _short(sp, width=256, height=192, duration_s=2.0)
    run = fly_pipeline(sp)
    n = sp.scenario.n_frames
    assert run.frames == n and run.own.shape == (n, 3) and run.intr.shape == (n, 3)
    without = fly(sp, None)
    np.testing.assert_allclose(run.intr, without.intr, atol=1e-6)  # the intruder ignores us
    if not run.active.any():  # no command: the own-ship held its course
        np.testing.assert_allclose(run.own, without.own, atol=1e-6)


# --------------------------------------------------------------------------- command line
def test_cli_closedloop_truth(tmp_path, capsys):
    out = tmp_path / "cl"
    rc = main(["closedloop", "--perception", "truth", "--set", "headon-converging-51", "--n", "2",
               "--workers", "1", "--out", str(out)])
    assert rc == 0
    d = json.loads((out / "closedloop.json").read_text())
    for k in ("encounters", "nmac_with", "nmac_without", "risk_ratio", "lowc_with", "lowc_without"):
        assert k in d
    assert d["encounters"] == 2 and "headon-converging-51" in d["sets"]
    assert (out / "miss_distance.png").stat().st_size > 0 and (out / "trajectories.png").stat().st_size > 0
    assert "risk ratio" in capsys.readouterr().out


def test_cli_closedloop_bad_input(tmp_path, capsys):
    assert main(["closedloop", "--set", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown encounter set" in capsys.readouterr().err
    assert main(["closedloop", "--n", "0", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_table_says_dash_when_no_command_was_given():
    import math

    from saa.sim.closedloop import format_table

    r = {"risk_ratio": math.nan, "tcpa_at_first_cmd_s": {}, "miss_h_m": {"with": {"median": 1261.0}},
         "encounters": 10, "nmac_without": 0.0, "nmac_with": 0.0, "lowc_without": 0.0,
         "lowc_with": 0.0, "commanded_fraction": 0.0}
    lines = format_table({"crossing": r, "headon": dict(r, risk_ratio=0.0,
                                                         tcpa_at_first_cmd_s={"median": 22.83})}).splitlines()
    assert "nan" not in lines[2] and " - " in lines[2] and "n/a" in lines[2]
    assert "22.8s" in lines[3] and "0.000" in lines[3]
