"""Separation metrics of flown encounters and the summaries of a batch.

NMAC: at some instant horizontal < 500 ft AND vertical < 100 ft. Loss of well
clear (small UAS, ASTM F3442): horizontal < 2000 ft AND vertical < 250 ft at some
instant. Miss distances are taken at the closest point of approach (minimum 3-D
range) of the true paths, refined by linear interpolation between samples.
A batch's risk ratio is ``P(NMAC with) / P(NMAC without)`` over the same
encounters (NaN when no unmitigated encounter is an NMAC); proportions carry
Wilson intervals (:func:`saa.eval.stats.wilson`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ..eval.stats import wilson

FT = 0.3048
NMAC_H_M = 500 * FT
NMAC_V_M = 100 * FT
WELL_CLEAR_H_M = 2000 * FT
WELL_CLEAR_V_M = 250 * FT


@dataclass(frozen=True)
class Separation:
    """Separation summary of one flown encounter."""

    miss_h_m: float
    miss_v_m: float
    min_range_m: float
    t_cpa_s: float
    nmac: bool
    lowc: bool


def _interp_path(t: NDArray[np.float64], p: NDArray[np.float64], sub: int) -> tuple[NDArray, NDArray]:
    ts = np.linspace(t[0], t[-1], (len(t) - 1) * sub + 1)
    ps = np.stack([np.interp(ts, t, p[:, k]) for k in range(p.shape[1])], axis=-1)
    return ts, ps


def separation(t: Sequence[float], own: NDArray[np.float64], intr: NDArray[np.float64], *, sub: int = 10) -> Separation:
    """Miss distances at CPA and NMAC / well-clear violations from two NED paths.

    Parameters
    ----------
    t : (T,) seconds
    own, intr : (T, 3) NED positions (m)
    sub : int
        Linear sub-samples per frame interval (the paths are straight between frames
        to the accuracy that matters: 1/15 s at 100 m/s closing is 7 m).
    """
    t = np.asarray(t, dtype=float)
    d = np.asarray(intr, dtype=float) - np.asarray(own, dtype=float)
    if len(t) > 1:
        ts, ds = _interp_path(t, d, sub)
    else:
        ts, ds = t, d
    h = np.hypot(ds[:, 0], ds[:, 1])
    v = np.abs(ds[:, 2])
    r = np.sqrt(h * h + v * v)
    k = int(np.argmin(r))
    nmac = bool(np.any((h < NMAC_H_M) & (v < NMAC_V_M)))
    lowc = bool(np.any((h < WELL_CLEAR_H_M) & (v < WELL_CLEAR_V_M)))
    return Separation(float(h[k]), float(v[k]), float(r[k]), float(ts[k]), nmac, lowc)


def _dist(v: Sequence[float]) -> dict[str, Any]:
    a = np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
    if a.size == 0:
        return {"n": 0, "values": []}
    return {"n": int(a.size), "mean": float(a.mean()), "median": float(np.median(a)), "min": float(a.min()),
            "p10": float(np.percentile(a, 10)), "p90": float(np.percentile(a, 90)), "max": float(a.max()),
            "values": [round(float(x), 2) for x in a]}


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.nan


def summarise(pairs: Sequence[tuple[Any, Any]]) -> dict[str, Any]:
    """Rates, risk ratio and distributions of a list of (without, with) runs
    (:class:`saa.sim.closedloop_flight.EncounterRun`).

    ``nmac_with`` / ``nmac_without`` (and ``lowc_*``) are rates (fractions of the
    encounters); the ``*_count`` keys are the counts; ``*_ci95`` Wilson intervals.
    """
    n = len(pairs)
    wo = [p[0] for p in pairs]
    wi = [p[1] for p in pairs]
    k = {
        "nmac_with": sum(r.sep.nmac for r in wi), "nmac_without": sum(r.sep.nmac for r in wo),
        "lowc_with": sum(r.sep.lowc for r in wi), "lowc_without": sum(r.sep.lowc for r in wo),
    }
    out: dict[str, Any] = {"encounters": n}
    for key, c in k.items():
        out[key] = c / n if n else math.nan
        out[key + "_count"] = c
        out[key + "_ci95"] = list(wilson(c, n))
    out["risk_ratio"] = _ratio(out["nmac_with"], out["nmac_without"]) if n else math.nan
    out["lowc_ratio"] = _ratio(out["lowc_with"], out["lowc_without"]) if n else math.nan
    cmd = [r for r in wi if math.isfinite(r.t_first_cmd_s)]
    out["commanded_fraction"] = len(cmd) / n if n else math.nan
    out["tcpa_at_first_cmd_s"] = _dist([r.tcpa_at_first_cmd_s for r in wi])
    out["miss_h_m"] = {"with": _dist([r.sep.miss_h_m for r in wi]), "without": _dist([r.sep.miss_h_m for r in wo])}
    out["miss_v_m"] = {"with": _dist([r.sep.miss_v_m for r in wi]), "without": _dist([r.sep.miss_v_m for r in wo])}
    out["min_range_m"] = {"with": _dist([r.sep.min_range_m for r in wi]),
                          "without": _dist([r.sep.min_range_m for r in wo])}
    out["wall_s_per_encounter"] = float(np.mean([r.wall_s for r in wi])) if n else math.nan
    out["details"] = [{"spec": a.spec.describe(), "without": a.summary(), "with": b.summary()} for a, b in pairs]
    return out


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table of per-set results."""
    head = (f"{'set':<24}{'N':>4}{'NMAC w/o':>10}{'NMAC with':>11}{'risk ratio':>12}"
            f"{'LoWC w/o':>10}{'LoWC with':>11}{'cmd':>6}{'tCPA@cmd':>10}{'hmd with':>10}")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        rr = r["risk_ratio"]
        t = r["tcpa_at_first_cmd_s"].get("median", math.nan)
        h = r["miss_h_m"]["with"].get("median", math.nan)
        lines.append(
            f"{name:<24}{r['encounters']:>4}{r['nmac_without']:>10.2f}{r['nmac_with']:>11.2f}"
            f"{('n/a' if not math.isfinite(rr) else f'{rr:.3f}'):>12}{r['lowc_without']:>10.2f}"
            f"{r['lowc_with']:>11.2f}{r['commanded_fraction']:>6.2f}"
            f"{(f'{t:.1f}s' if math.isfinite(t) else '-'):>10}{h:>9.0f}m"
        )
    return "\n".join(lines)



