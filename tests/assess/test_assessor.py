"""Assessor: constant bearing, looming, time to collision, hysteresis, contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.assess.assessor import AssessConfig, Assessor, log_slope, los_rate, time_to_collision
from saa.core.camera import Camera
from saa.core.errors import ConfigError
from saa.core.frame import Attitude
from saa.core.geometry import R_BODY_FROM_CAM, ned_from_body
from saa.track import Tracker, TrackerConfig
from saa.core.types import Detections, Track

CAM = Camera.from_hfov(51.0, 1024, 768)
FPS = 15.0


def track(rate_mradps: float, *, tid: int = 1, std_mradps: float = 0.3, status: str = "confirmed",
          score: float = 1.0) -> Track:
    return Track(tid, np.zeros(2), 0.0, 0.0, 1e-3 * rate_mradps, 0.0,
                 np.full(2, 1e-3 * std_mradps), status, score=score)


def levels(assessor: Assessor, rates, **kw) -> list[str]:
    return [assessor.step(k / FPS, [track(r, **kw)])[0].level for k, r in enumerate(rates)]


def test_los_rate_by_hand():
    tr = Track(1, np.zeros(2), 0.0, math.radians(60.0), 0.004, 0.003, np.array([2e-3, 1e-4]), "confirmed")
    w, s = los_rate(tr)
    assert w == pytest.approx(math.hypot(0.002, 0.003))
    assert s == pytest.approx(1e-3)


def test_hysteresis_no_flicker_and_persistence_counts():
    a = Assessor(AssessConfig(looming="off", up_frames=5, down_frames=10, warn_persist_s=0.0))
    flicker = levels(a, [0.5, 40.0] * 10)
    assert set(flicker) == {"none"}
    a.reset()
    seq = levels(a, [0.5] * 8 + [40.0] * 3 + [0.5] * 3 + [40.0] * 12)
    assert seq[:4] == ["none"] * 4 and seq[4] == "warning"  # raised on the 5th frame
    assert set(seq[4:14]) == {"warning"}  # 3 odd frames do not lower it
    first_none = seq.index("none", 5)
    assert first_none == 14 + 9  # the 10th consecutive crossing frame lowers it


def test_warning_needs_persistence():
    a = Assessor(AssessConfig(looming="off", up_frames=3, warn_persist_s=1.0))
    seq = levels(a, [0.5] * 30)
    assert seq[:2] == ["none"] * 2 and seq[2] == "advisory"  # advisory after 3 frames
    assert seq.index("warning") == 15  # 1 s of uninterrupted candidates at 15 fps
    b = Assessor(AssessConfig(looming="off", up_frames=3, warn_persist_s=1.0))
    broken = levels(b, ([0.5] * 10 + [40.0]) * 3)  # a crossing-like frame every 11 breaks the streak
    assert "warning" not in broken


def test_raise_goes_to_the_lowest_level_of_the_streak():
    a = Assessor(AssessConfig(looming="off", up_frames=4, warn_persist_s=0.0))
    seq = levels(a, [10.0, 0.5, 0.5, 0.5])  # advisory, then warnings
    assert seq[-1] == "advisory"


def test_uncertain_rate_cannot_warn():
    a = Assessor(AssessConfig(looming="off", up_frames=1))
    assert levels(a, [0.5], std_mradps=5.0) == ["advisory"]  # rate not yet known
    assert "not yet known" in a.step(1.0, [track(0.5, std_mradps=5.0)])[0].reason


def test_receding_on_constant_bearing_is_not_a_warning():
    a = Assessor(AssessConfig(up_frames=1, looming="veto"))
    out = [a.step(k / FPS, [track(0.3, score=10.0 * math.exp(-0.5 * k / FPS))])[0] for k in range(60)]
    assert out[-1].level == "advisory" and "receding" in out[-1].reason
    assert out[-1].looming == pytest.approx(-0.5, rel=1e-6)


def test_looming_modes():
    a = Assessor(AssessConfig(up_frames=1, looming="require", warn_persist_s=0.0))
    assert levels(a, [0.3] * 20)[-1] == "advisory"  # a stationary feature: constant bearing, no growth
    b = Assessor(AssessConfig(up_frames=1, looming="require", warn_persist_s=0.0))
    out = [b.step(k / FPS, [track(0.3, score=math.exp(0.3 * k / FPS))])[0] for k in range(60)]
    assert out[-1].level == "warning" and "looming" in out[-1].reason
    c = Assessor(AssessConfig(looming="off", up_frames=1, warn_persist_s=0.0))  # looming off: the cue is reported only
    assert levels(c, [0.3] * 20)[-1] == "warning"
    d = Assessor(AssessConfig(looming="off", up_frames=1, warn_persist_s=0.0))
    out = [d.step(k / FPS, [track(0.3, score=10.0 * math.exp(-0.5 * k / FPS))])[0] for k in range(60)]
    assert out[-1].level == "warning" and out[-1].looming == pytest.approx(-0.5, rel=1e-6)


def test_time_to_collision_from_expansion():
    v, span = 60.0, 11.0
    a = Assessor(AssessConfig(looming="off", looming_window_s=1.0, looming_min_span_s=0.5))
    for k in range(40):
        t = k / FPS
        r = 1200.0 - v * t
        al = a.step(t, [track(0.2)], sizes={1: CAM.fx * span / r})[0]
    assert al.ttc_s == pytest.approx(r / v, rel=0.05)  # window centre is 0.5 s back
    assert math.isnan(time_to_collision([0, 1, 2], [5.0, 4.0, 3.0]))
    assert all(math.isnan(v) for v in log_slope([0.0, 1.0], [1.0, 2.0]))


def test_contract_reset_empty_tentative_and_forgetting():
    a = Assessor(AssessConfig(looming="off", up_frames=2, warn_persist_s=0.0))
    assert a.step(0.0, []) == []
    assert a.step(0.1, [track(0.3, status="tentative")]) == []
    first = levels(a, [0.3] * 5)
    a.reset()
    assert levels(a, [0.3] * 5) == first == ["none"] + ["warning"] * 4
    a.step(10.0, [])  # the track is gone: its level is forgotten
    assert a.step(10.1, [track(0.3)])[0].level == "none"
    al = a.step(10.2, [track(0.3), track(50.0, tid=2)])
    assert [x.track_id for x in al] == [1, 2] and all(x.reason for x in al)
    with pytest.raises(ConfigError, match="assess.advisory_rate_mradps"):
        AssessConfig(looming="off", warn_rate_mradps=5.0, advisory_rate_mradps=2.0)


# ----------------------------------------------------------------------------- geometry
def _encounter(p_rel0, v_rel, n_frames, seed, wobble=0.02, looming="require", **cfg):
    """Own-ship heading north with a yaw/pitch wobble; intruder relative position p_rel0 + v_rel t (NED)."""
    rng = np.random.default_rng(seed)
    trk = Tracker(TrackerConfig(), CAM)
    asr = Assessor(AssessConfig(looming=looming, **cfg))
    out = []
    for k in range(n_frames):
        t = k / FPS
        att = Attitude(0.5 * wobble * math.sin(3.0 * t), wobble * math.sin(2.1 * t + 1), wobble * math.sin(2 * math.pi * t))
        r = ned_from_body(att.roll, att.pitch, att.yaw) @ R_BODY_FROM_CAM
        p = np.asarray(p_rel0, float) + np.asarray(v_rel, float) * t
        x, y, vis = CAM.project((r.T @ p)[None])
        score = (1000.0 / np.linalg.norm(p)) ** 2 * math.exp(rng.normal(0, 0.2))  # contrast ~ 1/r^2
        d = Detections(np.array([[x[0], y[0]]]) + rng.normal(0, 0.7, (1, 2)), [score]) if vis[0] else Detections.empty()
        tracks = trk.step(t, d, att)
        out.append((t, asr.step(t, tracks)))
    return out


def _first(out, level):
    for t, alerts in out:
        if any(a.level == level for a in alerts):
            return t
    return None


@pytest.mark.parametrize("bearing_deg", [0.0, 20.0])
def test_collision_course_warns_early(bearing_deg):
    b = math.radians(bearing_deg)
    p0 = 2000.0 * np.array([math.cos(b), math.sin(b), -0.02])
    for looming in ("off", "require"):
        out = _encounter(p0, -p0 / 20.0, int(12 * FPS), seed=2, looming=looming)  # CPA (d = 0) at t = 20 s
        tw = _first(out, "warning")
        assert tw is not None and 20.0 - tw > 12.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crossing_traffic_never_warns(seed):
    v_rel = np.array([-50.0, 40.0, 0.0])
    perp = np.array([40.0, 50.0, 0.0]) / math.hypot(40.0, 50.0)
    p0 = 500.0 * perp - v_rel * 20.0  # miss distance 500 m at t = 20 s
    out = _encounter(p0, v_rel, int(16 * FPS), seed=seed, looming="off")  # the angles alone decide
    assert _first(out, "warning") is None
    assert any(alerts for _, alerts in out)  # it was tracked and assessed


def test_stationary_feature_at_infinity_needs_the_looming_requirement():
    """A cloud edge: constant line of sight like a collision course, but it does not grow."""
    p0 = np.array([1e7, 2e6, -3e5])  # effectively at infinity: no parallax, score ~ constant
    out = _encounter(p0, np.zeros(3), int(10 * FPS), seed=4, looming="require")
    assert _first(out, "warning") is None
    assert _first(out, "advisory") is not None
    assert _first(_encounter(p0, np.zeros(3), int(10 * FPS), seed=4, looming="off"), "warning") is not None


def test_coasting_frames_do_not_break_the_warning_streak():
    a = Assessor(AssessConfig(looming="off", up_frames=3, warn_persist_s=1.0))
    out = []
    for k in range(30):
        status = "coasting" if k % 4 == 3 else "confirmed"
        out.append(a.step(k / FPS, [track(0.5, status=status)])[0].level)
    assert out.index("warning") <= 16


def _near_miss(miss_m, r0_m, v_mps=50.0, side_deg=10.0):
    """Relative start position and velocity: range r0, closing at v, passing miss_m to the side."""
    b = math.radians(side_deg)
    u = np.array([math.cos(b), math.sin(b), 0.0])  # line of sight at the start
    perp = np.array([-math.sin(b), math.cos(b), 0.0])
    along = math.sqrt(r0_m ** 2 - miss_m ** 2)
    p0 = along * u + miss_m * perp  # CPA at miss_m * perp after along / v seconds
    return p0, -v_mps * u, along / v_mps


def test_miss_ratio_by_hand():
    """omega * tau_L: 10 mrad/s with L = 0.1/s (n = 2, tau 20 s) is a predicted miss of 0.2 of range."""
    a = Assessor(AssessConfig(looming="require", up_frames=1, warn_persist_s=0.0, looming_min_span_s=1.0))
    for k in range(40):
        t = k / FPS
        tr = Track(1, np.zeros(2), 0.0, 0.0, 10e-3, 0.0, np.full(2, 1e-4), "confirmed",
                   score=math.exp(0.1 * t), amplitude=math.exp(0.1 * t))
        al = a.step(t, [tr])[0]
    assert "miss ratio 0.20" in al.reason and al.level == "warning"  # (10 + 2 * 0.1) mrad/s * 20 s = 0.204
    assert "predicted miss" in al.reason  # 10 mrad/s is above the 8 mrad/s threshold: the ratio warned
    assert al.ttc_s == pytest.approx(20.0, rel=1e-6)  # no sizes: the looming time to go 2 / L
    a.reset()
    with_faster = [a.step(k / FPS, [Track(1, np.zeros(2), 0.0, 0.0, 14e-3, 0.0, np.full(2, 1e-4), "confirmed",
                                          amplitude=math.exp(0.1 * k / FPS))])[0] for k in range(40)]
    assert with_faster[-1].level == "advisory"  # 0.284 of range: not a warning


def test_near_miss_warns_in_time_through_the_miss_ratio():
    """A 100 m miss (an NMAC) first seen at 1 km, 20 s out: its rate (5 mrad/s at 1 km, 7.8 at
    800 m) outgrows the 8 mrad/s constant-bearing threshold (plus 2 sigma) about when looming
    becomes significant, so that test alone never warns; the ratio (0.1-0.2) does."""
    p0, v, tcpa = _near_miss(100.0, 1000.0)
    n = int(14 * FPS)
    assert _first(_encounter(p0, v, n, seed=3, miss_ratio_max=0.0), "warning") is None
    tw = _first(_encounter(p0, v, n, seed=3), "warning")
    assert tw is not None and tcpa - tw > 12.5


@pytest.mark.parametrize("seed", [0, 1])
def test_crossing_traffic_passing_650m_ahead_never_warns_with_looming(seed):
    p0, v, _ = _near_miss(650.0, 1300.0, v_mps=45.0, side_deg=-20.0)
    out = _encounter(p0, v, int(16 * FPS), seed=seed)
    assert _first(out, "warning") is None
    assert any(alerts for _, alerts in out)


def test_persistence_counts_the_steady_bearing_before_looming():
    """A track on a constant bearing for 4 s that only then looms warns as soon as the looming
    is significant; one whose bearing was moving until then still needs warn_persist_s."""
    def run(rate_before):
        a = Assessor(AssessConfig(up_frames=3, warn_persist_s=3.0))
        out = []
        for k in range(int(12 * FPS)):
            t = k / FPS
            amp = 1.0 if t < 4.0 else math.exp(0.3 * (t - 4.0))
            out.append(a.step(t, [Track(1, np.zeros(2), 0.0, 0.0, 1e-3 * (rate_before if t < 4.0 else 0.3), 0.0,
                                        np.full(2, 3e-4), "confirmed", amplitude=amp)])[0])
        onset = next(i for i, al in enumerate(out) if "candidate warning" in al.reason) / FPS
        warned = next(i for i, al in enumerate(out) if al.level == "warning") / FPS
        return onset, warned
    onset, warned = run(0.3)
    assert onset > 4.0 and warned - onset <= 3 / FPS + 1e-9
    onset, warned = run(40.0)
    assert warned - 4.0 >= 3.0 - 1e-9
