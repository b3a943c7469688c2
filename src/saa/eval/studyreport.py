"""Tables, plots and the chapter's claims from a finished study (:mod:`saa.eval.study`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import AtomicFile, write_csv
from .study import (
    CellResult,
    StudyConfig,
    cell_row,
    drop_difference,
    jitter_drop,
    operating_index,
    paired_pd_difference,
    pd_index,
)
from .stats import poisson_rate

TABLE_COLUMNS = (
    "filter", "snr", "snr_db", "clouds", "jitter_px", "flights_present", "flights_free", "frames", "hours",
    "pd_default", "pd_default_lo", "pd_default_hi", "fa_h_default", "fa_h_default_lo", "fa_h_default_hi",
    "fa_h_free_default", "fa_h_free_default_lo", "fa_h_free_default_hi",
    "thr_matched_fa", "fa_pf_matched", "pd_matched_fa", "pd_matched_fa_lo", "pd_matched_fa_hi",
    "pd_zero_fa", "pd_zero_fa_lo", "pd_zero_fa_hi", "decl_range_zero_fa_m",
    "fa_h_matched_pd", "fa_h_matched_pd_lo", "fa_h_matched_pd_hi",
    "targets", "declared", "decl_range_m", "tcpa_decl_median_s", "warning_ok",
    "edr", "edr_lo", "edr_hi", "encounters", "false_tracks", "hfar", "hfar_lo", "hfar_hi",
)


def _f(v: Any, p: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{p}f}" if abs(v) < 1e4 else f"{v:.3g}"
    return str(v)


def _ci(r: dict[str, Any], k: str, p: int = 2) -> str:
    return f"{_f(r[k], p)} [{_f(r[k + '_lo'], p)}, {_f(r[k + '_hi'], p)}]"


def markdown_table(rows: list[dict[str, Any]], cfg: StudyConfig) -> str:
    """The study table as markdown (the CSV has every column)."""
    head = ("| filter | SNR (dB) | clouds | jitter px | Pd at default thr. | FA/h at default thr. | "
            f"Pd at FA <= {cfg.fa_per_frame:g}/frame | Pd at 0 FA | FA/h at Pd {cfg.pd_match:g} | "
            "declared | mean decl. range m | EDR |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        lines.append(
            f"| {r['filter']} | {r['snr']:g} ({r['snr_db']:.1f}) | {r['clouds']:g} | {r['jitter_px']:g} | "
            f"{_ci(r, 'pd_default')} | {_ci(r, 'fa_h_default', 0)} | {_ci(r, 'pd_matched_fa')} | "
            f"{_ci(r, 'pd_zero_fa')} | {_ci(r, 'fa_h_matched_pd', 0)} | {r['declared']}/{r['targets']} | "
            f"{_f(r['decl_range_m'], 0)} | {_ci(r, 'edr')} |")
    return "\n".join(lines)


def write_table(rows: list[dict[str, Any]], cfg: StudyConfig, out: Path) -> None:
    write_csv(out / "study.csv", TABLE_COLUMNS, [[r[c] for c in TABLE_COLUMNS] for r in rows])
    with AtomicFile(out / "study.md") as f:
        f.write(markdown_table(rows, cfg) + "\n")


def _sel(cells: list[CellResult], **kw: Any) -> list[CellResult]:
    return [c for c in cells if all(getattr(c, k) == v for k, v in kw.items())]


def _verdict(lo: float, hi: float, pos: str, neg: str) -> str:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "not measurable"
    if lo > 0:
        return pos
    if hi < 0:
        return neg
    return "not resolved (interval contains 0)"


def claims(cfg: StudyConfig, cells: list[CellResult]) -> dict[str, Any]:
    """The chapter's three claims tested on the study's cells (pooled and per SNR)."""
    fpf = cfg.fa_per_frame
    out: dict[str, Any] = {"fa_per_frame": fpf, "pd_match": cfg.pd_match}
    groups: list[tuple[str, dict[str, Any]]] = [("all", {})] + [
        (f"clouds {c:g}, snr {s:g}", {"clouds": c, "snr": s}) for c in cfg.clouds for s in cfg.snr]
    if "bank" in cfg.filters and "hmm" in cfg.filters:
        c1 = {}
        for name, kw in groups:
            for zero, key in ((False, "matched"), (True, "zero_fa")):
                d = paired_pd_difference(_sel(cells, filter="bank", **kw), _sel(cells, filter="hmm", **kw),
                                         fa_per_frame=0.0 if zero else fpf)
                c1[f"{name} {key}"] = {"diff": d, "verdict": _verdict(d[1], d[2], "holds", "reversed")}
        out["bank_vs_hmm_pd"] = c1
    if "bank" in cfg.filters and "viterbi" in cfg.filters:
        c2 = {}
        for name, kw in groups:
            d = paired_pd_difference(_sel(cells, filter="bank", **kw), _sel(cells, filter="viterbi", **kw),
                                     fa_per_frame=fpf)
            fa = {}
            for f in ("bank", "viterbi"):
                n_fa, hours = 0, 0.0
                for c in _sel(cells, filter=f, **kw):
                    s = c.pooled_sweep()
                    i = pd_index(s, pd=cfg.pd_match)
                    n_fa += int(s.false_alarms[i]) if i >= 0 else 0
                    hours += s.hours
                    if i < 0:
                        n_fa = -10**9  # the filter never reaches the Pd in this cell
                fa[f] = poisson_rate(n_fa, hours) if n_fa >= 0 else (math.nan,) * 3
            bank, vit = fa["bank"], fa["viterbi"]
            if math.isfinite(bank[0]) and math.isfinite(vit[0]):
                v = "holds" if bank[2] < vit[1] else ("reversed" if vit[2] < bank[1] else "not resolved (intervals overlap)")
            else:
                v = "not measurable (a filter never reaches the matched Pd in some cell)"
            c2[name] = {"pd_diff_matched_fa": d, "pd_verdict": _verdict(d[1], d[2], "holds", "reversed"),
                        "fa_h_at_matched_pd": fa, "fa_verdict": v}
        out["bank_vs_viterbi"] = c2
    if len(cfg.jitter_px) >= 2:
        j0, j1 = min(cfg.jitter_px), max(cfg.jitter_px)
        c3: dict[str, Any] = {"jitter_lo": j0, "jitter_hi": j1, "drop": {}, "bank_minus": {}}
        for name, kw in groups:
            for f in cfg.filters:
                c3["drop"][f"{name} {f}"] = jitter_drop(_sel(cells, filter=f, jitter_px=j0, **kw),
                                                        _sel(cells, filter=f, jitter_px=j1, **kw), fa_per_frame=fpf)
            if "bank" in cfg.filters:
                for f in cfg.filters:
                    if f == "bank":
                        continue
                    d = drop_difference(_sel(cells, filter="bank", jitter_px=j0, **kw),
                                        _sel(cells, filter="bank", jitter_px=j1, **kw),
                                        _sel(cells, filter=f, jitter_px=j0, **kw),
                                        _sel(cells, filter=f, jitter_px=j1, **kw), fa_per_frame=fpf)
                    c3["bank_minus"][f"{name} vs {f}"] = {
                        "diff": d, "verdict": _verdict(d[1], d[2], "bank less sensitive (claim reversed)",
                                                       "bank more sensitive (claim holds)")}
        out["jitter"] = c3
    return out


def claims_markdown(c: dict[str, Any]) -> str:
    def iv(t: tuple[float, float, float], p: int = 3) -> str:
        return f"{t[0]:+.{p}f} [{t[1]:+.{p}f}, {t[2]:+.{p}f}]" if math.isfinite(t[0]) else "-"

    lines = []
    if "bank_vs_hmm_pd" in c:
        lines += ["**Claim 1: the HMM filter bank has a higher detection probability than a single HMM "
                  "filter at the same false-alarm rate.** Pd(bank) - Pd(hmm), paired bootstrap 95 % CI:", "",
                  "| cells | at matched FA | verdict | at zero FA | verdict |", "|---|---|---|---|---|"]
        for g in [k[:-8] for k in c["bank_vs_hmm_pd"] if k.endswith(" matched")]:
            m, z = c["bank_vs_hmm_pd"][f"{g} matched"], c["bank_vs_hmm_pd"][f"{g} zero_fa"]
            lines.append(f"| {g} | {iv(m['diff'])} | {m['verdict']} | {iv(z['diff'])} | {z['verdict']} |")
        lines.append("")
    if "bank_vs_viterbi" in c:
        lines += ["**Claim 2: the bank rejects false alarms better than the ad-hoc Viterbi filter.** "
                  f"Pd(bank) - Pd(viterbi) at matched FA, and false alarms per hour at matched Pd = {c['pd_match']:g}:",
                  "", "| cells | Pd diff at matched FA | verdict | FA/h bank | FA/h viterbi | verdict |",
                  "|---|---|---|---|---|---|"]
        for g, v in c["bank_vs_viterbi"].items():
            fb, fv = v["fa_h_at_matched_pd"]["bank"], v["fa_h_at_matched_pd"]["viterbi"]
            lines.append(f"| {g} | {iv(v['pd_diff_matched_fa'])} | {v['pd_verdict']} | "
                         f"{fb[0]:.0f} [{fb[1]:.0f}, {fb[2]:.0f}] | {fv[0]:.0f} [{fv[1]:.0f}, {fv[2]:.0f}] | "
                         f"{v['fa_verdict']} |")
        lines.append("")
    if "jitter" in c:
        j = c["jitter"]
        lines += [f"**Claim 3: the bank may be more sensitive to image jitter.** Pd change from "
                  f"{j['jitter_lo']:g} px to {j['jitter_hi']:g} px jitter at matched FA, per filter, and the bank's "
                  "change minus the other filter's (negative: the bank loses more):", "",
                  "| cells | filter | Pd change | bank minus this filter | verdict |", "|---|---|---|---|---|"]
        for k, d in j["drop"].items():
            g, f = k.rsplit(" ", 1)
            bm = j["bank_minus"].get(f"{g} vs {f}")
            lines.append(f"| {g} | {f} | {iv(d)} | {iv(bm['diff']) if bm else '-'} | {bm['verdict'] if bm else '-'} |")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots
def plots(cfg: StudyConfig, cells: list[CellResult], img: Path, prefix: str = "study") -> list[Path]:
    """ROC and declaration-range curves per cell, Pd vs SNR and vs jitter (clear sky),
    false alarms per hour on target-free skies vs clouds."""
    import matplotlib

    matplotlib.use("Agg")

    from .plots import plot_bars

    img.mkdir(parents=True, exist_ok=True)
    written = [_curves(cfg, cells, img / f"{prefix}_{what}.png", what, ylabel)
               for what, ylabel in (("roc", "Pd"), ("declaration", "mean decl. range m"))]
    c0, j0, s0 = min(cfg.clouds), min(cfg.jitter_px), max(cfg.snr)
    p = img / f"{prefix}_pd_vs_snr.png"
    plot_bars([f"SNR {s:g} ({20 * math.log10(s):.1f} dB)" for s in cfg.snr],
              _pd_series(cfg, cells, "snr", cfg.snr, clouds=c0, jitter_px=j0), p,
              ylabel=f"Pd at FA <= {cfg.fa_per_frame:g}/frame",
              title=f"Detectability vs SNR (clouds {c0:g}, jitter {j0:g} px)")
    written.append(p)
    p = img / f"{prefix}_pd_vs_jitter.png"
    plot_bars([f"jitter {j:g} px" for j in cfg.jitter_px],
              _pd_series(cfg, cells, "jitter_px", cfg.jitter_px, clouds=c0, snr=s0),
              p, ylabel=f"Pd at FA <= {cfg.fa_per_frame:g}/frame",
              title=f"Jitter sensitivity (clouds {c0:g}, SNR {s0:g})")
    written.append(p)
    p = img / f"{prefix}_fa_vs_clouds.png"
    plot_bars([f"clouds {c:g}" for c in cfg.clouds], _fa_series(cfg, cells), p,
              ylabel="false alarms per hour (target-free, default thr.)",
              title="False alarms on target-free skies at the default thresholds")
    written.append(p)
    return written


def _curves(cfg: StudyConfig, cells: list[CellResult], p: Path, what: str, ylabel: str) -> Path:
    """One figure of ROC (``what = "roc"``) or declaration-range curves, a panel per cell."""
    import matplotlib.pyplot as plt

    from .plots import _save

    combos = [(c, j) for c in cfg.clouds for j in cfg.jitter_px]
    fig, axes = plt.subplots(len(combos), len(cfg.snr), figsize=(3.6 * len(cfg.snr), 2.6 * len(combos)),
                             squeeze=False, sharey=True, sharex=True)
    for row, (cl, jit) in enumerate(combos):
        for col, snr in enumerate(cfg.snr):
            ax = axes[row][col]
            floor = 1.0
            for f in cfg.filters:
                cs = _sel(cells, filter=f, snr=snr, clouds=cl, jitter_px=jit)
                if not cs:
                    continue
                s = cs[0].pooled_sweep()
                floor = 0.5 / s.hours
                y = s.pd if what == "roc" else s.mean_decl_range_m
                ax.plot(np.maximum(s.fa_per_hour, floor), y, marker=".", ms=2, label=f)
            ax.set_xscale("log")
            ax.grid(True, which="both", alpha=0.3)
            ax.set_title(f"SNR {snr:g} ({20 * math.log10(snr):.0f} dB), clouds {cl:g}, jitter {jit:g}", fontsize=8)
            if col == 0:
                ax.set_ylabel(ylabel, fontsize=8)
            if row == len(combos) - 1:
                ax.set_xlabel(f"FA per hour (0 at {floor:.2g})", fontsize=8)
    axes[0][0].legend(fontsize=7)
    _save(fig, p)
    return p


def _pd_series(cfg: StudyConfig, cells: list[CellResult], group: str, values: tuple[float, ...],
               **fixed: float) -> dict[str, tuple[list[float], list[float], list[float]]]:
    """Per filter, Pd at the study's operating point and its interval for each value of ``group``."""
    series = {}
    for f in cfg.filters:
        v, lo, hi = [], [], []
        for x in values:
            cs = _sel(cells, filter=f, **{group: x}, **fixed)
            evs, hits = [], []
            for c in cs:
                i = operating_index(c.pooled_sweep(), fa_per_frame=cfg.fa_per_frame)
                evs += c.present
                hits += [i] * len(c.present)
            est = _pd_mixed(evs, hits)
            v.append(est[0]), lo.append(est[1]), hi.append(est[2])
        series[f] = (v, lo, hi)
    return series


