"""``saa sensor-model``: fit the fast fidelity's sensor from whole-pipeline runs.

Samples encounters of an encounter model (NMAC-risk ones, seeded), flies each
open loop with every frame rendered and processed by the pipeline
(:func:`saa.sim.sensormodel.measure_pipeline`), and fits Pd against range, the
angle noise and the alert latency (:func:`saa.sim.sensormodel.fit_sensor_model`).
Writes ``OUT`` (JSON: ``lenses.LENS`` the model, and the per-range-bin hit rates
that it was fitted to); ``saa closedloop --fidelity fast --sensor-model OUT`` reads it.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..io.atomic import write_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("sensor-model", help="fit the fast closed-loop sensor (Pd vs range, angle noise, latency)")
    p.add_argument("--model", choices=("cor", "uncor"), default="cor", help="encounter model (default cor)")
    p.add_argument("--n", type=int, default=12, help="encounters (default 12)")
    p.add_argument("--seed", type=int, default=1000, help="batch seed (default 1000: not a test seed)")
    p.add_argument("--lens", default="wide51", help="camera lens (default wide51)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask cluster")
    p.add_argument("--config", metavar="FILE", help="pipeline config TOML")
    p.add_argument("--out", required=True, metavar="FILE", help="output JSON")
    p.set_defaults(func=run_cli)


def measure_chunk(job: tuple[Any, list[int]]) -> list[dict[str, Any]]:
    from ..sim.closedloop_model import sample
    from ..sim.sensormodel import measure_pipeline

    opts, idx = job
    return [measure_pipeline(sample(opts, i), opts.config) for i in idx]


def run_cli(args: argparse.Namespace) -> int:
    from ..core.camera import LENSES
    from ..pipeline.config import load_config
    from ..sim.closedloop_model import BatchOptions
    from ..sim.executor import run_tasks
    from ..sim.sensormodel import fit_sensor_model

    if args.n < 2:
        raise InputError(f"--n: must be >= 2, got {args.n}")
    if args.lens not in LENSES:
        raise InputError(f"--lens: unknown lens {args.lens!r}")
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if args.scheduler is not None:
        from .closedloop_model import check_scheduler

        check_scheduler(args.scheduler)
    from ..io.atomic import check_out_file

    out = check_out_file(args.out, "JSON file")
    opts = BatchOptions(model=args.model, seed=args.seed, fidelity="full", lens=args.lens,
                        config=load_config(args.config))
    recs: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def on_result(r: list[dict[str, Any]]) -> None:
        recs.extend(r)
        print(f"\r{len(recs)}/{args.n} encounters", end="", file=sys.stderr, flush=True)

    run_tasks(measure_chunk, [(opts, [i]) for i in range(args.n)], workers=args.workers,
              scheduler=args.scheduler, on_result=on_result)
    print(file=sys.stderr)
    recs.sort(key=lambda r: r["index"])
    try:
        sm = fit_sensor_model(recs, args.lens)
    except ValueError as e:
        raise InputError(str(e)) from None
    from ..sim.sensormodel import RANGE_EDGES_M

    r = np.concatenate([np.asarray(x["range_m"], float) for x in recs])
    h = np.concatenate([np.asarray(x["hit"], bool) for x in recs])
    edges = np.array(RANGE_EDGES_M + (1e9,))
    k = np.digitize(r, edges) - 1
    bins = [{"range_lo_m": float(edges[i]), "range_hi_m": float(edges[i + 1]), "frames": int((k == i).sum()),
             "hits": int(h[k == i].sum()), "hit_rate": float(h[k == i].mean()) if (k == i).any() else None,
             "model_pd": float(sm.pd(0.5 * (edges[i] + edges[i + 1]))) if (k == i).any() else None}
            for i in range(len(edges) - 1)]
    write_json(out, {"lenses": {args.lens: sm.to_dict()}, "bins": bins,
                     "command": "saa " + " ".join(sys.argv[1:]),
                     "encounters": [{k2: x[k2] for k2 in ("index", "t_track", "t_cmd")} for x in recs],
                     "wall_s": round(time.perf_counter() - t0, 1)})
    print(f"{args.lens}: Pd by range " + ", ".join(f"{c:.0f} m {p:.2f}" for c, p in zip(sm.table_range_m, sm.table_pd))
          + f"; logistic Pd 50 % at {sm.r50_m:.0f} m (b = {sm.b:.2f}); angle sd {sm.angle_sd_rad * 1e3:.2f} mrad, "
          f"latency {sm.latency_s:.2f} s, from {sm.frames} frames of {sm.encounters} encounters")
    print(f"wrote {out}")
    return 0
