"""``saa demo``: the built-in head-on encounter through the whole pipeline and evaluation."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="simulate a head-on encounter, run the whole pipeline, evaluate, summarise")
    p.add_argument("--out", default="demo_out", metavar="DIR", help="where the flight and results go (default demo_out)")
    p.add_argument("--scenario", default="head-on", help="simulator scenario (default head-on)")
    p.add_argument("--seed", type=int, default=1, help="simulator seed")
    p.add_argument("--video", choices=("lossless", "high", "none"), default="high",
                   help="annotated video quality (default high: a small mp4)")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from ..pipeline.config import PipelineConfig
    from ..core.errors import InputError
    from ..io.atomic import write_json
    from ..io.flight import Truth
    from ..runner.job import run
    from ..sim import SCENARIOS, make_scenario, write_flight

    if args.scenario not in SCENARIOS:
        raise InputError(f"--scenario: unknown scenario {args.scenario!r} (known: {', '.join(SCENARIOS)})")
    out = Path(args.out)
    flight, results = out / "flight", out / "results"
    scn = make_scenario(args.scenario)
    t0 = time.perf_counter()
    print(f"simulating '{scn.name}' ({scn.duration_s:.0f} s at {scn.fps:g} fps, {scn.width}x{scn.height}) ...")
    write_flight(scn, flight, seed=args.seed, progress=None, force=args.force)  # type: ignore[arg-type]
    t_sim = time.perf_counter() - t0
    print(f"  {flight} written in {t_sim:.1f} s")
    print("running the pipeline (stabilise, enhance, track-before-detect, detect, track, assess, avoid) ...")
    summary = run(flight, results, PipelineConfig(), video=None if args.video == "none" else args.video,
                  report=True, progress=None, force=args.force)
    truth = Truth.read(flight / "truth.csv")
    print()
    print(f"== saa demo: {scn.name} ==")
    pipe_fps = summary.timings.get("wall", {}).get("fps", math.nan)
    print(f"frames: {summary.frames}; pipeline {pipe_fps:.0f} fps (stages only), {summary.fps:.0f} fps end to end "
          f"including decoding and writing")

    def at(frame: int) -> str:
        m = truth.frame == frame
        if not m.any():
            return f"frame {frame}"
        r = float(truth.range_m[m][0])
        tc = truth.extra.get("tcpa_s")
        tcs = f", {float(tc[m][0]):.1f} s to closest approach" if tc is not None else ""
        return f"frame {frame} (t={float(truth.time_s[m][0]):.1f} s): range {r:.0f} m{tcs}"

    if summary.first_detection_frame >= 0:
        print(f"declared:      {at(summary.first_detection_frame)}")
    else:
        print("declared:      never (no detection above threshold)")
    if summary.first_warning_frame >= 0:
        print(f"first warning: {at(summary.first_warning_frame)} (a pilot needs 12.5 s)")
    else:
        print("first warning: none")
    if summary.first_command_frame >= 0:
        import csv

        with open(results / "commands.csv", newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["active"] == "1"]
        head = rows[0] if rows else None
        print(f"first command: {at(summary.first_command_frame)}"
              + (f"; heading {float(head['heading_cmd_deg']):+.1f} deg ({head['reason']})" if head else ""))
    else:
        print("first command: none")
    try:
        from ..eval.evaluate import EvalConfig, evaluate_dir

        cfg = EvalConfig()
        ev = evaluate_dir(results, flight, cfg=cfg)
        d = ev.to_dict(cfg)
        write_json(results / "metrics.json", d)
        fm = d.get("frame", {})
        pd = fm.get("pd", fm.get("detection_probability"))
        if pd is not None:
            print(f"frame-level detection probability {pd:.2f}; false alarms {fm.get('false_alarms', fm.get('n_false_alarms', '?'))}")
    except ImportError:
        pass
    vids = [f for f in summary.files if f.startswith("annotated")]
    print(f"video:  {results / vids[0]}" if vids else "video:  (none)")
    print(f"report: {results / 'report.html'} (and report.png)")
    print(f"demo took {time.perf_counter() - t0:.1f} s")
    return 0
