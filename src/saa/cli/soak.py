"""``saa soak``: one hour of simulated flight through the whole job, flat in memory, no NaN."""

from __future__ import annotations

import argparse

from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("soak", help="a long run (default one hour at 15 fps) checked for memory growth and NaN")
    p.add_argument("--out", required=True, metavar="OUT", help="results folder (soak.json beside the results)")
    p.add_argument("--frames", type=int, default=54000, help="frames (default 54000: one hour at 15 fps)")
    p.add_argument("--size", default="160x120", metavar="WxH", help="frame size (default 160x120)")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate (default 15)")
    p.add_argument("--scenario", default="head-on", help="simulated scenario (default head-on)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample-every", type=int, default=1000, metavar="N", help="memory sample period in frames")
    p.add_argument("--max-growth", type=float, default=20.0, metavar="MIB",
                   help="allowed growth of resident memory after the first sample (default 20 MiB)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None)
    g.add_argument("--quiet", dest="progress", action="store_false")
    p.set_defaults(func=run_cli)


def _sample_line(s: dict[str, float]) -> None:
    print(f"frame {int(s['frame'])}: {s['rss_mib']:.1f} MiB (+{s['children_rss_mib']:.1f} MiB worker), "
          f"{int(s['non_finite_frames'])} non-finite, {s['wall_s']:.0f} s", flush=True)


def run_cli(args: argparse.Namespace) -> int:
    from ..core.validate import check_range
    from ..io.meta import MAX_FPS, MIN_FPS
    from ..runner.soak import soak

    check_range("--frames", args.frames, 1, None, integer=True)
    check_range("--fps", args.fps, MIN_FPS, MAX_FPS)
    check_range("--sample-every", args.sample_every, 1, None, integer=True)
    check_range("--max-growth", args.max_growth, 0, None)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WxH such as 160x120, got {args.size!r}") from None
    r = soak(args.out, frames=args.frames, size=(w, h), fps=args.fps, scenario=args.scenario, seed=args.seed,
             sample_every=args.sample_every, max_growth_mib=args.max_growth, progress=args.progress,
             force=args.force, report=None if args.progress is False else _sample_line)
    print(f"{r['frames']} frames ({w}x{h}) in {r['wall_s']:.0f} s ({r['fps_end_to_end']:.0f} fps); resident memory "
          f"{r['rss_start_mib']:.1f} MiB after {args.sample_every} frames, {r['rss_end_mib']:.1f} MiB at the end "
          f"({r['growth_mib']:+.1f} MiB; limit {r['max_growth_mib']:g}); non-finite frames: {r['non_finite_frames']}")
    print(f"{'passed' if r['passed'] else 'FAILED'}; wrote {args.out}/soak.json")
    return 0 if r["passed"] else 1
