"""``saa stabilisation``: residual image motion after correction, per method, on known jitter.

Simulated sky-only flights (``saa.sim``, or ``--source builtin`` for the
stabilisation module's own generator) with cloudy and with blue sky; each
stabiliser's raw -> reference transform is compared with the true background
motion. See :func:`saa.bench.stabilise.residuals` for the definitions.
"""

from __future__ import annotations

import argparse

from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("stabilisation", help="residual motion of each stabiliser on simulated jitter",
                       description="Residual image motion (RMS px) after stabilisation, per method, "
                                   "on simulated cloudy and blue-sky flights with known jitter.")
    p.add_argument("--frames", type=int, default=90, help="frames per flight (default 90, 6 s at 15 fps)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="--faults over the N seeds SEED..SEED+N-1, with a summary of how often each fault "
                        "was named (held-out flights: the monitor was set on seed 0)")
    p.add_argument("--source", choices=("sim", "builtin"), default="sim",
                   help="flights from saa.sim (default) or the built-in jitter generator")
    p.add_argument("--out", metavar="DIR", help="also write residuals.csv and residuals.json here")
    p.add_argument("--faults", action="store_true",
                   help="instead: the IMU fault study (each simulated fault, the warning auto gives, residual)")
    p.add_argument("--detection", action="store_true",
                   help="instead: Pd and false declarations of the whole pipeline on still, walking and empty "
                        "cloudy flights, with each IMU fault (slow: about 15 pipeline runs)")
    p.add_argument("--seconds", type=float, default=12.0, help="flight length of --detection (default 12 s)")
    p.add_argument("--auto-image", choices=("prc", "flow"), default=None,
                   help="--faults: the image method auto checks the IMU with (default: the configured default, "
                        "stabilise.auto_image)")
    p.set_defaults(func=run_cli)


def _write(out, name: str, data: dict) -> None:  # type: ignore[no-untyped-def]
    """``data`` as ``out/name`` (JSON), when an output folder was given."""
    if out is not None:
        from ..io.atomic import write_json

        out.mkdir(parents=True, exist_ok=True)
        write_json(out / name, data)


def run_cli(args: argparse.Namespace) -> int:
    from ..bench.stabilise import format_residual_table, residual_study

    if args.frames < 3 or args.frames > 100000:
        raise InputError(f"--frames: must be in [3, 100000], got {args.frames}")
    from ..io.outdir import claim_folder

    manifest = "detection.json" if args.detection else "faults.json" if args.faults else "residuals.json"
    out = claim_folder(args.out, manifest, force=args.force) if args.out is not None else None
    if args.detection:
        from ..bench.stabilise_detect import detection_study, format_detection_table

        if not 2.0 <= args.seconds <= 600.0:
            raise InputError(f"--seconds: must be in [2, 600], got {args.seconds}")
        drows = detection_study(args.seconds, args.seed)
        print(f"detection study: cloudy head-on (SNR 5) and empty flights, {args.seconds:g} s, seed {args.seed}")
        print(format_detection_table(drows))
        _write(out, "detection.json", {"seconds": args.seconds, "seed": args.seed, "rows": drows})
        return 0
    if args.faults:
        from ..bench.stabilise import fault_named, fault_study, format_fault_summary, format_fault_table
        from ..stabilise import StabiliseConfig

        if not 1 <= args.seeds <= 1000:
            raise InputError(f"--seeds: must be in [1, 1000], got {args.seeds}")
        by_seed = {}
        for seed in range(args.seed, args.seed + args.seeds):
            by_seed[seed] = frows = fault_study(args.frames, seed, auto_image=args.auto_image)
            print(f"IMU fault study: walk flight, {args.frames} frames, seed {seed}, method auto"
                  + (f" ({args.auto_image})" if args.auto_image else ""))
            print(format_fault_table(frows))
        if args.seeds > 1:
            print(f"over seeds {args.seed}..{args.seed + args.seeds - 1}: named = the warning names the fault "
                  "(none: no warning)")
            print(format_fault_summary(by_seed))
        named = all(fault_named(r) for rows in by_seed.values() for r in rows)
        _write(out, "faults.json", {"frames": args.frames, "seeds": sorted(by_seed), "all_named": named,
                                    "auto_image": args.auto_image or StabiliseConfig().auto_image,
                                    "rows": {str(k): v for k, v in by_seed.items()}})
        return 0
    rows = residual_study(args.frames, args.seed, source=args.source)
    print(f"residual image motion after correction, {args.frames} frames per flight, seed {args.seed}")
    for note in dict.fromkeys(r["note"] for r in rows):
        print(f"  flight: {note}")
    print(format_residual_table(rows))
    print("rms: RMS over an 8x8 grid of |estimated raw->ref - true raw->ref| of the sky background, with each "
          "reference's mean offset removed; abs: without; vs att: rms against the camera rotation alone "
          "(no cloud drift); floor: rms of the best rigid 2x3 fit of the true motion; ms: wall time per frame")
    if out is not None:
        from ..io.atomic import write_csv, write_json

        out.mkdir(parents=True, exist_ok=True)
        keys = ["sky", "method", "rms_px", "abs_px", "rms_att_px", "floor_px", "ok_frac", "rebases", "ms_per_frame",
                "goal", "passed", "note"]
        write_csv(out / "residuals.csv", keys, [[r[k] for k in keys] for r in rows])
        write_json(out / "residuals.json", {"frames": args.frames, "seed": args.seed, "source": args.source,
                                            "rows": rows})
    return 0 if all(r["passed"] is not False for r in rows) else 1
