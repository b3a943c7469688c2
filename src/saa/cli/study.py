"""``saa study``: filters x SNR x cloud cover x jitter over simulated flights, one table.

Writes ``DIR/study.csv`` and ``DIR/study.md`` (the table with 95 % intervals),
``DIR/claims.md`` and ``DIR/claims.json`` (the chapter's claims tested),
``DIR/study.json`` (config and timings), the plots under ``DIR/img`` (or ``--img``) and
``DIR/runs.pkl``, the flights' outputs, so ``--from-runs`` can re-analyse without flying.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import time
from pathlib import Path

from ..core.errors import ConfigError, InputError


def _floats(name: str):  # type: ignore[no-untyped-def]
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name}: expected comma-separated numbers, got {text!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"--{name}: empty list")
        return vals
    return parse


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("study", help="filters x SNR x clouds x jitter over simulated flights")
    p.add_argument("--filters", type=_names, default=("hmm", "viterbi", "bank"), help="comma list (hmm,viterbi,bank)")
    p.add_argument("--snr", type=_floats("snr"), default=(4.0, 2.0, 1.4), help="peak target SNR list (4,2,1.4)")
    p.add_argument("--clouds", type=_floats("clouds"), default=(0.0, 0.3), help="cloud cover list (0,0.3)")
    p.add_argument("--jitter", type=_floats("jitter"), default=(0.0, 1.0), help="jitter RMS px list (0,1)")
    p.add_argument("--flights", type=int, default=6, help="flights per cell (target-present; also target-free)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--size", default="320x240", help="frame size WxH (default 320x240)")
    p.add_argument("--duration", type=float, default=12.0, help="flight length s (default 12)")
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--fa-per-frame", type=float, default=0.01, help="matched false-alarm operating point")
    p.add_argument("--scenario", default="head-on", help="simulator scenario of target-present flights")
    p.add_argument("--approach", type=_floats("approach"), default=(150.0, 210.0),
                   help="approach angle range LO,HI deg drawn per flight (default 150,210)")
    p.add_argument("--tcpa", type=_floats("tcpa"), default=(18.0, 24.0),
                   help="time of closest approach range LO,HI s drawn per flight (default 18,24)")
    p.add_argument("--max-targets", type=int, default=3,
                   help="peaks a declared frame reports when replaying thresholds (detector default 3)")
    p.add_argument("--from-runs", action="store_true",
                   help="re-analyse the flights saved in OUT/runs.pkl by an earlier study instead of flying")
    p.add_argument("--img", help="folder for the plots (default OUT/img)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    from ..eval.study import StudyConfig, evaluate_runs, jobs, run_flights
    from ..eval import studyreport as rep
    from ..io.atomic import AtomicFile, write_json

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WxH, got {args.size!r}") from None
    try:
        if len(args.approach) != 2 or len(args.tcpa) != 2:
            raise ValueError("--approach and --tcpa take two values LO,HI")
        cfg = StudyConfig(filters=args.filters, snr=args.snr, clouds=args.clouds, jitter_px=args.jitter,
                          flights=args.flights, seed=args.seed, workers=args.workers, width=w, height=h,
                          duration_s=args.duration, fps=args.fps, fa_per_frame=args.fa_per_frame,
                          scenario=args.scenario, approach_deg=tuple(args.approach), tcpa_s=tuple(args.tcpa),
                          max_targets=args.max_targets)
        from ..sim.encounter import make_scenario

        make_scenario(cfg.scenario)
    except (ConfigError, ValueError) as exc:
        raise InputError(f"study: {exc}") from None
    from ..io.outdir import claim_folder

    out = claim_folder(args.out, "study.json", force=args.force)
    t0 = time.perf_counter()
    cache = out / "runs.pkl"
    if args.from_runs:
        if not cache.is_file():
            raise InputError(f"{cache}: no saved flights (run the study without --from-runs first)")
        with open(cache, "rb") as fh:
            saved = pickle.load(fh)
        cfg, runs = saved["config"], saved["runs"]
        cfg = dataclasses.replace(cfg, max_targets=args.max_targets)
        n = len(runs)
        print(f"saa study: re-analysing {n} saved flights from {cache}", flush=True)
    else:
        n = len(jobs(cfg))
        print(f"saa study: {n} flights ({w}x{h}, {cfg.duration_s:g} s at {cfg.fps:g} fps) x {len(cfg.filters)} "
              f"filters, {cfg.workers} workers", flush=True)
        runs = list(run_flights(cfg, progress=True))
        out.mkdir(parents=True, exist_ok=True)
        with AtomicFile(cache, "wb") as fh:  # a cache for --from-runs (not an interchange format)
            pickle.dump({"config": cfg, "runs": runs}, fh)
    cells = evaluate_runs(cfg, runs)
    rows = rep.rows(cfg, cells)
    c = rep.claims(cfg, cells)
    out.mkdir(parents=True, exist_ok=True)
    rep.write_table(rows, cfg, out)
    with AtomicFile(out / "claims.md") as f:
        f.write(rep.claims_markdown(c) + "\n")
    write_json(out / "claims.json", c)
    imgs = rep.plots(cfg, cells, Path(args.img) if args.img else out / "img")
    from ..runner.job import git_commit

    write_json(out / "study.json", {"config": vars(cfg), "flights": n, "git_commit": git_commit(), "wall_s": time.perf_counter() - t0,
                                    "flight_seconds": sum(r.seconds for r in runs),
                                    "plots": [str(p) for p in imgs]})
    print(rep.markdown_table(rows, cfg))
    print()
    print(rep.claims_markdown(c))
    print(f"wrote {out / 'study.csv'}, {out / 'study.md'}, {out / 'claims.md'}, {len(imgs)} plots "
          f"in {time.perf_counter() - t0:.0f} s")
    return 0
