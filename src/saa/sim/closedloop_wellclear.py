"""Why well clear is lost: the time an escape has, and what the own-ship can do in it.

Well clear (small UAS, ASTM F3442) is lost when at some instant the horizontal
separation is under 2000 ft (609.6 m) AND the vertical under 250 ft (76.2 m). For an
encounter with an NMAC risk the open loop enters the 609.6 m horizontal cylinder
``t_in ~ sqrt(609.6^2 - hmd^2) / v_h`` before CPA, so an escape has the time from its
first command to that entry, ``T = t_alert - t_in`` (both before CPA), to build either
the vertical separation or the horizontal one.

Vertical: from level flight, a climb-rate command ``w`` followed through the own-ship's
first-order lag ``tau`` (:class:`saa.sim.ownship.OwnShip`) gains::

    dz(T) = w (T - tau (1 - exp(-T / tau)))

and must reach ``76.2 m - |dz_0|`` in the right sense (``dz_0`` the open loop's vertical
separation at the entry): :func:`climb_gain_m`, :func:`vertical_feasible`.

Horizontal and combined: :func:`best_manoeuvre` flies the point-mass own-ship from the
first command with each fixed command of a grid (heading offset ±30..±120 deg, climb
±w or level) against the true intruder path and keeps whether any keeps well clear: a
bound on what any escape started then could do with these limits (bank 30 deg, 4 m/s).

``python -m saa.sim.closedloop_wellclear OUT [--n N] [--grid]`` reads a
``saa closedloop --model ...`` output folder (``options.json``, ``table.csv``) and prints
the table by closing speed (:func:`budget_table`).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.types import Command
from .closedloop_metrics import WELL_CLEAR_H_M, WELL_CLEAR_V_M

CLOSING_BINS_MPS = ((0.0, 50.0), (50.0, 100.0), (100.0, 150.0), (150.0, math.inf))
GRID_HEADING_DEG = (30.0, 60.0, 90.0, 120.0, -30.0, -60.0, -90.0, -120.0, 0.0)
GRID_CLIMB_SIGNS = (1.0, -1.0, 0.0)


def climb_gain_m(t_s: float | np.ndarray, rate_mps: float, tau_s: float) -> np.ndarray:
    """Altitude gained ``t_s`` after a climb-rate step ``rate_mps`` through a first-order lag
    ``tau_s`` from level flight: ``w (t - tau (1 - exp(-t / tau)))`` (0 for ``t <= 0``)."""
    t = np.maximum(np.asarray(t_s, float), 0.0)
    return rate_mps * (t - tau_s * (1.0 - np.exp(-t / tau_s)))


def vertical_feasible(t_avail_s: float, dz0_m: float, rate_mps: float, tau_s: float) -> bool:
    """Whether a climb or descent (the sense away from the intruder) started ``t_avail_s``
    before the entry into the horizontal cylinder reaches 76.2 m of vertical separation
    there, from the open loop's ``|dz0_m|``."""
    return bool(abs(dz0_m) + float(climb_gain_m(t_avail_s, rate_mps, tau_s)) >= WELL_CLEAR_V_M)


def open_loop_entry(t: np.ndarray, own: np.ndarray, intr: np.ndarray) -> tuple[float, float]:
    """``(time, dz)`` of the open loop's first frame inside the horizontal well-clear radius
    (``dz`` intruder above own-ship, m); ``(nan, nan)`` when it never enters."""
    d = intr - own
    inside = np.hypot(d[:, 0], d[:, 1]) < WELL_CLEAR_H_M
    if not inside.any():
        return math.nan, math.nan
    k = int(np.argmax(inside))
    return float(t[k]), float(-d[k, 2])


def best_manoeuvre(enc: Any, spec: Any, t_cmd_s: float, climb_mps: float = 4.0,
                   headings_deg: Sequence[float] = GRID_HEADING_DEG) -> dict[str, bool]:
    """Per fixed command ``'heading/climb'`` of the grid flown from ``t_cmd_s`` (point mass,
    true intruder path) in the sampled encounter ``enc`` (its ``spec``,
    :func:`saa.sim.closedloop_model.sampled`): whether it keeps well clear."""
    from .closedloop_flight import World, fly
    from .closedloop_model import make_ship

    scn = spec.scenario
    out: dict[str, bool] = {}
    for hd, s in itertools.product(headings_deg, GRID_CLIMB_SIGNS):
        if hd == 0.0 and s == 0.0:
            continue
        cmd = Command(active=True, heading_cmd_deg=hd, climb_cmd_mps=s * climb_mps, track_id=1, gamma=0.0,
                      waypoint_bearing_deg=hd, reason="fixed")

        def perceive(t: float, k: int, world: Any, cmd: Command = cmd) -> Command | None:
            return cmd if t >= t_cmd_s - 1e-9 else None

        run = fly(spec, perceive, World(scn, [enc.trajectory()], make_ship(enc, "pointmass")))  # type: ignore[arg-type]
        out[f"{hd:+.0f}/{s * climb_mps:+.0f}"] = not run.sep.lowc
    return out


