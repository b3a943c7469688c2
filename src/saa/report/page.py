"""The one-page report of a run: ``report.png`` and ``report.html``.

Panels: the test statistic over time with the threshold, declarations and
(where truth exists) truth-visible frames with detection and miss markers;
bearing and elevation over time per track (truth overlaid); the alert timeline
and the heading command.
"""

from __future__ import annotations

import base64
import csv
import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import AtomicFile
from ..io.table import read_json_object


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV as arrays (numbers where possible, else strings)."""
    if not path.is_file():
        return {}
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for j, h in enumerate(header):
        col = [r[j] if j < len(r) else "" for r in body]
        try:
            out[h] = np.array([float(c) if c != "" else math.nan for c in col])
        except ValueError:
            out[h] = np.array(col, dtype=object)
    return out


def _threshold(run: dict[str, Any]) -> float:
    cfg = run.get("config", {})
    thr = cfg.get("detect", {}).get("threshold")
    if thr is None:
        from ..tbd.base import FILTERS

        spec = FILTERS.builtin.get(cfg.get("tbd", {}).get("filter", "bank"))
        thr = math.nan if spec is None or spec.threshold is None else spec.threshold
    return float(thr)


def make_report(out: str | Path, truth: str | Path | None = None, *, gate_px: float = 5.0) -> list[str]:
    """Draw the report for results folder ``out``; returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    run = read_json_object(out / "run.json") if (out / "run.json").is_file() else {}
    fr = _read_csv(out / "frames.csv")
    det = _read_csv(out / "detections.csv")
    trk = _read_csv(out / "tracks.csv")
    alr = _read_csv(out / "alerts.csv")
    cmd = _read_csv(out / "commands.csv")
    tru: dict[str, np.ndarray] = {}
    if truth is not None:
        p = Path(truth)
        tru = _read_csv(p / "truth.csv" if p.is_dir() else p)

    fig, axes = plt.subplots(4, 1, figsize=(11, 12), sharex=True, constrained_layout=True)
    summary_rows = _statistic_panel(axes[0], run, fr, det, tru, gate_px, out)
    _angle_panels(axes[1:3], trk, tru)
    summary_rows += _alert_panel(axes[3], alr, cmd)
    with AtomicFile(out / "report.png", "wb") as f:
        fig.savefig(f, format="png", dpi=90)
    plt.close(fig)
    _write_page(out, run, summary_rows)
    return ["report.png", "report.html"]


def _statistic_panel(ax: Any, run: dict[str, Any], fr: dict[str, np.ndarray], det: dict[str, np.ndarray],
                     tru: dict[str, np.ndarray], gate_px: float, out: Path) -> list[tuple[str, str]]:
    """The test statistic, threshold, declarations and truth frames detected / missed; the
    summary rows they give."""
    thr = _threshold(run)
    t = fr.get("time_s", np.zeros(0))
    ax.plot(t, fr.get("statistic", np.zeros(0)), lw=1, color="C0", label="test statistic $\\gamma_k$")
    if math.isfinite(thr):
        ax.axhline(thr, color="k", ls="--", lw=0.8, label=f"threshold {thr:.3g}")
    summary_rows: list[tuple[str, str]] = [("frames", str(run.get("frames", len(t)))),
                                           ("end-to-end fps", f"{run.get('fps_end_to_end', math.nan):.1f}"),
                                           ("filter", str(run.get("config", {}).get("tbd", {}).get("filter", "?")))]
    if len(det.get("frame", [])):
        dt = det["time_s"]
        ax.plot(dt, det["statistic"], "v", ms=3, color="C3", label="declared")
        summary_rows.append(("first declaration", f"frame {int(det['frame'][0])}, t={dt[0]:.2f} s"))
    if tru and len(tru.get("frame", [])):
        vis = np.isfinite(tru["x"]) & (tru.get("visible", np.ones(len(tru["x"]))) > 0)
        dmap: dict[int, list[tuple[float, float]]] = {}
        for f_, x_, y_ in zip(det.get("frame", []), det.get("x", []), det.get("y", [])):
            dmap.setdefault(int(f_), []).append((x_, y_))
        hit, miss = [], []
        for f_, x_, y_ in zip(tru["frame"][vis].astype(int), tru["x"][vis], tru["y"][vis]):
            ok = any(math.hypot(x_ - a, y_ - b) <= gate_px for a, b in dmap.get(f_, []))
            (hit if ok else miss).append(f_)
        fps = float(run.get("fps_source", 15.0) or 15.0)
        ymin = ax.get_ylim()[0]
        ax.plot(np.array(hit) / fps, np.full(len(hit), ymin), "|", color="C2", ms=8, label="truth: detected")
        ax.plot(np.array(miss) / fps, np.full(len(miss), ymin), "|", color="C1", ms=8, label="truth: missed")
        summary_rows.append(("truth frames detected", f"{len(hit)}/{len(hit) + len(miss)} (gate {gate_px:g} px)"))
        if "range_m" in tru and len(det.get("frame", [])):
            first = int(det["frame"][0])
            r0 = tru["range_m"][tru["frame"] == first]
            if len(r0):
                summary_rows.append(("range at first declaration", f"{np.nanmin(r0):.0f} m"))
    ax.set_ylabel("statistic")
    ax.legend(loc="upper left", fontsize=8, ncol=3)
    ax.set_title(f"saa run: {run.get('source', out)}")
    return summary_rows


