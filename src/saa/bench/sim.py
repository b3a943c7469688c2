"""Simulator rendering speed at 1024x768 (``saa bench --only sim``).

Times one :meth:`saa.sim.Simulator.step` (geometry, sky warp, target, noise,
quantisation; no disk) per scenario, after the once-per-flight sky set-up, and
the set-up itself.
"""

from __future__ import annotations

import time

from . import BenchRow, time_ms


def run(quick: bool) -> list[BenchRow]:
    from ..sim import Simulator, make_scenario

    rows = []
    cases = [("head-on", {"clouds": 0.0}), ("head-on", {"clouds": 0.4}),
             ("two-intruders", {"clouds": 0.4, "horizon": True, "vignetting": 0.5})]
    if quick:
        cases = cases[1:2]
    for name, kw in cases:
        scn = make_scenario(name, duration_s=3600.0, **kw)
        t0 = time.perf_counter()
        sim = Simulator(scn, seed=0)
        setup = (time.perf_counter() - t0) * 1000
        sim.step()
        ms = time_ms(sim.step, repeat=10 if quick else 60, warmup=2)
        label = ", ".join(f"{k}={v}" for k, v in kw.items())
        rows.append(BenchRow("sim", f"render {name} ({label})", ms, note=f"set-up {setup:.0f} ms once per flight"))
    return rows
