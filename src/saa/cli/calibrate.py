"""``saa calibrate``: detection threshold of a filter for a false-alarm budget."""

from __future__ import annotations

import argparse

from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("calibrate", help="calibrate a filter's detection threshold on target-free sky",
                       description="Run the filter on target-free synthetic sky and fit a Gumbel law "
                                   "to block maxima of its statistic (see saa.eval.calibrate).")
    p.add_argument("--filter", choices=("hmm", "viterbi", "bank"), default="bank")
    p.add_argument("--frames", type=int, default=2000, help="number of frames (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", default=None, help="frame size WxH (default 1024x768)")
    p.add_argument("--budget-hours", type=float, default=10.0,
                   help="one false declaration per this many hours (default 10)")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate of the budget (default 15)")
    p.add_argument("--block-frames", type=int, default=30)
    p.add_argument("--burn-in", type=int, default=60)
    p.add_argument("--method", choices=("bottom_hat", "top_hat", "cmo"), default="bottom_hat",
                   help="morphology before the filter (default bottom_hat)")
    p.add_argument("--sky", choices=("gaussian", "sim"), default="gaussian",
                   help="gaussian: synthetic gradient + Gaussian noise; sim: simulated no-intruder "
                        "flights through the whole pipeline front end")
    p.add_argument("--flights", type=int, default=8, help="--sky sim: number of flights (default 8)")
    p.add_argument("--clouds", type=float, default=0.0,
                   help="--sky sim: cloud cover 0..1 (default 0: clear sky, noise only)")
    p.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    p.add_argument("--compare", action="store_true",
                   help="instead: calibrate every filter on --size and compare detection of an "
                        "SNR --snr target at the calibrated thresholds (default size 256x192)")
    p.add_argument("--snr", type=float, default=3.0, help="target SNR for --compare (default 3)")
    p.add_argument("--runs", type=int, default=8, help="target runs per filter for --compare")
    p.set_defaults(func=run_cli)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WxH such as 1024x768, got {text!r}") from None
    if w < 16 or h < 16:
        raise InputError(f"--size: both sides must be >= 16, got {text!r}")
    return h, w


def run_cli(args: argparse.Namespace) -> int:
    from ..eval.calibrate import calibrate
    from ..enhance.enhancer import EnhanceConfig

    if not (args.snr > 0 and args.snr < 1000):
        raise InputError(f"--snr: must be in (0, 1000), got {args.snr:g}")
    if args.runs < 1:
        raise InputError(f"--runs: must be >= 1, got {args.runs}")
    if args.compare:
        from ..eval.calibrate import compare_filters

        rows = compare_filters(shape=_size(args.size or "256x192"), calib_frames=args.frames,
                               runs=args.runs, snr=args.snr, seed=args.seed,
                               budget_hours=args.budget_hours, fps=args.fps)
        print(f"{'filter':<8} {'threshold':>9} {'declared':>8} {'first frame':>11} {'margin':>7}")
        for r in rows:
            print(f"{r['filter']:<8} {r['threshold']:9.3f} {r['declared']:8.2f} "
                  f"{r['median_first_frame']:11.1f} {r['mean_margin']:7.3f}")
        return 0
    shape = _size(args.size or "1024x768")
    res = calibrate(args.filter, frames=args.frames, seed=args.seed, shape=shape,
                    burn_in=args.burn_in, block_frames=args.block_frames,
                    budget_hours=args.budget_hours, fps=args.fps,
                    enhance=EnhanceConfig(method=args.method), sky=args.sky,
                    flights=args.flights, clouds=args.clouds)
    print(res.describe())
    if args.json:
        import dataclasses

        from ..io.atomic import write_json

        write_json(args.json, dataclasses.asdict(res))
    return 0
