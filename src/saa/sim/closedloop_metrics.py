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
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ..eval.stats import wilson

if TYPE_CHECKING:
    from .closedloop_flight import EncounterRun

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


def summarise(pairs: Sequence[tuple[EncounterRun, EncounterRun]]) -> dict[str, Any]:
    """Rates, risk ratio and distributions of a list of (without, with) runs.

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

