"""saa.eval.tracking: hand-worked continuity, accuracy, OSPA and warning figures; saa scenarios."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from saa.cli import main
from saa.eval.tracking import TrackFrame, TruthPoint, evaluate_tracking
from saa.core.types import Alert, Track


def trk(tid: int, b_mrad: float, e_mrad: float = 0.0, status: str = "confirmed") -> Track:
    return Track(tid, np.zeros(2), 1e-3 * b_mrad, 1e-3 * e_mrad, 0.0, 0.0, np.zeros(2), status)


def truth(gid: int, b_mrad: float, tcpa: float = 20.0, visible: bool = True) -> TruthPoint:
    return TruthPoint(gid, 1e-3 * b_mrad, 0.0, tcpa, visible)


def test_perfect_tracks_and_angle_rms():
    frames = [TrackFrame(k / 10, [trk(1, 3.0 + (1 if k % 2 else -1), 0.0)], [], [truth(1, 3.0)]) for k in range(10)]
    m = evaluate_tracking(frames)
    assert m.bearing_rms_mrad == pytest.approx(1.0)
    assert m.elevation_rms_mrad == pytest.approx(0.0)
    assert m.coverage == 1.0 and m.id_switches == 0 and m.fragments == 0 and m.false_tracks == 0
    assert m.duration_s == pytest.approx(1.0)
    assert m.ospa_mrad == pytest.approx(1.0)  # p = 1: mean distance of the one pair


def test_id_switch_fragment_and_false_track():
    frames = []
    for k in range(12):
        tracks = []
        if k < 4:
            tracks.append(trk(1, 0.0))
        elif k >= 6:  # gap of two frames, then a new id: one switch, one fragment
            tracks.append(trk(2, 0.5))
        tracks.append(trk(7, 50.0))  # never near the truth: false
        frames.append(TrackFrame(k * 0.5, tracks, [], [truth(1, 0.0)]))
    m = evaluate_tracking(frames)
    assert m.id_switches == 1 and m.fragments == 1
    assert m.false_tracks == 1 and m.confirmed_tracks == 3
    assert m.false_tracks_per_h == pytest.approx(1 / (6.0 / 3600))
    assert m.coverage == pytest.approx(10 / 12)


def test_ospa_and_gospa_by_hand():
    fr = [TrackFrame(0.0, [trk(1, 3.0), trk(2, 80.0)], [], [truth(1, 0.0)])]
    m = evaluate_tracking(fr, c_mrad=10.0, p=1.0)
    assert m.ospa_mrad == pytest.approx((3.0 + 10.0) / 2)  # one pair + one cardinality error at c
    assert m.gospa_mrad == pytest.approx(3.0 + 10.0 / 2)  # alpha = 2: c^p / 2 per unassigned


def test_first_warning_and_tcpa():
    frames = []
    for k in range(20):
        level = "warning" if k >= 5 else "advisory"
        frames.append(TrackFrame(k * 1.0, [trk(1, 0.0), trk(9, 40.0)],
                                 [Alert(1, level, "x"), Alert(9, "warning" if k == 3 else "none", "y")],
                                 [truth(1, 0.0, tcpa=30.0 - k)]))
    m = evaluate_tracking(frames, set_metrics=False)
    assert m.first_warning_s == {1: 5.0} and m.tcpa_at_warning_s == {1: 25.0}
    assert m.false_warnings == 1
    assert math.isnan(m.ospa_mrad)


def test_invisible_truth_is_not_missed():
    frames = [TrackFrame(0.0, [], [], [truth(1, 0.0, visible=False)])]
    m = evaluate_tracking(frames)
    assert m.truth_frames == 0 and math.isnan(m.coverage) and m.ospa_mrad == 0.0


def test_cli_scenarios_truth_mode(tmp_path, capsys):
    out = tmp_path / "sc"
    rc = main(["scenarios", "--mode", "truth", "--scenario", "head-on", "--duration", "1.5",
               "--out", str(out), "--quiet"])
    assert rc == 0
    assert {p.name for p in out.iterdir()} == {"head-on", "scenarios.txt", "scenarios.json"}
    data = json.loads((out / "scenarios.json").read_text())
    assert data["results"][0]["scenario"] == "head-on" and data["results"][0]["threats"] == [1]
    head = (out / "head-on" / "tracks.csv").read_text().splitlines()[0]
    assert head.startswith("frame,time_s,track_id,x,y,bearing_deg")
    assert "head-on" in capsys.readouterr().out


def test_cli_scenarios_bad_input(tmp_path, capsys):
    assert main(["scenarios", "--scenario", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown nope" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_scenarios_truth_mode_meet_the_pilot_time():
    """Scenario figures (``saa scenarios --mode truth``, seed 0) within stated tolerances:
    head-on warned with >= 12.5 s to CPA (measured 22-28 s), angles < 1 mrad RMS (0.6),
    no ID switch; the crossing intruder is never warned."""
    from saa.eval.tracking import run_scenario

    head = run_scenario("head-on", mode="truth", duration_s=16.0)
    assert head["warned_in_time"] == [True] and head["tcpa_at_first_warning_s"][0] >= 12.5
    m = head["metrics"]
    assert m["angle_rms_mrad"] < 1.0 and m["id_switches"] == 0 and m["coverage"] > 0.9
    cross = run_scenario("crossing", mode="truth", duration_s=20.0)
    assert cross["non_threat_warned"] == [] and cross["metrics"]["first_warning_s"] == {}
