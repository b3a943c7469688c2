"""``saa scenarios``: every named simulator scenario through tracking and assessment, one table.

For each scenario: simulate, run the whole pipeline (or, with ``--mode truth``,
the tracker and assessor on truth-derived detections with clutter), and score
angle accuracy, continuity, false tracks, OSPA and warning timeliness
(:mod:`saa.eval.tracking`). Writes ``OUT/scenarios.txt`` (the table),
``OUT/scenarios.json`` (all figures) and ``OUT/<scenario>/tracks.csv`` and
``alerts.csv``; the folder appears only when complete.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("scenarios", help="tracking and alert figures on every named simulated scenario")
    p.add_argument("--out", required=True, metavar="OUT", help="results folder")
    p.add_argument("--lens", choices=("wide51", "narrow17"), default="wide51", help="lens preset")
    p.add_argument("--seed", type=int, default=0, help="simulator seed")
    p.add_argument("--mode", choices=("pipeline", "truth"), default="pipeline",
                   help="pipeline: the whole pipeline on rendered frames; truth: tracker + assessor on "
                        "truth detections with noise and clutter")
    p.add_argument("--scenario", action="append", metavar="NAME", help="only these scenarios (repeatable)")
    p.add_argument("--duration", type=float, metavar="S", help="override each scenario's duration")
    p.add_argument("--clouds", type=float, metavar="F", help="cloud cover 0..1 (override)")
    p.add_argument("--config", metavar="FILE", help="TOML pipeline configuration")
    p.add_argument("--quiet", action="store_true", help="no per-scenario progress lines")
    p.set_defaults(func=cmd_scenarios)


def _rows_writer(tracks_sink: Any, alerts_sink: Any):
    from ..runner.job import _deg

    def sink(index: int, t: float, tracks: list, alerts: list) -> None:
        t = round(t, 6)
        for k in tracks:
            tracks_sink.write((index, t, k.track_id, float(k.xy[0]), float(k.xy[1]), _deg(k.bearing),
                               _deg(k.elevation), _deg(k.bearing_rate), _deg(k.elevation_rate), k.status,
                               _deg(float(k.rate_std[0])), _deg(float(k.rate_std[1])), k.hits, k.misses,
                               k.age, float(k.score)))
        for a in alerts:
            alerts_sink.write((index, t, a.track_id, a.level, a.reason, _deg(a.los_rate),
                               _deg(a.los_rate_std), a.looming, a.ttc_s, a.confidence))

    return sink


def cmd_scenarios(args: argparse.Namespace) -> int:
    from ..pipeline.config import load_config
    from ..eval.tracking import format_scenario_table, run_scenario
    from ..io.atomic import AtomicFile, CsvSink, StagedDir, write_json
    from ..runner.job import ALERTS_HEADER, TRACKS_HEADER
    from ..sim import SCENARIOS

    names = args.scenario or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise InputError(f"--scenario: unknown {', '.join(unknown)} (known: {', '.join(SCENARIOS)})")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration: must be a positive number of seconds, got {args.duration}")
    cfg = load_config(args.config)
    results = []
    from ..io.outdir import claim_output

    out = claim_output(args.out, manifest="scenarios.json", stamped=False, force=args.force,
                       what="output folder of saa scenarios")
    with StagedDir(out) as tmp:
        for name in names:
            t0 = time.perf_counter()
            (tmp / name).mkdir()
            with CsvSink(tmp / name / "tracks.csv", TRACKS_HEADER) as ts, \
                    CsvSink(tmp / name / "alerts.csv", ALERTS_HEADER) as al:
                res = run_scenario(name, lens=args.lens, seed=args.seed, mode=args.mode, config=cfg,
                                   duration_s=args.duration, sink=_rows_writer(ts, al),
                                   overrides={"clouds": args.clouds})
            res["wall_s"] = time.perf_counter() - t0
            results.append(res)
            if not args.quiet:
                print(f"  {name}: {res['wall_s']:.1f} s", flush=True)
        table = format_scenario_table(results)
        clouds = "" if args.clouds is None else f" clouds={args.clouds:g}"
        head = (f"saa scenarios: mode={args.mode} lens={args.lens} seed={args.seed}{clouds}; times in s from "
                f"the start; tCPA at first warning vs the 12.5 s a pilot needs")
        with AtomicFile(tmp / "scenarios.txt") as f:
            f.write(head + "\n" + table + "\n")
        write_json(tmp / "scenarios.json", {"mode": args.mode, "lens": args.lens, "seed": args.seed,
                                            "config": cfg.to_dict(), "results": results})
    print(head)
    print(table)
    return 0