# --------------------------------------------------------------------------- model batches (rows)
def _b(v: Any) -> bool:
    return v is True or str(v) == "True"


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def ratio_interval(k_with: float, k_without: float, n: int, weights: NDArray | None = None,
                   with_: NDArray | None = None, without: NDArray | None = None,
                   seed: int = 0) -> tuple[float, float]:
    """95 % interval of a risk ratio ``P(with) / P(without)`` over paired encounters.

    Unweighted: the Wilson interval of ``k_with / k_without``, read as the fraction of
    the unmitigated events that remain (exact when the events with the system are a
    subset of those without, i.e. no induced events; an induced event makes it a
    little narrow). Weighted: the percentile bootstrap of the ratio of weighted sums,
    resampling encounters (:func:`saa.eval.stats.bootstrap` over indices).
    """
    from ..eval.stats import bootstrap

    if k_without <= 0:
        return (math.nan, math.nan)
    if weights is None:
        lo, hi = wilson(min(k_with, k_without), k_without)
        scale = max(1.0, k_with / k_without)  # more events with the system than without
        return (lo * scale, hi * scale)
    w, a, b = np.asarray(weights, float), np.asarray(with_, float), np.asarray(without, float)

    def stat(idx: NDArray) -> float:
        i = idx.astype(int)
        den = float(np.sum(w[i] * b[i]))
        return float(np.sum(w[i] * a[i])) / den if den > 0 else math.nan

    _, lo, hi = bootstrap(np.arange(n, dtype=float), stat, n_boot=1000, seed=seed)
    return (lo, hi)