def _fa_series(cfg: StudyConfig, cells: list[CellResult]) -> dict[str, tuple[list[float], list[float], list[float]]]:
    """Per filter, false alarms per hour on the target-free skies of each cloud cover."""
    series = {}
    for f in cfg.filters:
        v, lo, hi = [], [], []
        for cl in cfg.clouds:
            n_fa, hours = 0, 0.0
            for c in _sel(cells, filter=f, clouds=cl):
                n_fa += sum(e.frame.n_false_alarms for e in c.free)
                hours += sum(e.flight.hours for e in c.free)
            r = poisson_rate(n_fa, hours)
            v.append(r[0]), lo.append(r[1]), hi.append(r[2])
        series[f] = (v, lo, hi)
    return series


def _pd_mixed(evs: list[Any], idx: list[int], n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Pooled Pd where each flight has its own sweep index; bootstrap over flights."""
    if not evs:
        return (math.nan,) * 3
    h = np.array([e.sweep.hits[i] for e, i in zip(evs, idx)], float)
    n = np.array([e.sweep.n_truth for e in evs], float)
    if n.sum() == 0:
        return (math.nan,) * 3
    rng = np.random.default_rng(seed)
    b = rng.integers(0, len(n), (n_boot, len(n)))
    boots = h[b].sum(1) / np.maximum(n[b].sum(1), 1)
    return (float(h.sum() / n.sum()), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975)))


def rows(cfg: StudyConfig, cells: list[CellResult]) -> list[dict[str, Any]]:
    return [cell_row(cfg, c) for c in cells]


__all__ = ["claims", "claims_markdown", "markdown_table", "plots", "rows", "write_table"]
