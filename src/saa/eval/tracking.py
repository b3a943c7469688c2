"""Tracking and alerting metrics against simulated truth (outside the flight core).

Per frame, reported tracks (confirmed and coasting) are matched one-to-one to
the visible truth targets by the Hungarian algorithm on the angular distance
between their eq. 10.4 camera angles, gated at ``gate_mrad``. From the matches:

- **Angle accuracy**: RMS of bearing and elevation errors (mrad) over matched
  pairs (``angle_rms_mrad`` is the RMS of the 2-D angular error).
- **Continuity** (CLEAR MOT, Bernardin and Stiefelhagen, EURASIP JIVP 2008; and
  Li, Huang, Nevatia, CVPR 2009): an *ID switch* when a truth target is matched
  to a different track id than at its previous match; a *fragment* when a
  target's matching resumes after a gap of at least one visible frame
  (``events`` lists each with its time, target and new track id).
- **False tracks**: confirmed track ids matched to truth in less than half of
  their reported frames; ``false_tracks_per_h`` divides their count by the
  flight duration (the AOT challenge's HFAR counts unique false track ids per
  flight hour in the same way).
- **OSPA / GOSPA** per frame, from Stone Soup's ``OSPAMetric`` /
  ``GOSPAMetric`` (Schuhmacher, Vo, Vo, IEEE TSP 2008; Rahmathullah,
  Garcia-Fernandez, Svensson, FUSION 2017) on (bearing, elevation) in mrad with
  cut-off ``c_mrad`` and order ``p``; frames with no tracks and no visible truth
  count as 0; the means over frames are reported.
- **Warning timeliness**: for each truth target, the first frame at which a
  track whose majority match is that target is at level 'warning', and the
  truth time to closest approach at that frame, to compare with the 12.5 s a
  pilot needs (:data:`saa.eval.metrics.PILOT_RESPONSE_S`). Warnings on false
  tracks are counted separately.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..core.types import Alert, Detections, Track


@dataclass(frozen=True)
class TruthPoint:
    """One truth target at one frame (camera angles in radians)."""

    target_id: int
    bearing: float
    elevation: float
    tcpa_s: float = float("nan")
    visible: bool = True


@dataclass(frozen=True)
class TrackFrame:
    """What the tracker and assessor reported at one frame, with the truth."""

    time_s: float
    tracks: Sequence[Track]
    alerts: Sequence[Alert]
    truth: Sequence[TruthPoint]


def truth_points(rows: Iterable[Any]) -> list[TruthPoint]:
    """From simulator truth rows (``saa.sim.TargetTruth``-like: degrees, ``visible`` 0/1)."""
    out = []
    for r in rows:
        out.append(TruthPoint(int(r.target_id), math.radians(r.bearing_deg), math.radians(r.elevation_deg),
                              float(r.tcpa_s), bool(r.visible)))
    return out


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking and alerting figures of one flight (see the module docstring)."""

    frames: int
    duration_s: float
    truth_frames: int
    matched: int
    coverage: float
    bearing_rms_mrad: float
    elevation_rms_mrad: float
    angle_rms_mrad: float
    id_switches: int
    fragments: int
    confirmed_tracks: int
    false_tracks: int
    false_tracks_per_h: float
    ospa_mrad: float
    gospa_mrad: float
    first_warning_s: dict[int, float] = field(default_factory=dict)
    tcpa_at_warning_s: dict[int, float] = field(default_factory=dict)
    false_warnings: int = 0
    events: list[tuple[float, str, int, int]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def _match(tracks: Sequence[Track], truth: Sequence[TruthPoint], gate: float) -> list[tuple[int, int, float, float]]:
    """(track index, truth index, bearing error, elevation error) of the gated optimal matching."""
    if not tracks or not truth:
        return []
    tb = np.array([[t.bearing, t.elevation] for t in tracks])
    gb = np.array([[g.bearing, g.elevation] for g in truth])
    d = np.linalg.norm(tb[:, None, :] - gb[None, :, :], axis=-1)
    d[~np.isfinite(d)] = np.inf
    cost = np.where(d < gate, d, 1e9)
    ri, ci = linear_sum_assignment(cost)
    return [(int(i), int(j), float(tb[i, 0] - gb[j, 0]), float(tb[i, 1] - gb[j, 1]))
            for i, j in zip(ri, ci) if d[i, j] < gate]


def _set_metrics(frames: Sequence[TrackFrame], c_mrad: float, p: float) -> tuple[float, float]:
    from stonesoup.metricgenerator.ospametric import GOSPAMetric, OSPAMetric
    from stonesoup.types.state import State

    ospa = OSPAMetric(c=c_mrad, p=p)
    gospa = GOSPAMetric(c=c_mrad, p=p)
    epoch = _dt.datetime(2000, 1, 1)
    o_sum = g_sum = 0.0
    for fr in frames:
        ts = epoch + _dt.timedelta(seconds=float(fr.time_s))
        est = [State(np.array([[1e3 * t.bearing], [1e3 * t.elevation]]), timestamp=ts)
               for t in fr.tracks if math.isfinite(t.bearing) and math.isfinite(t.elevation)]
        tru = [State(np.array([[1e3 * g.bearing], [1e3 * g.elevation]]), timestamp=ts) for g in fr.truth]
        if not est and not tru:
            continue
        o_sum += float(ospa.compute_OSPA_distance(est, tru).value)
        g_sum += float(gospa.compute_gospa_metric(est, tru)[0].value["distance"])
    n = max(len(frames), 1)
    return o_sum / n, g_sum / n


@dataclass
class _Tally:
    """What :func:`evaluate_tracking` counts frame by frame (:func:`_tally`)."""

    errs: list[tuple[float, float]] = field(default_factory=list)
    switches: int = 0
    fragments: int = 0
    truth_frames: int = 0
    events: list[tuple[float, str, int, int]] = field(default_factory=list)
    track_frames: Counter[int] = field(default_factory=Counter)
    track_owner: dict[int, Counter[int]] = field(default_factory=lambda: defaultdict(Counter))
    warn_frames: dict[int, list[int]] = field(default_factory=lambda: defaultdict(list))  # track id -> frames
    vis_frames: list[TrackFrame] = field(default_factory=list)


def _tally(frames: Sequence[TrackFrame], gate: float) -> _Tally:
    """Match the live tracks to the visible truth of each frame (``gate`` in radians) and count
    angle errors, ID switches, fragments, track frames, owners and warnings."""
    s = _Tally()
    last_id: dict[int, int] = {}
    was_matched: dict[int, bool] = {}
    ever: set[int] = set()
    for k, fr in enumerate(frames):
        tracks = [t for t in fr.tracks if t.status in ("confirmed", "coasting")]
        vis = [g for g in fr.truth if g.visible and math.isfinite(g.bearing)]
        s.vis_frames.append(TrackFrame(fr.time_s, tracks, fr.alerts, vis))
        s.truth_frames += len(vis)
        for t in tracks:
            s.track_frames[t.track_id] += 1
        for a in fr.alerts:
            if a.level == "warning":
                s.warn_frames[a.track_id].append(k)
        matched_now = set()
        for i, j, eb, ee in _match(tracks, vis, gate):
            tid, gid = tracks[i].track_id, vis[j].target_id
            s.errs.append((eb, ee))
            s.track_owner[tid][gid] += 1
            matched_now.add(gid)
            if gid in last_id and last_id[gid] != tid:
                s.switches += 1
                s.events.append((fr.time_s, "id_switch", gid, tid))
            if gid in ever and not was_matched.get(gid, False):
                s.fragments += 1
                s.events.append((fr.time_s, "fragment", gid, tid))
            last_id[gid] = tid
            ever.add(gid)
        for g in vis:
            was_matched[g.target_id] = g.target_id in matched_now
    return s


def _first_warnings(frames: Sequence[TrackFrame], warn_frames: dict[int, list[int]],
                    owner: dict[int, int]) -> tuple[dict[int, float], dict[int, float]]:
    """Per target, the time of the first warning on a track it owns and its tCPA then."""
    first: dict[int, float] = {}
    tcpa: dict[int, float] = {}
    for tid, ks in warn_frames.items():
        gid = owner.get(tid)
        if gid is None:
            continue
        k = ks[0]
        if gid not in first or frames[k].time_s < first[gid]:
            first[gid] = frames[k].time_s
            tc = [g.tcpa_s for g in frames[k].truth if g.target_id == gid]
            tcpa[gid] = float(tc[0]) if tc else float("nan")
    return first, tcpa


def evaluate_tracking(frames: Sequence[TrackFrame], *, gate_mrad: float = 10.0, c_mrad: float = 10.0,
                      p: float = 1.0, set_metrics: bool = True) -> TrackingMetrics:
    """Score a flight's tracks and alerts against its truth.

    Parameters
    ----------
    frames : sequence of TrackFrame
        In time order. ``truth`` may hold invisible targets (kept for tCPA).
    gate_mrad : float
        Largest angular error of a match.
    c_mrad, p : float
        OSPA/GOSPA cut-off and order.
    set_metrics : bool
        Compute OSPA/GOSPA (Stone Soup; slower).
    """
    s = _tally(frames, 1e-3 * gate_mrad)
    e = np.array(s.errs).reshape(-1, 2)
    rms = lambda a: float(np.sqrt(np.mean(a ** 2))) * 1e3 if len(a) else float("nan")  # noqa: E731
    track_frames, warn_frames, truth_frames = s.track_frames, s.warn_frames, s.truth_frames
    owner = {tid: c.most_common(1)[0][0] for tid, c in s.track_owner.items()
             if c.most_common(1)[0][1] >= 0.5 * track_frames[tid]}
    false_ids = [tid for tid in track_frames if tid not in owner]
    duration = (frames[-1].time_s - frames[0].time_s) if len(frames) > 1 else 0.0
    if len(frames) > 1:
        duration += (frames[-1].time_s - frames[0].time_s) / (len(frames) - 1)  # the last frame's interval
    first, tcpa = _first_warnings(frames, warn_frames, owner)
    vis_frames, switches, fragments, events = s.vis_frames, s.switches, s.fragments, s.events
    ospa, gospa = _set_metrics(vis_frames, c_mrad, p) if set_metrics else (float("nan"), float("nan"))
    return TrackingMetrics(
        frames=len(frames), duration_s=duration, truth_frames=truth_frames, matched=len(e),
        coverage=len(e) / truth_frames if truth_frames else float("nan"),
        bearing_rms_mrad=rms(e[:, 0]), elevation_rms_mrad=rms(e[:, 1]),
        angle_rms_mrad=rms(np.hypot(e[:, 0], e[:, 1])),
        id_switches=switches, fragments=fragments, confirmed_tracks=len(track_frames),
        false_tracks=len(false_ids),
        false_tracks_per_h=len(false_ids) / (duration / 3600.0) if duration > 0 else float("nan"),
        ospa_mrad=ospa, gospa_mrad=gospa, first_warning_s=first, tcpa_at_warning_s=tcpa,
        false_warnings=sum(1 for tid in warn_frames if tid not in owner), events=events,
    )


# ----------------------------------------------------------------------------- scenarios
#: Near mid-air collision cylinder (500 ft horizontal, 100 ft vertical): intruders whose
#: planned miss distance falls inside it are threats that must be warned.
NMAC_H_M = 152.4
NMAC_V_M = 30.48


@dataclass(frozen=True)
class TruthDetectorConfig:
    """The stand-in detector of ``mode='truth'``: truth + noise + clutter.

    Each visible target is detected with probability ``pd`` at its true pixel plus
    N(0, ``sigma_px``^2); its score is the truth SNR times ``exp(N(0, score_noise^2))``
    (so it grows with closure as the integrated contrast does). Each frame adds
    Poisson(``clutter_per_frame``) uniform false detections and, with probability
    ``static_pd``, one detection of each of ``static_clutter`` fixed sky features
    (directions fixed in NED: cloud edges, constant bearing, no growth).
    """

    pd: float = 0.9
    sigma_px: float = 0.7
    score_noise: float = 0.3
    clutter_per_frame: float = 2.0
    static_clutter: int = 3
    static_pd: float = 0.6


def _is_threat(spec: Any) -> bool:
    return abs(spec.hmd_m) < NMAC_H_M and abs(spec.vmd_m) < NMAC_V_M


def _truth_detector(td: TruthDetectorConfig, sim: Any, rng: np.random.Generator) -> Any:
    """The detections of one frame from its truth (:class:`TruthDetectorConfig`): a function
    ``truth -> Detections`` drawing from ``rng``; the static clutter directions are drawn here."""
    cam = sim.camera
    static = rng.normal(size=(td.static_clutter, 3))
    static[:, 0] = np.abs(static[:, 0]) * 8.0 + 4.0  # ahead (north, the initial heading), within view
    static /= np.linalg.norm(static, axis=1, keepdims=True)
    static_score = np.exp(rng.normal(1.0, 0.3, td.static_clutter))

    def detect(truth: Any) -> Detections:
        xy, sc = [], []
        for g in truth:
            if g.visible and math.isfinite(g.x) and rng.random() < td.pd:
                xy.append([g.x + rng.normal(0, td.sigma_px), g.y + rng.normal(0, td.sigma_px)])
                sc.append(g.snr * math.exp(rng.normal(0, td.score_noise)))
        if td.static_clutter:
            x, y, vis = cam.project(static @ sim.R_ned_from_cam)  # rows: R^T u
            for j in np.flatnonzero(vis & (rng.random(td.static_clutter) < td.static_pd)):
                xy.append([x[j] + rng.normal(0, td.sigma_px), y[j] + rng.normal(0, td.sigma_px)])
                sc.append(static_score[j] * math.exp(rng.normal(0, td.score_noise)))
        for _ in range(rng.poisson(td.clutter_per_frame)):
            xy.append([rng.uniform(-0.5, cam.width - 0.5), rng.uniform(-0.5, cam.height - 0.5)])
            sc.append(math.exp(rng.normal(1.0, 0.5)))
        return Detections(np.array(xy).reshape(-1, 2), np.array(sc))

    return detect


def run_scenario(name: str, *, lens: str = "wide51", seed: int = 0, mode: str = "pipeline",
                 config: Any = None, truth_detector: TruthDetectorConfig = TruthDetectorConfig(),
                 duration_s: float | None = None, sink: Any = None,
                 overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Simulate one named scenario, track and assess it, and score the result.

    Parameters
    ----------
    name : str
        A key of ``saa.sim.SCENARIOS``.
    lens : str
        'wide51' or 'narrow17'.
    seed : int
        Simulator seed (the truth detector uses ``seed + 1``).
    mode : str
        'pipeline': the whole :class:`saa.pipeline.pipeline.Pipeline` on the rendered frames;
        'truth': the tracker and assessor on truth-derived detections (:class:`TruthDetectorConfig`).
    config : saa.pipeline.config.PipelineConfig, optional
        Pipeline settings (tracker and assessor settings are used in both modes).
    sink : callable(frame_index, time_s, tracks, alerts), optional
        Receives every frame's output (e.g. to write tracks.csv).
    overrides : dict, optional
        Further scenario fields (``clouds``, ``snr``, ...) for ``saa.sim.make_scenario``.

    Returns
    -------
    dict
        ``scenario``, ``mode``, ``threats`` (target ids), ``metrics``
        (:class:`TrackingMetrics` as a dict) and the table row fields.
    """
    from ..assess.assessor import Assessor
    from ..pipeline.config import PipelineConfig
    from ..sim import Simulator, make_scenario
    from ..track import Tracker

    cfg = config if config is not None else PipelineConfig()
    scn = make_scenario(name, lens=lens, duration_s=duration_s, **(overrides or {}))
    sim = Simulator(scn, seed=seed)
    cam = sim.camera
    threats = {i + 1 for i, s in enumerate(scn.intruders) if _is_threat(s)}
    frames: list[TrackFrame] = []
    if mode == "pipeline":
        from ..pipeline.pipeline import Pipeline

        pipe = Pipeline(cfg, cam)
        step = None
    else:
        tracker, assessor = Tracker(cfg.track, cam), Assessor(cfg.assess)
        detect = _truth_detector(truth_detector, sim, np.random.default_rng(seed + 1))

        def step(frame, truth):  # type: ignore[no-untyped-def]
            tracks = tracker.step(frame.time_s, detect(truth), frame.attitude)
            return tracks, assessor.step(frame.time_s, tracks)

    for frame, truth in sim.frames():
        if step is None:
            r = pipe.step(frame)
            tracks, alerts = r.tracks, r.alerts
        else:
            tracks, alerts = step(frame, truth)
        if sink is not None:
            sink(frame.index, frame.time_s, tracks, alerts)
        frames.append(TrackFrame(frame.time_s, list(tracks), list(alerts), truth_points(truth)))
    m = evaluate_tracking(frames)
    threat_tcpa = [m.tcpa_at_warning_s.get(t, float("nan")) for t in sorted(threats)]
    first = [m.first_warning_s.get(t, float("nan")) for t in sorted(threats)]
    non_threat_warned = [t for t in m.first_warning_s if t not in threats]
    return {
        "scenario": name, "mode": mode, "lens": lens, "seed": seed, "duration_s": scn.duration_s,
        "targets": len(scn.intruders), "threats": sorted(threats),
        "first_warning_s": first, "tcpa_at_first_warning_s": threat_tcpa,
        "warned_in_time": [bool(math.isfinite(v) and v >= 12.5) for v in threat_tcpa],
        "non_threat_warned": sorted(non_threat_warned), "false_warnings": m.false_warnings,
        "metrics": m.to_dict(),
    }


def _fmt_list(vals: Sequence[float], fmt: str = "{:.1f}") -> str:
    if not vals:
        return "-"
    return "/".join("none" if not math.isfinite(v) else fmt.format(v) for v in vals)


SCENARIO_COLUMNS = ("scenario", "threats", "first_warning_s", "tcpa_at_warning_s", ">=12.5s",
                    "non-threat_warned", "false_warnings", "angle_rms_mrad", "coverage", "id_switches",
                    "fragments", "false_tracks", "false_tracks_per_h", "ospa_mrad")


def scenario_row(res: dict[str, Any]) -> list[str]:
    """One table row (strings) of :func:`run_scenario`'s result."""
    m = res["metrics"]
    nt = res["targets"] - len(res["threats"])
    return [
        res["scenario"], str(len(res["threats"])), _fmt_list(res["first_warning_s"]),
        _fmt_list(res["tcpa_at_first_warning_s"]),
        "/".join("yes" if w else "no" for w in res["warned_in_time"]) or "-",
        ("yes" if res["non_threat_warned"] else "no") if nt else "-",
        str(res["false_warnings"]), _fmt_list([m["angle_rms_mrad"]], "{:.2f}"),
        _fmt_list([m["coverage"]], "{:.2f}"), str(m["id_switches"]), str(m["fragments"]),
        str(m["false_tracks"]), _fmt_list([m["false_tracks_per_h"]], "{:.0f}"),
        _fmt_list([m["ospa_mrad"]], "{:.2f}"),
    ]


def format_scenario_table(results: Sequence[dict[str, Any]]) -> str:
    """A fixed-width text table of scenario results."""
    rows = [list(SCENARIO_COLUMNS)] + [scenario_row(r) for r in results]
    widths = [max(len(r[i]) for r in rows) for i in range(len(SCENARIO_COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)
