"""``saa evaluate OUT --truth FLIGHT``: detection metrics of a run (or a folder of runs).

``OUT`` is a results folder (``detections.csv`` ...) and ``FLIGHT`` a flight folder with
``truth.csv``; or ``OUT`` is a folder of result folders and ``FLIGHT`` a folder of flights,
paired by name. Prints a table, writes ``OUT/metrics.json`` (and each run's own
``metrics.json`` in folder mode) and the operating-curve plots ``OUT/roc.png`` and
``OUT/declaration.png`` when the runs saved ``candidates.csv``.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..io.atomic import write_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("evaluate", help="detection metrics of a run against truth")
    p.add_argument("out", metavar="OUT", help="results folder (or a folder of result folders)")
    p.add_argument("--truth", required=True, metavar="FLIGHT",
                   help="flight folder with truth.csv (or a folder of flights named like the runs)")
    p.add_argument("--gate-px", type=float, default=5.0, help="match gate in pixels (default 5)")
    p.add_argument("--hold-fraction", type=float, default=0.9,
                   help="declared = detected at k and in >= this share of later visible frames (default 0.9)")
    p.add_argument("--aot-range-scale", type=float, default=1.0,
                   help="scale the AOT challenge's 700/330/300 m encounter ranges (default 1)")
    p.add_argument("--sweep-on", choices=("statistic", "score"), default="statistic",
                   help="operating curves threshold the frame statistic (as the detector does) or peak scores")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    from ..eval.curves import SweepCounts, thresholds_from_scores
    from ..eval.evaluate import (
        EvalConfig,
        _detect_rule,
        _filter_name,
        evaluate,
        format_table,
        match_rule_text,
        pair_folders,
        summary_row,
        sweep_inputs,
    )
    from ..eval.results import Results, read_flight_truth

    cfg = EvalConfig(gate_px=args.gate_px, hold_fraction=args.hold_fraction, aot_range_scale=args.aot_range_scale,
                     sweep_on=args.sweep_on)
    out = Path(args.out)
    truth = Path(args.truth)
    if not out.is_dir():
        raise InputError(f"{out}: no such results folder")
    if not truth.exists():
        raise InputError(f"{truth}: no such flight folder")
    single = (out / "detections.csv").is_file()
    pairs = [(out, truth)] if single else pair_folders(out, truth)

    loaded = []
    for r, f in pairs:
        res = Results.read(r)
        loaded.append((r, res, read_flight_truth(f, res), _filter_name(res.run) or "run"))
    # one threshold grid per filter, so runs of the same filter pool into one curve
    scores: dict[str, list[np.ndarray]] = defaultdict(list)
    for _, res, _, fil in loaded:
        if res.candidates is not None:
            scores[fil].append(sweep_inputs(res.candidates, cfg.sweep_on, **_detect_rule(res.run))[1])
    grids = {k: thresholds_from_scores(np.concatenate(v), cfg.n_thresholds) for k, v in scores.items()}
    evs = [evaluate(ft, res.detections, candidates=res.candidates, tracks=res.tracks, alerts=res.alerts, cfg=cfg,
                    name=r.name, filter_name=fil, thresholds=grids.get(fil), **_detect_rule(res.run))
           for r, res, ft, fil in loaded]

    rows = [summary_row(e) for e in evs]
    by_filter: dict[str, list[Any]] = defaultdict(list)
    for e in evs:
        by_filter[e.filter].append(e)
    pooled = [summary_row(v, label=f"all {k}") for k, v in by_filter.items()] if not single else []
    print(format_table(rows + pooled))
    print(f"match rule: {match_rule_text(cfg)}")

    curves = {k: SweepCounts.pool([e.sweep for e in v if e.sweep is not None])
              for k, v in by_filter.items() if any(e.sweep is not None for e in v)}
    doc: dict[str, Any] = {"config": {"gate_px": cfg.gate_px, "hold_fraction": cfg.hold_fraction,
                                      "pilot_response_s": cfg.pilot_response_s,
                                      "aot_range_scale": cfg.aot_range_scale},
                           "match_rule": match_rule_text(cfg), "summary": rows + pooled}
    if single:
        doc.update(evs[0].to_dict(cfg))
    else:
        doc["runs"] = [e.to_dict(cfg) for e in evs]
        for e, (r, _) in zip(evs, pairs):
            write_json(r / "metrics.json", {"config": doc["config"], **e.to_dict(cfg)})
    write_json(out / "metrics.json", doc)
    if curves and not args.no_plots:
        from ..eval.plots import plot_declaration, plot_roc

        plot_roc(curves, out / "roc.png")
        plot_declaration(curves, out / "declaration.png")
        print(f"wrote {out / 'metrics.json'}, {out / 'roc.png'}, {out / 'declaration.png'}")
    else:
        print(f"wrote {out / 'metrics.json'}")
    return 0