def model_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Risk ratio, LoWC ratio (with intervals), induced NMACs and alert timing of a row table.

    Rates are weighted by the rows' ``weight`` (1 for the correlated model); the
    ``*_count`` keys are unweighted counts.
    """
    n = len(rows)
    w = np.array([_f(r["weight"]) for r in rows]) if n else np.zeros(0)
    weighted = bool(n and not np.allclose(w, w[0]))
    wn = w / w.sum() if n else w
    cols = {k: np.array([_b(r[k]) for r in rows], bool) for k in ("nmac_without", "nmac_with", "lowc_without",
                                                                   "lowc_with")}
    out: dict[str, Any] = {"encounters": n, "weighted": weighted}
    for k, v in cols.items():
        out[k] = float(np.sum(wn * v)) if n else math.nan
        out[k + "_count"] = int(v.sum())
        out[k + "_ci95"] = list(wilson(int(v.sum()), n)) if n else [math.nan, math.nan]
    for ev, key in (("nmac", "risk_ratio"), ("lowc", "lowc_ratio")):
        a, b = cols[f"{ev}_with"], cols[f"{ev}_without"]
        out[key] = out[f"{ev}_with"] / out[f"{ev}_without"] if n and out[f"{ev}_without"] > 0 else math.nan
        out[key + "_ci"] = list(ratio_interval(int(a.sum()), int(b.sum()), n, w if weighted else None, a, b))
    out["induced_nmac"] = int(np.sum(cols["nmac_with"] & ~cols["nmac_without"]))
    out["induced_lowc"] = int(np.sum(cols["lowc_with"] & ~cols["lowc_without"]))
    t = np.array([_f(r["tcpa_at_first_cmd_s"]) for r in rows]) if n else np.zeros(0)
    alerted = np.isfinite(t)
    out["alerted_fraction"] = float(alerted.mean()) if n else math.nan
    out["alert_tcpa_s"] = {"median": float(np.median(t[alerted])) if alerted.any() else math.nan,
                           "p10": float(np.percentile(t[alerted], 10)) if alerted.any() else math.nan}
    out["alert_before_pilot_response"] = float(np.mean(t[alerted] >= 12.5)) if alerted.any() else math.nan
    return out


def approach_class(deg: float) -> str:
    """Relative heading at CPA folded to 0-180: head-on >= 135, crossing 45-135, overtaking < 45."""
    a = abs(((deg + 180.0) % 360.0) - 180.0)
    return "head-on" if a >= 135 else ("crossing" if a >= 45 else "overtaking")


def closing_class(v: float) -> str:
    for hi in (50, 100, 150):
        if v < hi:
            return f"<{hi} m/s"
    return ">=150 m/s"

def bearing_class(deg: float) -> str:
    """|bearing| of the intruder 12.5 s before CPA: one 51-degree camera's field (25.5), three's
    (76.5), beyond."""
    a = abs(deg)
    return "<=25.5 deg" if a <= 25.5 else ("25.5-76.5 deg" if a <= 76.5 else (">76.5 deg" if a == a else "n/a"))


BREAKDOWNS = {
    "approach": lambda r: approach_class(_f(r["approach_deg"])),
    "bearing at CPA-12.5 s": lambda r: bearing_class(_f(r.get("bearing_12s_deg", math.nan))),
    "closing": lambda r: closing_class(_f(r["closing_mps"])),
    "layer": lambda r: f"L{int(_f(r['layer']))}",
    "category": lambda r: str(r["category"]),
}


def breakdown(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """:func:`model_summary` of the rows of each class of each breakdown."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, key in BREAKDOWNS.items():
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault(key(r), []).append(r)
        out[name] = {g: model_summary(v) for g, v in sorted(groups.items())}
    return out


def format_model_table(summary: dict[str, Any], parts: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table: the batch, then every breakdown class."""
    head = ("| class | N | NMAC w/o | NMAC with | risk ratio (95 %) | LoWC w/o | LoWC with | LoWC ratio (95 %) "
            "| induced | alerted | alert >= 12.5 s |")
    lines = [head, "|" + "---|" * 11]

    def row(label: str, s: dict[str, Any]) -> str:
        def rr(k: str) -> str:
            v, ci = s[k], s[k + "_ci"]
            return "n/a" if not math.isfinite(v) else f"{v:.3f} ({ci[0]:.3f}-{ci[1]:.3f})"

        ab = s["alert_before_pilot_response"]
        return (f"| {label} | {s['encounters']} | {s['nmac_without_count']} | {s['nmac_with_count']} | "
                f"{rr('risk_ratio')} | {s['lowc_without_count']} | {s['lowc_with_count']} | {rr('lowc_ratio')} | "
                f"{s['induced_nmac']} | {s['alerted_fraction']:.2f} | {'-' if ab != ab else f'{ab:.2f}'} |")

    lines.append(row("all", summary))
    for name, groups in parts.items():
        for g, s in groups.items():
            lines.append(row(f"{name}: {g}", s))
    return "\n".join(lines)


def agreement(rows: Sequence[dict[str, Any]], ref: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-encounter agreement of two tables of the same encounters (e.g. fast against full).

    For each outcome (NMAC with, LoWC with, alerted): the 2x2 counts (this run's outcome
    against the reference's) over the encounters both tables hold, and the fraction equal.
    """
    a = {int(r["index"]): r for r in rows}
    b = {int(r["index"]): r for r in ref}
    common = sorted(set(a) & set(b))
    out: dict[str, Any] = {"encounters": len(common)}
    for key, get in (("nmac_with", lambda r: _b(r["nmac_with"])), ("lowc_with", lambda r: _b(r["lowc_with"])),
                     ("alerted", lambda r: math.isfinite(_f(r["tcpa_at_first_cmd_s"])))):
        t = np.zeros((2, 2), int)
        for i in common:
            t[int(get(a[i])), int(get(b[i]))] += 1
        out[key] = {"this_yes_ref_yes": int(t[1, 1]), "this_yes_ref_no": int(t[1, 0]),
                    "this_no_ref_yes": int(t[0, 1]), "this_no_ref_no": int(t[0, 0]),
                    "agree": float(np.trace(t) / len(common)) if common else math.nan}
    dt = [_f(a[i]["tcpa_at_first_cmd_s"]) - _f(b[i]["tcpa_at_first_cmd_s"]) for i in common]
    dt = [x for x in dt if math.isfinite(x)]
    out["alert_time_diff_s"] = {"median": float(np.median(dt)) if dt else math.nan, "n": len(dt)}
    return out
