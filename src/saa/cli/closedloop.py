"""``saa closedloop``: Monte-Carlo closed-loop encounters, with and without avoidance.

Each sampled encounter is flown open loop (course held) and closed loop (every
frame rendered from the current geometry and processed by the whole pipeline,
whose command steers the own-ship). Prints a table and writes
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
    p.add_argument("--n", type=int, default=20, help="encounters per set (default 20)")
    p.add_argument("--seed", type=int, default=1, help="batch seed (default 1)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--perception", choices=("pipeline", "truth"), default="pipeline",
                   help="the whole pipeline on rendered frames (default), or ideal tracks from truth")
    p.add_argument("--config", metavar="FILE", help="pipeline config TOML (the [avoid] table tunes the law)")
    p.add_argument("--fps", type=float, help="frame rate override (default: the set's, 15 Hz)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--out", required=True, metavar="OUT", help="output folder")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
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
