"""Operating-curve plots (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io.atomic import AtomicFile  # noqa: E402
from .curves import SweepCounts  # noqa: E402


def _save(fig: "plt.Figure", path: str | Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    with AtomicFile(path, "wb") as f:
        f.write(buf.getvalue())


def _fa_axis(ax: "plt.Axes", curves: Mapping[str, SweepCounts]) -> float:
    """Log x axis for false alarms per hour; zero drawn at a floor one decade below the
    smallest non-zero value (one false alarm in the pooled exposure)."""
    hours = [c.hours for c in curves.values() if c.hours > 0]
    floor = 0.5 / max(hours) if hours else 1.0
    ax.set_xscale("log")
    ax.set_xlabel(f"false alarms per hour (0 drawn at {floor:.3g})")
    ax.grid(True, which="both", alpha=0.3)
    return floor


def plot_roc(curves: Mapping[str, SweepCounts], path: str | Path, *, title: str = "") -> None:
    """Detection probability against false alarms per hour, one line per label."""
    fig, ax = plt.subplots(figsize=(6, 4.2))
    floor = _fa_axis(ax, curves)
    for label, c in curves.items():
        if not c.n_truth:
            continue
        ax.plot(np.maximum(c.fa_per_hour, floor), c.pd, marker=".", ms=3, label=label)
    ax.set_ylabel("detection probability (target-frames)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title or "ROC over the detection threshold")
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_declaration(curves: Mapping[str, SweepCounts], path: str | Path, *, title: str = "") -> None:
    """Mean declaration range (undeclared = 0 m) against false alarms per hour."""
    fig, ax = plt.subplots(figsize=(6, 4.2))
    floor = _fa_axis(ax, curves)
    for label, c in curves.items():
        if c.decl_range_m.shape[0] == 0:
            continue
        ax.plot(np.maximum(c.fa_per_hour, floor), c.mean_decl_range_m, marker=".", ms=3, label=label)
    ax.set_ylabel("mean declaration range (m; undeclared = 0)")
    ax.set_title(title or "Declaration range over the detection threshold")
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_bars(
    labels: list[str], series: Mapping[str, tuple[list[float], list[float], list[float]]],
    path: str | Path, *, ylabel: str, title: str = "",
) -> None:
    """Grouped bars with error bars: ``series[name] = (values, lo, hi)`` per label."""
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(labels) * max(1, len(series)) / 2), 4.2))
    x = np.arange(len(labels))
    w = 0.8 / max(1, len(series))
    for i, (name, (v, lo, hi)) in enumerate(series.items()):
        v, lo, hi = (np.asarray(a, dtype=float) for a in (v, lo, hi))
        err = np.vstack([np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)])
        err = np.nan_to_num(err)
        ax.bar(x + (i - (len(series) - 1) / 2) * w, np.nan_to_num(v), w, yerr=err, capsize=2, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)
