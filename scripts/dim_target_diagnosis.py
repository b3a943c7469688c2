"""Per-frame diagnosis of a dim point target in the clutter-aware chain (docs/clutter.md, "Dim point targets").

    PYTHONPATH=src python scripts/dim_target_diagnosis.py --cover 0 --jitter 1 --seed 11 [--size 1023x767]
        [--set tbd.measurement.matched_px=0.7]

Runs one head-on flight (16 s, SNR 2.5 unless --snr) through the ``after`` chain of
``saa clutter-study`` and prints, over the frames after the 2 s warm-up: the target's position in
the reference frame (frame-to-frame step; residual about a 15-frame quadratic fit), the stabiliser's
methods and re-basings, the standardised peak of the filter input near the target, the tile
statistic ``gamma`` and ``ln N`` of the tile holding it (the stronger tiling), the belief within
2 px of it, and the same split by the target's raw pixel phase (0: pixel centre, 1: corner).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from saa.cli.clutter import _chains
from saa.cli.sets import parse_sets
from saa.pipeline.pipeline import Pipeline
from saa.sim import Simulator, make_scenario
from saa.tbd.local import positive_scale


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cover", type=float, default=0.0)
    ap.add_argument("--jitter", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--snr", type=float, default=2.5)
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    scn = make_scenario("head-on", clouds=a.cover, jitter_px=a.jitter, duration_s=16, width=w, height=h, snr=a.snr)
    sim = Simulator(scn, seed=a.seed)
    pipe = Pipeline(_chains(False, parse_sets(a.set))["after"], sim.camera)
    seen: dict = {}
    inner = pipe._filter

    def spy(front):                                    # the filter's input, kept for the diagnosis
        seen["Y"] = front.Y.copy()
        return inner(front)

    pipe._filter = spy
    rows = []
    for frame, truth in sim.frames():
        r = pipe.step(frame)
        vis = [t for t in truth if t.visible and math.isfinite(t.x)]
        if not vis:
            continue
        t = vis[0]
        ref = r.transform.to_ref(np.array([[t.x, t.y]]))[0]
        Y = seen["Y"]
        m, s = positive_scale(Y, stride_px=2)
        xi, yi = round(ref[0]), round(ref[1])
        z = (float(Y[max(yi - 3, 0):yi + 4, max(xi - 3, 0):xi + 4].max()) - m) / s
        gam, ln, mass = -math.inf, math.nan, math.nan
        for g in pipe.tbd.grids:
            cx, cy = ref[0] + g.off, ref[1] + g.off
            ty, tx = int(cy // g.tile), int(cx // g.tile)
            if g.gamma[0, ty, tx] > gam:
                gam, ln = float(g.gamma[0, ty, tx]), float(g.log_norm[0, ty, tx])
                u = g.u[0][ty * g.tile:(ty + 1) * g.tile, tx * g.tile:(tx + 1) * g.tile]
                ly, lx = round(cy) - ty * g.tile, round(cx) - tx * g.tile
                mass = float(u[max(ly - 2, 0):ly + 3, max(lx - 2, 0):lx + 3].sum())
        rows.append((frame.index, *ref, t.x, t.y, z, gam, ln, mass, r.transform.rebase is not None, r.transform.method))
    k = np.array([r[0] for r in rows], float)
    ref = np.array([r[1:3] for r in rows])
    res = []
    for i in range(len(ref)):
        a0, b0 = max(0, i - 7), min(len(ref), i + 8)
        res.append([ref[i, j] - np.polyval(np.polyfit(k[a0:b0], ref[a0:b0, j], 2), k[i]) for j in (0, 1)])
    step = np.abs(np.diff(ref, axis=0))
    print(f"cover {a.cover} jitter {a.jitter} seed {a.seed} size {a.size}: {len(rows)} frames, "
          f"methods {sorted({r[-1] for r in rows})}, re-basings {sum(r[-2] for r in rows)}")
    print(f"  reference position: step median {np.median(step):.2f} px, p90 {np.percentile(step, 90):.2f} px; "
          f"residual RMS {np.std(res):.2f} px")
    after = slice(int(2 * scn.fps), None)
    cols = {"z peak": 5, "gamma": 6, "ln N": 7, "belief <= 2 px": 8}
    for name, c in cols.items():
        v = np.array([r[c] for r in rows[after]], float)
        print(f"  {name:15s} mean {v.mean():6.2f}  median {np.median(v):6.2f}  p10 {np.percentile(v, 10):6.2f}")
    gam = np.array([r[6] for r in rows[after]])
    print(f"  share of frames gamma > 4: {np.mean(gam > 4):.2f}, > 3: {np.mean(gam > 3):.2f}")
    raw = np.array([r[3:5] for r in rows])
    phase = np.abs(raw - np.round(raw)).sum(1)
    ln = np.array([r[7] for r in rows])
    for lo, hi in ((0, 0.35), (0.35, 0.65), (0.65, 1.01)):
        sel = (phase >= lo) & (phase < hi)
        if sel.any():
            print(f"  raw pixel phase {lo:.2f}-{hi:.2f}: {sel.sum():3d} frames, mean ln N {ln[sel].mean():.2f}")


if __name__ == "__main__":
    main()
