"""Frame and encounter metrics on hand-built detectors with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.eval.metrics import (
    AOTConfig, DeclarationConfig, aot_encounters, declaration_index, declarations, frame_metrics, hfar,
)
from saa.eval.match import match_flight
from saa.eval.stats import bootstrap, poisson_rate, wilson
from saa.io.flight import Truth

from _eval_helpers import concat, straight_truth

FPS = 10.0


def _eval(t, frame, xy, n=None):
    return frame_metrics(frame, xy, t, n_frames=n or int(t.frame.max()) + 1, fps=FPS)


def test_perfect_detector():
    t = straight_truth(50)
    m = _eval(t, t.frame, np.column_stack([t.x + 1.0, t.y - 1.0]))
    assert (m.pd, m.n_false_alarms, m.fa_per_hour, m.n_duplicates) == (1.0, 0, 0.0, 0)
    d = declarations(match_flight(t.frame, np.column_stack([t.x, t.y]), t).truth_point >= 0, t)
    assert d[0]["declared"] and d[0]["frame"] == 0
    assert d[0]["range_m"] == pytest.approx(1000.0)
    assert d[0]["tcpa_s"] == pytest.approx(4.9)  # closest approach is the last frame, t = 4.9 s


def test_always_firing_detector():
    # fires on the target and at three fixed spots far from it, every frame
    t = straight_truth(40)
    spots = np.array([[200.0, 200.0], [0.0, 150.0], [300.0, 10.0]])
    f = np.repeat(t.frame, 4)
    xy = np.vstack([np.vstack([[t.x[i], t.y[i]], spots]) for i in range(40)])
    m = _eval(t, f, xy)
    assert m.pd == 1.0
    assert m.n_false_alarms == 120
    assert m.fa_per_frame == pytest.approx(3.0)
    assert m.fa_per_hour == pytest.approx(3.0 * FPS * 3600)  # 3 per frame at 10 Hz
    assert m.fa_frame_rate == 1.0


def test_detector_that_only_fires_elsewhere():
    t = straight_truth(20)
    m = _eval(t, t.frame, np.column_stack([t.x + 50, t.y]))
    assert m.pd == 0.0 and m.n_false_alarms == 20
    lo, hi = m.pd_ci
    assert lo == 0.0 and 0 < hi < 0.2


def test_delayed_detector():
    t = straight_truth(60)
    d0 = 25
    sel = t.frame >= d0
    m = _eval(t, t.frame[sel], np.column_stack([t.x[sel], t.y[sel]]))
    assert m.pd == pytest.approx(35 / 60)
    hit = match_flight(t.frame[sel], np.column_stack([t.x[sel], t.y[sel]]), t).truth_point >= 0
    d = declarations(hit, t)[0]
    assert d["frame"] == d0
    assert d["range_m"] == pytest.approx(t.range_m[d0])
    assert d["tcpa_s"] == pytest.approx((59 - d0) / FPS)
    assert d["warning_ok"] is False  # 3.4 s < 12.5 s


def test_target_free_flight_counts_exposure():
    t = Truth.empty()
    m = frame_metrics(np.array([3, 3, 7]), np.array([[1.0, 1.0], [5.0, 5.0], [9.0, 9.0]]), t,
                      n_frames=36000, fps=10.0)  # one hour
    assert math.isnan(m.pd) and m.n_truth == 0
    assert m.n_false_alarms == 3 and m.fa_per_hour == pytest.approx(3.0)
    assert m.n_fa_frames == 2
    lo, hi = m.fa_per_hour_ci
    assert lo < 3.0 < hi


def test_max_range_limits_opportunities_not_matching():
    t = straight_truth(10, r0=1000, r1=100)  # ranges 1000, 900, ..., 100
    m = frame_metrics(t.frame[:2], np.column_stack([t.x[:2], t.y[:2]]), t, n_frames=10, fps=FPS,
                      max_range_m=500.0)
    assert m.n_truth == 5 and m.n_hits == 0 and m.n_false_alarms == 0


def test_declaration_rule():
    h = np.array([1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1], bool)  # one early miss
    assert declaration_index(h, hold_fraction=1.0) == 2
    assert declaration_index(h, hold_fraction=0.9) == 0  # 10 of 11 >= 0.9
    assert declaration_index(np.array([1, 0, 0, 0, 1], bool), hold_fraction=0.9) == 4
    with pytest.raises(ConfigError, match="hold_fraction"):
        DeclarationConfig(hold_fraction=0.0)


def test_declaration_uses_tcpa_column_and_pilot_margin():
    t = straight_truth(30, extra={"tcpa_s": 20.0 - np.arange(30) / FPS})
    hit = np.zeros(30, bool)
    hit[5:] = True
    d = declarations(hit, t)[0]
    assert d["tcpa_s"] == pytest.approx(19.5) and d["warning_ok"] is True
    d = declarations(hit, t, cfg=DeclarationConfig(pilot_response_s=19.6))[0]
    assert d["warning_ok"] is False


def test_two_targets_declared_separately():
    t = concat(straight_truth(20, target_id=1), straight_truth(20, target_id=2, y0=100.0))
    hit = np.concatenate([np.ones(20, bool), np.zeros(20, bool)])
    d = {r["target_id"]: r for r in declarations(hit, t)}
    assert d[1]["declared"] and not d[2]["declared"]


# --------------------------------------------------------------------------- AOT EDR / HFAR
def _aot_truth(n=100, r0=800.0, r1=200.0):
    return straight_truth(n, r0=r0, r1=r1)  # 10 s at 10 Hz, ranges 800 -> 200 m


def test_edr_detected_early():
    t = _aot_truth()
    res = aot_encounters(np.ones(len(t), bool), t, fps=FPS)
    (e,) = res.encounters
    # frames with range <= 700 m start where linspace(800, 200, 100) drops to 700
    first = int(np.flatnonzero(t.range_m <= 700)[0])
    assert e["first_frame"] == first and e["valid"]
    assert e["det_latency_frames"] == 29  # first full 30-frame window
    assert e["detected"] and res.edr == 1.0


def test_edr_late_detection_is_a_miss():
    t = _aot_truth()
    hit = t.range_m < 290.0  # only seen inside 300 m, long after the first 3 s
    res = aot_encounters(hit, t, fps=FPS)
    assert res.n_valid == 1 and res.n_detected == 0 and res.edr == 0.0
    e = res.encounters[0]
    assert e["det_range_m"] < 300.0  # it was declared, but too late


def test_edr_half_window_rule():
    t = _aot_truth()
    hit = np.zeros(len(t), bool)
    hit[::2] = True  # 50 % of frames: exactly the 0.5 threshold
    assert aot_encounters(hit, t, fps=FPS).edr == 1.0
    hit = np.zeros(len(t), bool)
    hit[::3] = True  # 33 %: never declared
    res = aot_encounters(hit, t, fps=FPS)
    assert res.edr == 0.0 and res.encounters[0]["det_latency_frames"] == -1


def test_encounter_validity_and_gaps():
    far = straight_truth(100, r0=2000.0, r1=400.0)  # never within 330 m: invalid
    res = aot_encounters(np.ones(100, bool), far, fps=FPS)
    assert res.n_valid == 0 and math.isnan(res.edr)
    short = straight_truth(20, r0=600.0, r1=200.0)  # 2 s: too short
    assert aot_encounters(np.ones(20, bool), short, fps=FPS).n_valid == 0
    # a 5-frame gap splits an encounter in two
    t = _aot_truth()
    keep = np.ones(len(t), bool)
    keep[60:65] = False
    t2 = t.select(keep)
    res = aot_encounters(np.ones(len(t2), bool), t2, fps=FPS)
    assert len(res.encounters) == 2
    keep[60:65] = False
    keep[62:65] = True  # frames 3 apart (2 missing) do not
    t3 = t.select(keep)
    assert len(aot_encounters(np.ones(len(t3), bool), t3, fps=FPS).encounters) == 1


def test_aot_scaled_and_validation():
    c = AOTConfig().scaled(5.0)
    assert (c.max_range_m, c.min_range_upper_m, c.detect_range_m) == (3500.0, 1650.0, 1500.0)
    with pytest.raises(ConfigError, match="aot.min_fl_dr"):
        AOTConfig(min_fl_dr=0.0)


def test_hfar_counts_unique_false_tracks():
    t = straight_truth(36)  # 3.6 s
    f = np.concatenate([t.frame, t.frame, t.frame[:3], t.frame[:5]])
    xy = np.vstack([
        np.column_stack([t.x, t.y]),                       # track 1: on target throughout
        np.column_stack([t.x, t.y + np.r_[30.0, np.zeros(35)]]),  # track 2: one false row
        np.full((3, 2), 200.0),                            # track 3: false, 3 rows
        np.column_stack([t.x[:5], t.y[:5] + 2.0]),         # track 4: a duplicate, not false
    ])
    tid = np.repeat([1, 2, 3, 4], [36, 36, 3, 5])
    n, per_h = hfar(f, xy, tid, t, hours=36 / FPS / 3600)
    assert n == 2
    assert per_h == pytest.approx(2 / (3.6 / 3600))


# --------------------------------------------------------------------------- intervals
def test_wilson_known_values():
    lo, hi = wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_poisson_interval_covers(rng):
    r, lo, hi = poisson_rate(0, 2.0)
    assert r == 0.0 and lo == 0.0 and hi == pytest.approx(3.689 / 2, abs=1e-3)
    # coverage of the exact interval is at least nominal
    lam = 4.0
    ks = rng.poisson(lam, 600)
    cover = np.mean([(lambda iv: iv[1] <= lam <= iv[2])(poisson_rate(k, 1.0)) for k in ks])
    assert cover >= 0.94


def test_bootstrap_seeded_and_brackets_mean(rng):
    v = rng.normal(10.0, 1.0, 200)
    est, lo, hi = bootstrap(v)
    assert lo < est < hi and lo < 10.0 < hi
    assert bootstrap(v) == (est, lo, hi)
    assert bootstrap([3.0, 3.0, 3.0]) == (3.0, 3.0, 3.0)
