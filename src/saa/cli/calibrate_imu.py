"""``saa calibrate-imu FLIGHT``: camera-to-IMU mount, time offset and gyro bias from textured frames.

Reads the flight's frames with their attitude records, fits the model of
:mod:`saa.stabilise.calibration`, prints the estimate and its residuals and
writes the ``[stabilise]`` config fragment (``--out``) that ``saa detect
--config`` applies.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("calibrate-imu", help="estimate the camera-IMU mount, time offset and bias of a flight",
                       description="Estimate the camera-to-IMU rotation (axis permutations, sign flips, boresight), "
                                   "time offset and gyro bias from the textured frames of a flight.")
    p.add_argument("flight", help="flight folder (frames + state.csv) or video with attitude")
    p.add_argument("--out", metavar="TOML", help="write the [stabilise] config fragment here")
    p.add_argument("--frames", type=int, help="use at most this many frames")
    p.add_argument("--lag", type=int, default=4, help="frames between references (default 4)")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    from ..io.atomic import AtomicFile
    from ..io.source import open_source
    from ..stabilise.calibration import calibrate

    if args.lag < 1 or args.lag > 100:
        raise InputError(f"--lag: must be in [1, 100], got {args.lag}")
    if args.out:
        from ..io.atomic import check_out_file

        if check_out_file(args.out, "TOML file").exists() and not args.force:
            raise InputError(f"{args.out}: exists; add --force to replace it")
    src = open_source(args.flight)
    camera = src.camera()
    try:
        cal = calibrate(iter(src), camera, lag=args.lag, max_frames=args.frames)
    except ValueError as exc:
        raise InputError(f"{args.flight}: {exc}") from None
    print(f"{args.flight}: {cal.n_pairs} frame pairs; {cal.description}")
    print(f"  residual {cal.rms_before_px:.3f} px before, {cal.rms_after_px:.3f} px after")
    print(f"  time offset {1e3 * cal.offset_s:+.1f} ms, boresight {cal.boresight_deg:.2f} deg, "
          f"bias {[round(math.degrees(b), 4) for b in cal.bias_rad_s]} deg/s")
    print(cal.toml())
    if args.out:
        with AtomicFile(Path(args.out)) as f:
            f.write(cal.toml())
        print(f"wrote {args.out}")
    return 0