def encounter_budget(opts: Any, row: dict[str, str], *, grid: bool, climb_mps: float = 4.0,
                     tau_s: float = 1.5) -> dict[str, Any]:
    """One encounter's well-clear budget from its ``table.csv`` row."""
    from .closedloop_model import sampled, straight_open_loop

    i = int(row["index"])
    enc, spec = sampled(opts, i)
    ol = straight_open_loop(spec, enc)
    t_in, dz0 = open_loop_entry(ol.t, ol.own, ol.intr)
    t_cmd = float(row["t_first_cmd_s"]) if row.get("t_first_cmd_s") else math.nan
    t_avail = t_in - t_cmd
    b: dict[str, Any] = {
        "index": i, "closing_mps": float(row["closing_mps"]), "lowc_with": row["lowc_with"] == "True",
        "alerted": math.isfinite(t_cmd), "entry_before_cpa_s": enc.t_cpa_s - t_in, "t_avail_s": t_avail,
        "dz_entry_m": dz0,
        "vertical_ok": math.isfinite(t_avail) and vertical_feasible(t_avail, dz0, climb_mps, tau_s),
        "vertical_ok_x2": math.isfinite(t_avail) and vertical_feasible(t_avail, dz0, 2 * climb_mps, tau_s),
    }
    if grid:
        ok = best_manoeuvre(enc, spec, t_cmd, climb_mps) if math.isfinite(t_cmd) else {}
        b["grid_ok"] = any(ok.values())
        b["grid_ok_vertical_only"] = any(v for k, v in ok.items() if k.startswith("+0/"))
    return b


def budget_table(budgets: Sequence[dict[str, Any]]) -> str:
    """Markdown table of the budgets by closing speed (fractions of the encounters)."""
    grid = bool(budgets) and "grid_ok" in budgets[0]
    head = ["closing", "N", "LoWC with", "alerted", "median alert to entry (s)", "median entry before CPA (s)",
            "vertical 4 m/s could", "vertical 8 m/s could"]
    if grid:
        head += ["any fixed escape could", "LoWC bound (fixed escapes)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for lo, hi in CLOSING_BINS_MPS + ((0.0, math.inf),):
        sel = [b for b in budgets if lo <= b["closing_mps"] < hi]
        if not sel:
            continue
        name = "all" if (lo, hi) == (0.0, math.inf) else (f">= {lo:.0f} m/s" if hi == math.inf else f"{lo:.0f}-{hi:.0f} m/s")
        ta = [b["t_avail_s"] for b in sel if math.isfinite(b["t_avail_s"])]
        cells = [name, str(len(sel)), f"{np.mean([b['lowc_with'] for b in sel]):.2f}",
                 f"{np.mean([b['alerted'] for b in sel]):.2f}", f"{np.median(ta):.1f}" if ta else "-",
                 f"{np.nanmedian([b['entry_before_cpa_s'] for b in sel]):.1f}",
                 f"{np.mean([b['vertical_ok'] for b in sel]):.2f}", f"{np.mean([b['vertical_ok_x2'] for b in sel]):.2f}"]
        if grid:
            could = np.mean([b["grid_ok"] for b in sel])
            cells += [f"{could:.2f}", f"{1 - could:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from .closedloop_model import BatchOptions

    p = argparse.ArgumentParser(prog="python -m saa.sim.closedloop_wellclear", description=__doc__.split("\n")[0])
    p.add_argument("out", help="a saa closedloop --model output folder")
    p.add_argument("--n", type=int, default=None, help="first N encounters only")
    p.add_argument("--grid", action="store_true", help="fly the fixed-escape grid (about 0.3 s per encounter)")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        meta = json.loads((out / "options.json").read_text())
        with open(out / "table.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, ValueError) as e:
        print(f"closedloop_wellclear: {out}: cannot read the run ({e})", file=sys.stderr)
        return 2
    opts = BatchOptions(**{k: v for k, v in meta.items() if k in BatchOptions.__dataclass_fields__})
    rows = rows[: args.n] if args.n else rows
    budgets = [encounter_budget(opts, r, grid=args.grid) for r in rows]
    print(budget_table(budgets))
    return 0


if __name__ == "__main__":
    sys.exit(main())
