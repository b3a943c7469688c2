"""Simulator rendering speed at 1024x768 (``saa bench --only sim``).

Times one :meth:`saa.sim.Simulator.step` (geometry, sky warp, targets, noise,
quantisation; no disk) per scenario, after the once-per-flight sky set-up, and
the set-up itself. The note also gives the CPU time per frame (all threads),
which is what the frame rate would be on an unloaded machine.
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
    repeat = 10 if quick else 60
    for name, kw in cases:
        scn = make_scenario(name, duration_s=3600.0, **kw)
        t0 = time.perf_counter()
        sim = Simulator(scn, seed=0)
        setup = (time.perf_counter() - t0) * 1000
        sim.step()
        c0 = time.process_time()
        ms = time_ms(sim.step, repeat=repeat, warmup=2)
        cpu = (time.process_time() - c0) * 1000 / (repeat + 2)
        label = ", ".join(f"{k}={v}" for k, v in kw.items())
        rows.append(BenchRow("sim", f"render {name} ({label})", ms,
                             note=f"cpu {cpu:.1f} ms/frame; sky set-up {setup:.0f} ms once per flight"))
    return rows
