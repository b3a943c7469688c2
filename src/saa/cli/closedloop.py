"""``saa closedloop``: Monte-Carlo closed-loop encounters, with and without avoidance.

``--model cor|uncor``: encounters sampled from the MIT LL encounter models, flown
at ``--fidelity full`` (every frame rendered and processed by the whole pipeline)
or ``fast`` (the fitted sensor of ``saa sensor-model``), with ``--dynamics pointmass``
or ``jsbsim``, on this machine's cores or a Dask cluster (``--scheduler``). Rows go
to ``OUT/encounters.csv`` as they arrive (a rerun with the same options resumes);
``OUT/table.csv`` is the table in encounter order and ``OUT/closedloop.json`` the
summary (risk ratio, LoWC ratio, intervals, induced NMACs, breakdowns).

``--set NAME``: the hand-chosen sets of :mod:`saa.sim.closedloop_sets`; writes
``OUT/closedloop.json``, ``OUT/miss_distance.png`` and ``OUT/trajectories.png``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

from ..core.errors import InputError
from ..io.atomic import write_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from ..sim.closedloop import ENCOUNTER_SETS

    p = sub.add_parser("closedloop", help="closed-loop encounter batches: NMAC, risk ratio, well clear")
    p.add_argument("--set", dest="sets", action="append", metavar="NAME",
                   help=f"encounter set (repeatable; default: all of {', '.join(ENCOUNTER_SETS)})")
    p.add_argument("--model", choices=("cor", "uncor"), help="sample the MIT LL encounter model instead of sets")
    p.add_argument("--fidelity", choices=("full", "fast"), default="full",
                   help="--model: whole pipeline on rendered frames (default) or the fitted sensor")
    p.add_argument("--dynamics", choices=("pointmass", "jsbsim"), default="pointmass",
                   help="--model: own-ship dynamics (default pointmass)")
    p.add_argument("--sensor-model", metavar="FILE", help="--fidelity fast: JSON of saa sensor-model "
                   "(default: the one shipped in saa/data)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="--model: run on this Dask cluster")
    p.add_argument("--lens", default="wide51", help="--model: camera lens (default wide51)")
    p.add_argument("--cameras", type=int, default=1, metavar="N",
                   help="--model: a camera array of N lenses edge to edge, centred on the nose "
                        "(3 x wide51: +-76.5 deg azimuth; default 1, the forward camera)")
    p.add_argument("--all-encounters", action="store_true",
                   help="--model: every sampled encounter (default: only those with an NMAC risk: "
                        "hmd < 500 ft and vmd < 100 ft at CPA)")
    p.add_argument("--hmd-max-ft", type=float, default=500.0, help="--model uncor: hmd drawn in [0, this]")
    p.add_argument("--vmd-max-ft", type=float, default=100.0, help="--model uncor: vmd drawn in [-this, this]")
    p.add_argument("--compare", metavar="DIR", help="--model: agreement of this run's table with DIR/table.csv "
                   "(same encounters, e.g. fast against full)")
    p.add_argument("--chunk", type=int, default=0, help="--model: encounters per task (default: n / (8 workers))")
    p.add_argument("--n", type=int, default=20, help="encounters per set (default 20)")
    p.add_argument("--seed", type=int, default=1, help="batch seed (default 1)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--perception", choices=("pipeline", "truth"), default="pipeline",
                   help="the whole pipeline on rendered frames (default), or ideal tracks from truth")
    p.add_argument("--config", metavar="FILE", help="pipeline config TOML (the [avoid] table tunes the law)")
    p.add_argument("--fps", type=float, help="frame rate (default: the set's, 15 Hz; --model: 15 full, 5 fast)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--out", required=True, metavar="OUT", help="output folder")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    if args.model:
        from .closedloop_model import run_model_cli

        return run_model_cli(args)
    from ..pipeline.config import load_config
    from ..sim.closedloop import (
        ENCOUNTER_SETS,
        format_table,
        plot_miss_distances,
        plot_trajectories,
        run_batch,
        sample_encounters,
        summarise,
    )

    sets = args.sets or list(ENCOUNTER_SETS)
    for s in sets:
        if s not in ENCOUNTER_SETS:
            raise InputError(f"--set: unknown encounter set {s!r} (known: {', '.join(ENCOUNTER_SETS)})")
    if args.n < 1:
        raise InputError(f"--n: must be >= 1, got {args.n}")
    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.fps is not None and not 0 < args.fps <= 120:
        raise InputError(f"--fps: must be in (0, 120], got {args.fps}")
    cfg = load_config(args.config)
    from ..io.outdir import claim_folder

    out = claim_folder(args.out, "closedloop.json", force=args.force)

    t0 = time.perf_counter()
    runs: dict[str, Any] = {}
    for name in sets:
        specs = sample_encounters(name, args.n, args.seed, fps=args.fps)

        def progress(done: int, total: int, name: str = name) -> None:
            print(f"\r{name}: {done}/{total} encounters", end="", file=sys.stderr, flush=True)

        runs[name] = run_batch(specs, perception=args.perception, cfg=cfg, workers=args.workers, progress=progress)
        print(file=sys.stderr)
    wall = time.perf_counter() - t0

    per_set = {name: summarise(pairs) for name, pairs in runs.items()}
    pooled = summarise([p for pairs in runs.values() for p in pairs])
    result: dict[str, Any] = {k: v for k, v in pooled.items() if k != "details"}
    result.update({
        "sets": {name: dict(r, description=ENCOUNTER_SETS[name].description) for name, r in per_set.items()},
        "perception": args.perception, "seed": args.seed, "n_per_set": args.n, "workers": args.workers,
        "wall_s": round(wall, 1), "command": "saa " + " ".join(sys.argv[1:]) if sys.argv else "",
        "config": cfg.to_dict(), "cpu_count": os.cpu_count(),
        "definitions": {
            "nmac": "horizontal < 500 ft (152.4 m) AND vertical < 100 ft (30.48 m) at some instant",
            "lowc": "horizontal < 2000 ft (609.6 m) AND vertical < 250 ft (76.2 m) at some instant",
            "risk_ratio": "P(NMAC with avoidance) / P(NMAC without), same encounters",
            "nmac_with": "rate (fraction of encounters); *_count is the count",
            "miss": "horizontal and vertical components at the closest point of approach (min 3-D range)",
            "tcpa_at_first_cmd_s": "nominal time of CPA minus the time of the first active command",
        },
    })
    out.mkdir(parents=True, exist_ok=True)
    if not args.no_plots:
        plot_miss_distances(runs, str(out / "miss_distance.png"))
        plot_trajectories(runs, str(out / "trajectories.png"))
    write_json(out / "closedloop.json", result)
    print(format_table(per_set))
    rr = result["risk_ratio"]
    print(f"pooled: {result['encounters']} encounters, risk ratio "
          f"{'n/a' if rr != rr else f'{rr:.3f}'}; {args.perception} perception; wall {wall:.0f} s")
    print(f"wrote {out / 'closedloop.json'}")
    return 0
