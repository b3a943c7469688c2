"""Plots of closed-loop batches: miss-distance CDFs and top views of encounters."""

from __future__ import annotations

import numpy as np

from .closedloop_flight import EncounterRun
from .closedloop_metrics import NMAC_H_M, NMAC_V_M

def plot_miss_distances(results: dict[str, list[tuple[EncounterRun, EncounterRun]]], path: str) -> None:
    """Empirical CDFs of the horizontal and vertical miss distance, with and without."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6.5), squeeze=False)
    for j, name in enumerate(names):
        pairs = results[name]
        for i, (attr, lim, lab) in enumerate((("miss_h_m", NMAC_H_M, "horizontal"), ("miss_v_m", NMAC_V_M, "vertical"))):
            ax = axes[i, j]
            for k, (label, style) in enumerate((("without", "--"), ("with", "-"))):
                v = np.sort([getattr(p[k].sep, attr) for p in pairs])
                if v.size:
                    ax.step(v, np.arange(1, v.size + 1) / v.size, style, where="post", label=f"{label} avoidance")
            ax.axvline(lim, color="r", lw=0.8, label=f"NMAC {lab} ({lim:.0f} m)")
            ax.set_xlabel(f"{lab} miss at CPA (m)")
            ax.set_ylabel("fraction of encounters")
            ax.set_title(f"{name} (N={len(pairs)})", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(results: dict[str, list[tuple[EncounterRun, EncounterRun]]], path: str, per_set: int = 3) -> None:
    """Top views (east right, north up) of a few encounters: own-ship with and without, intruder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(len(names), per_set, figsize=(4.0 * per_set, 3.8 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        for j in range(per_set):
            ax = axes[i, j]
            if j >= len(results[name]):
                ax.axis("off")
                continue
            wo, wi = results[name][j]
            ax.plot(wo.own[:, 1], wo.own[:, 0], "k--", lw=1, label="own, no avoidance")
            ax.plot(wi.own[:, 1], wi.own[:, 0], "b-", lw=1.5, label="own, with avoidance")
            ax.plot(wi.intr[:, 1], wi.intr[:, 0], "r-", lw=1, label="intruder")
            if wi.active.any():
                k = int(np.argmax(wi.active))
                ax.plot(wi.own[k, 1], wi.own[k, 0], "bo", ms=4, label="first command")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{name} #{wi.spec.index}: hmd {wi.sep.miss_h_m:.0f} m / vmd {wi.sep.miss_v_m:.0f} m\n"
                         f"(without: {wo.sep.miss_h_m:.0f} / {wo.sep.miss_v_m:.0f} m)", fontsize=8)
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)




def plot_model_rows(rows: list[dict], path: str, title: str = "") -> None:
    """Model batch: CDFs of the horizontal and vertical miss with and without avoidance, and the
    time to CPA at the first command against the 12.5 s pilot response."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def col(k: str) -> np.ndarray:
        v = []
        for r in rows:
            try:
                v.append(float(r[k]))
            except (TypeError, ValueError):
                v.append(np.nan)
        return np.asarray(v)

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (k, lim, lab) in zip(axes[:2], (("miss_h", NMAC_H_M, "horizontal"), ("miss_v", NMAC_V_M, "vertical"))):
        for which, style in (("without", "--"), ("with", "-")):
            v = np.sort(col(f"{k}_{which}_m"))
            ax.step(v, np.arange(1, v.size + 1) / max(v.size, 1), style, where="post", label=f"{which} avoidance")
        ax.axvline(lim, color="r", lw=0.8, label=f"NMAC {lab} ({lim:.0f} m)")
        ax.set_xlabel(f"{lab} miss at CPA (m)")
        ax.set_ylabel("fraction of encounters")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    t = col("tcpa_at_first_cmd_s")
    t = t[np.isfinite(t)]
    axes[2].hist(t, bins=20, color="C0")
    axes[2].axvline(12.5, color="r", lw=0.8, label="12.5 s pilot response")
    axes[2].set_xlabel("time to CPA at the first command (s)")
    axes[2].set_ylabel("encounters")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"{title} (N={len(rows)})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
