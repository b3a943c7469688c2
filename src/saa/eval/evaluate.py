"""Evaluate results against truth: one run against one flight, or a folder of each.

:func:`evaluate` works on tables already in memory (the study uses it directly);
:func:`evaluate_dir` reads a results folder and a flight folder; :func:`evaluate_many`
pairs a folder of result folders with a folder of flights by name and pools them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.validate import check_choice, check_range
from .curves import SweepCounts, frame_statistic, presence_roc, sweep, thresholds_from_scores
from .match import DEFAULT_GATE_PX, match_flight, visible_mask
from .metrics import (
    PILOT_RESPONSE_S,
    AOTConfig,
    AOTResult,
    DeclarationConfig,
    FrameMetrics,
    aot_encounters,
    declarations,
    frame_metrics,
    hfar,
)
from .results import FlightTruth, Results, Table, read_flight_truth
from .stats import bootstrap, poisson_rate, wilson


@dataclass(frozen=True)
class EvalConfig:
    """Knobs of the evaluation (every one is reported in ``metrics.json``).

    Attributes
    ----------
    gate_px : float
        Match gate in pixels (:mod:`saa.eval.match`).
    hold_fraction : float
        Declaration rule (:class:`saa.eval.metrics.DeclarationConfig`).
    pilot_response_s : float
        Warning needed at declaration (12.5 s).
    aot_range_scale : float
        Multiply the AOT challenge's ranges (700 / 330 / 300 m) by this; 1 = published.
    track_statuses : tuple of str
        Track rows that count as reports for EDR / HFAR (tentative tracks are not reported).
    n_thresholds : int
        Points on the operating curves.
    sweep_on : {"statistic", "score"}
        What the operating curves threshold. ``"statistic"`` (default) replays
        :class:`saa.detect.detector.Detector`: a frame is declared when its test statistic
        gamma_k reaches the threshold, and then reports its best candidate plus those with
        ``score >= relative_score * best score``, up to ``max_targets`` (read from the
        run's config). ``"score"`` thresholds each candidate's own peak score instead.
    """

    gate_px: float = DEFAULT_GATE_PX
    hold_fraction: float = 0.9
    pilot_response_s: float = PILOT_RESPONSE_S
    aot_range_scale: float = 1.0
    track_statuses: tuple[str, ...] = ("confirmed", "coasting")
    n_thresholds: int = 60
    sweep_on: str = "statistic"

    def __post_init__(self) -> None:
        check_choice("sweep_on", self.sweep_on, ("statistic", "score"))
        check_range("gate_px", self.gate_px, 0, None, lo_open=True)
        check_range("aot_range_scale", self.aot_range_scale, 0, None, lo_open=True)
        check_range("n_thresholds", self.n_thresholds, 2, 10000, integer=True)
        DeclarationConfig(self.hold_fraction, self.pilot_response_s)

    @property
    def declaration(self) -> DeclarationConfig:
        return DeclarationConfig(self.hold_fraction, self.pilot_response_s)

    @property
    def aot(self) -> AOTConfig:
        return AOTConfig().scaled(self.aot_range_scale)


@dataclass
class Evaluation:
    """Everything computed for one run against one flight."""

    name: str
    filter: str
    flight: FlightTruth
    frame: FrameMetrics
    declarations: list[dict[str, Any]]
    aot: AOTResult
    aot_source: str
    n_false_tracks: int | None
    sweep: SweepCounts | None
    alerts: dict[str, Any] = field(default_factory=dict)
    presence: dict[str, list[float]] | None = None

    def to_dict(self, cfg: EvalConfig) -> dict[str, Any]:
        hf = poisson_rate(self.n_false_tracks, self.flight.hours) if self.n_false_tracks is not None else None
        d: dict[str, Any] = {
            "name": self.name,
            "filter": self.filter,
            "flight": {"name": self.flight.name, "n_frames": self.flight.n_frames, "fps": self.flight.fps,
                       "hours": self.flight.hours, "n_targets": len(np.unique(self.flight.truth.target_id))},
            "match_rule": match_rule_text(cfg),
            "frame": self.frame.to_dict(),
            "declarations": self.declarations,
            "aot": {"source": self.aot_source, "config": vars(cfg.aot), "n_valid": self.aot.n_valid,
                    "n_detected": self.aot.n_detected, "edr": self.aot.edr, "edr_ci": list(self.aot.edr_ci),
                    "encounters": self.aot.encounters,
                    "n_false_tracks": self.n_false_tracks,
                    "hfar_per_hour": hf[0] if hf else None, "hfar_ci": list(hf[1:]) if hf else None},
            "alerts": self.alerts,
        }
        if self.sweep is not None:
            s = self.sweep
            d["curve"] = {"thresholds": s.thresholds.tolist(), "pd": s.pd.tolist(),
                          "fa_per_hour": s.fa_per_hour.tolist(), "fa_per_frame": s.fa_per_frame.tolist(),
                          "mean_declaration_range_m": s.mean_decl_range_m.tolist()}
        if self.presence is not None:
            d["presence_roc"] = self.presence
        return d


def match_rule_text(cfg: EvalConfig) -> str:
    return (f"a report matches a visible truth target within {cfg.gate_px:g} px (one-to-one per frame, "
            f"Hungarian); a report farther than {cfg.gate_px:g} px from every visible target is a false "
            f"alarm; declared = detected at frame k and in >= {cfg.hold_fraction:g} of the target's "
            "visible frames from k on")


def _filter_name(run: dict[str, Any]) -> str:
    """The TBD filter named in run.json (``filter`` at the top, or in a ``tbd`` table)."""
    if isinstance(run.get("filter"), str):
        return run["filter"]
    stack = [run]
    while stack:
        d = stack.pop()
        for k, v in d.items():
            if isinstance(v, dict):
                if k == "tbd" and isinstance(v.get("filter", v.get("kind")), str):
                    return str(v.get("filter", v.get("kind")))
                stack.append(v)
    return ""


def evaluate(
    flight: FlightTruth,
    detections: Table,
    *,
    candidates: Table | None = None,
    tracks: Table | None = None,
    alerts: Table | None = None,
    cfg: EvalConfig = EvalConfig(),
    name: str = "",
    filter_name: str = "",
    thresholds: np.ndarray | None = None,
    relative_score: float = 0.5,
    max_targets: int = 3,
) -> Evaluation:
    """All metrics of one run against one flight's truth (tables in memory).

    ``relative_score`` and ``max_targets`` are the detector's per-peak rule, used to replay
    it on the candidates (see :class:`EvalConfig`, ``sweep_on``)."""
    truth = flight.truth
    n = flight.n_frames
    fm = frame_metrics(detections.frame, detections.xy, truth, n_frames=n, fps=flight.fps, gate_px=cfg.gate_px)
    dm = match_flight(detections.frame, detections.xy, truth, gate_px=cfg.gate_px)
    decl = declarations(dm.truth_point >= 0, truth, cfg=cfg.declaration)

    n_false_tracks: int | None = None
    if tracks is not None:
        keep = np.ones(len(tracks), bool)
        if "status" in tracks.text:
            keep = np.isin(tracks.text["status"], cfg.track_statuses)
        tr = tracks.select(keep)
        tm = match_flight(tr.frame, tr.xy, truth, gate_px=cfg.gate_px)
        aot = aot_encounters(tm.truth_point >= 0, truth, fps=flight.fps, cfg=cfg.aot)
        n_false_tracks = hfar(tr.frame, tr.xy, tr["track_id"].astype(np.int64), truth, hours=flight.hours,
                              gate_px=cfg.gate_px)[0]
        source = "tracks (" + "|".join(cfg.track_statuses) + ")"
    else:
        aot = aot_encounters(dm.truth_point >= 0, truth, fps=flight.fps, cfg=cfg.aot)
        source = "detections (no tracks.csv: HFAR not available)"

    sw = None
    presence = None
    if candidates is not None:
        cand, value = sweep_inputs(candidates, cfg.sweep_on, relative_score=relative_score, max_targets=max_targets)
        th = thresholds if thresholds is not None else thresholds_from_scores(value, cfg.n_thresholds)
        sw = sweep(cand.frame, cand.xy, value, truth, th, n_frames=n, fps=flight.fps,
                   gate_px=cfg.gate_px, hold_fraction=cfg.hold_fraction)
        present = np.zeros(n, bool)
        vf = truth.frame[visible_mask(truth)]
        present[vf[(vf >= 0) & (vf < n)]] = True
        if present.any() and (~present).any():
            st = frame_statistic(candidates.frame, candidates["statistic"], n)
            sth = thresholds_from_scores(st[np.isfinite(st)], cfg.n_thresholds)
            pd, pfa = presence_roc(st, present, sth)
            presence = {"thresholds": sth.tolist(), "pd": pd.tolist(), "pfa": pfa.tolist()}

    al: dict[str, Any] = {}
    if alerts is not None:
        al["n_alerts"] = len(alerts)
        al["n_tracks_alerted"] = int(len(np.unique(alerts["track_id"]))) if len(alerts) else 0
        if len(alerts):
            f0 = int(alerts.frame.min())
            al["first_alert_frame"] = f0
            al["first_alert_time_s"] = float(alerts["time_s"].min())
            if "tcpa_s" in truth.extra:
                rows = truth.frame == f0
                al["tcpa_at_first_alert_s"] = float(np.nanmin(truth.extra["tcpa_s"][rows])) if rows.any() else math.nan
    return Evaluation(name, filter_name, flight, fm, decl, aot, source, n_false_tracks, sw, al, presence)


def sweep_inputs(
    candidates: Table, sweep_on: str = "statistic", *, relative_score: float = 0.5, max_targets: int = 3
) -> tuple[Table, np.ndarray]:
    """The candidates a threshold sweep considers and the value it thresholds.

    ``"statistic"``: per frame, candidates in rank order (``rank`` column, else file order)
    keep the best one and those with ``score >= relative_score * best``, at most
    ``max_targets``; the value is the frame's statistic. ``"score"``: all candidates, by
    their score.
    """
    if sweep_on == "score" or len(candidates) == 0:
        return candidates, candidates["score"]
    f = candidates.frame
    rank = candidates["rank"] if "rank" in candidates else np.arange(len(f), dtype=float)
    order = np.lexsort((rank, f))
    fo = f[order]
    first = np.r_[True, fo[1:] != fo[:-1]]
    grp = np.cumsum(first) - 1
    start = np.flatnonzero(first)
    pos = np.arange(len(fo)) - start[grp]
    sc = candidates["score"][order]
    best = sc[start][grp]
    keep_o = (pos == 0) | ((sc >= relative_score * best) & (pos < max_targets))
    keep = np.zeros(len(f), bool)
    keep[order[keep_o]] = True
    sel = candidates.select(keep)
    return sel, sel["statistic"]


def _detect_rule(run: dict[str, Any]) -> dict[str, Any]:
    det = run.get("config", {}).get("detect", {}) if isinstance(run.get("config"), dict) else {}
    out: dict[str, Any] = {}
    if isinstance(det.get("relative_score"), (int, float)):
        out["relative_score"] = float(det["relative_score"])
    if isinstance(det.get("max_targets"), int):
        out["max_targets"] = int(det["max_targets"])
    return out


def evaluate_dir(results_dir: str | Path, flight_dir: str | Path, *, cfg: EvalConfig = EvalConfig()) -> Evaluation:
    """Read a results folder and a flight (folder or truth.csv) and evaluate."""
    res = Results.read(results_dir)
    ft = read_flight_truth(flight_dir, res)
    return evaluate(ft, res.detections, candidates=res.candidates, tracks=res.tracks, alerts=res.alerts, cfg=cfg,
                    name=Path(results_dir).name, filter_name=_filter_name(res.run), **_detect_rule(res.run))


def pair_folders(results_root: str | Path, flights_root: str | Path) -> list[tuple[Path, Path]]:
    """Result folders under ``results_root`` paired by name with flights under ``flights_root``."""
    rr, fr = Path(results_root), Path(flights_root)
    runs = sorted(p for p in rr.iterdir() if p.is_dir() and (p / "detections.csv").is_file())
    if not runs:
        raise InputError(f"{rr}: no result folders (sub-folders with detections.csv)")
    pairs = []
    for r in runs:
        f = fr / r.name
        if not f.is_dir():
            raise InputError(f"{fr}: no flight named {r.name!r} for results {r}")
        pairs.append((r, f))
    return pairs


def summary_row(ev: Evaluation | list[Evaluation], label: str = "") -> dict[str, Any]:
    """One table row: pooled frame metrics, declarations, EDR / HFAR over the evaluations."""
    evs = ev if isinstance(ev, list) else [ev]
    fm = FrameMetrics.pool([e.frame for e in evs])
    decl = [d for e in evs for d in e.declarations]
    ranges = [d["range_m"] if d["declared"] else 0.0 for d in decl]
    dr = bootstrap(ranges) if ranges else (math.nan,) * 3
    tc = [d["tcpa_s"] for d in decl if d["declared"]]
    nv = sum(e.aot.n_valid for e in evs)
    nd = sum(e.aot.n_detected for e in evs)
    ft = [e.n_false_tracks for e in evs]
    hours = sum(e.flight.hours for e in evs)
    hf = poisson_rate(sum(ft), hours) if all(x is not None for x in ft) else (math.nan,) * 3  # type: ignore[arg-type]
    return {
        "label": label or (evs[0].name if len(evs) == 1 else f"{len(evs)} runs"),
        "filter": evs[0].filter,
        "flights": len(evs), "frames": fm.n_frames, "hours": hours,
        "pd": fm.pd, "pd_lo": fm.pd_ci[0], "pd_hi": fm.pd_ci[1],
        "fa": fm.n_false_alarms, "fa_per_hour": fm.fa_per_hour,
        "fa_per_hour_lo": fm.fa_per_hour_ci[0], "fa_per_hour_hi": fm.fa_per_hour_ci[1],
        "targets": len(decl), "declared": sum(d["declared"] for d in decl),
        "decl_range_m": dr[0], "decl_range_lo": dr[1], "decl_range_hi": dr[2],
        "tcpa_median_s": float(np.median(tc)) if tc else math.nan,
        "warning_ok": sum(d["warning_ok"] for d in decl),
        "edr": nd / nv if nv else math.nan, "edr_lo": wilson(nd, nv)[0], "edr_hi": wilson(nd, nv)[1],
        "n_encounters": nv,
        "hfar": hf[0], "hfar_lo": hf[1], "hfar_hi": hf[2],
    }


def format_table(rows: list[dict[str, Any]]) -> str:
    """A fixed-width table of :func:`summary_row` rows."""
    def f(v: float, p: int = 3) -> str:
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{p}g}"

    head = (f"{'run':<28} {'filter':<8} {'frames':>7} {'Pd [95% CI]':>20} {'FA':>5} {'FA/h [95% CI]':>24} "
            f"{'decl':>7} {'range m':>8} {'tCPA s':>7} {'EDR':>5} {'HFAR/h':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        pd = f"{f(r['pd'])} [{f(r['pd_lo'])},{f(r['pd_hi'])}]"
        fa = f"{f(r['fa_per_hour'])} [{f(r['fa_per_hour_lo'])},{f(r['fa_per_hour_hi'])}]"
        lines.append(f"{r['label'][:28]:<28} {r['filter'][:8]:<8} {r['frames']:>7} {pd:>20} {r['fa']:>5} {fa:>24} "
                     f"{str(r['declared']) + '/' + str(r['targets']):>7} {f(r['decl_range_m'], 4):>8} "
                     f"{f(r['tcpa_median_s']):>7} {f(r['edr'], 2):>5} {f(r['hfar']):>8}")
    return "\n".join(lines)