def _angle_panels(axes: Any, trk: dict[str, np.ndarray], tru: dict[str, np.ndarray]) -> None:
    """Bearing and elevation over time per track, truth overlaid."""
    for ax, col, tcol, name in ((axes[0], "bearing_deg", "bearing_deg", "bearing (deg)"),
                                (axes[1], "elevation_deg", "elevation_deg", "elevation (deg)")):
        if len(trk.get("track_id", [])):
            for tid in np.unique(trk["track_id"]).astype(int):
                m = trk["track_id"] == tid
                ax.plot(trk["time_s"][m], trk[col][m], ".", ms=2, label=f"track {tid}")
        if tru and tcol in tru:
            for tid in np.unique(tru["target_id"]).astype(int):
                m = tru["target_id"] == tid
                ax.plot(tru["time_s"][m], tru[tcol][m], "-", color="k", lw=0.7, alpha=0.6,
                        label="truth" if tid == np.unique(tru["target_id"])[0] else None)
        ax.set_ylabel(name)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=7, ncol=6)


def _alert_panel(ax: Any, alr: dict[str, np.ndarray], cmd: dict[str, np.ndarray]) -> list[tuple[str, str]]:
    """The alert levels per track and the heading command; the summary rows they give."""
    rows: list[tuple[str, str]] = []
    lv = {"none": 0, "advisory": 1, "warning": 2}
    if len(alr.get("track_id", [])):
        for tid in np.unique(alr["track_id"]).astype(int):
            m = alr["track_id"] == tid
            ax.step(alr["time_s"][m], [lv.get(str(v), 0) for v in alr["level"][m]], where="post", label=f"alert track {tid}")
        warn = alr["level"] == "warning"
        if warn.any():
            rows.append(("first warning", f"t={alr['time_s'][warn][0]:.2f} s (track {int(alr['track_id'][warn][0])})"))
    ax.set_yticks([0, 1, 2], ["none", "advisory", "warning"])
    ax.set_ylabel("alert level")
    if len(cmd.get("time_s", [])):
        ax2 = ax.twinx()
        ax2.plot(cmd["time_s"], cmd["heading_cmd_deg"], color="C3", lw=1, label="heading command")
        ax2.set_ylabel("heading cmd (deg)", color="C3")
        act = cmd["active"] > 0
        if act.any():
            rows.append(("first command", f"t={cmd['time_s'][act][0]:.2f} s, {cmd['heading_cmd_deg'][act][0]:+.1f} deg"))
    ax.set_xlabel("time (s)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=7)
    return rows


def _write_page(out: Path, run: dict[str, Any], summary_rows: list[tuple[str, str]]) -> None:
    """``report.html``: the summary rows, the stage timings and ``report.png`` inlined."""
    png = base64.b64encode((out / "report.png").read_bytes()).decode()
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in summary_rows)
    timings = run.get("timings", {})
    trows = "".join(f"<tr><th>{html.escape(k)}</th><td>{v.get('ms_per_frame', math.nan):.3f} ms</td></tr>"
                    for k, v in timings.items())
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>saa report</title>"
            f"<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}th{{text-align:left;padding-right:1em}}</style>"
            f"</head><body><h1>saa run report</h1><table>{rows}</table><h2>Stage timings</h2><table>{trows}</table>"
            f"<img src='data:image/png;base64,{png}' style='width:100%'></body></html>")
    with AtomicFile(out / "report.html") as f:
        f.write(page)
