"""``saa simulate``: write a synthetic flight folder (frames, meta.json, state.csv, truth.csv)."""

from __future__ import annotations

import argparse
import sys

from ..core.camera import LENSES
from ..core.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("simulate", help="simulate an encounter and write a flight folder",
                       description="Simulate a named encounter scenario and write a flight folder with truth.")
    p.add_argument("--scenario", default="head-on", help="scenario name (see --list; default head-on)")
    p.add_argument("--list", action="store_true", help="print the named scenarios and exit")
    p.add_argument("--out", metavar="FLIGHT",
                   help="flight folder to write (an earlier simulated flight is replaced when complete; "
                        "anything else there is refused)")
    p.add_argument("--force", action="store_true", help="replace whatever is at --out")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    p.add_argument("--snr", type=float, help="hold every target's peak SNR at this value (4 = 12 dB)")
    p.add_argument("--clouds", type=float, help="cloud coverage fraction 0..1")
    p.add_argument("--jitter", type=float, metavar="PX", help="RMS attitude-jitter image motion in pixels")
    p.add_argument("--lens", choices=sorted(LENSES), help="lens preset (wide51: 51x40 deg, narrow17: 17x13 deg)")
    p.add_argument("--hfov", type=float, metavar="DEG", help="horizontal field of view (overrides --lens)")
    p.add_argument("--duration", type=float, metavar="S", help="flight length in seconds")
    p.add_argument("--fps", type=float, help="frame rate")
    p.add_argument("--size", metavar="WxH", help="image size (default 1024x768)")
    p.add_argument("--contrast", type=float, help="inherent target contrast (negative: dark)")
    p.add_argument("--wingspan", type=float, metavar="M", help="intruder wing span in metres")
    p.add_argument("--visibility", type=float, metavar="M", help="meteorological visibility in metres")
    p.add_argument("--horizon", action="store_true", help="draw the ground below the horizon")
    p.add_argument("--vignetting", type=float, help="vignetting strength 0..1")
    p.add_argument("--imu-noise", type=float, metavar="DEG", help="IMU attitude white noise (deg)")
    p.add_argument("--imu-bias", type=float, metavar="DEG", help="IMU attitude bias standard deviation (deg)")
    p.add_argument("--imu-offset", type=float, metavar="S", help="IMU record lag behind the frames (s)")
    p.add_argument("--imu-fault", metavar="FAULT", help="inject an IMU fault: sign-roll, sign-pitch, sign-roll-pitch, "
                   "mount-90, offset-S (e.g. offset-0.08), bias, dropout, frozen")
    p.set_defaults(func=run_cli)


def _size(text: str | None) -> tuple[int | None, int | None]:
    if text is None:
        return None, None
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise InputError(f"--size: expected WxH such as 1024x768, got {text!r}") from None


def run_cli(args: argparse.Namespace) -> int:
    from ..sim import SCENARIOS, make_scenario, write_flight

    if args.list:
        for name, s in SCENARIOS.items():
            print(f"{name:<18} {s.description}")
        return 0
    if not args.out:
        raise InputError("--out: a flight folder is required (or use --list)")
    width, height = _size(args.size)
    scn = make_scenario(
        args.scenario, snr=args.snr, clouds=args.clouds, jitter_px=args.jitter, lens=args.lens,
        hfov_deg=args.hfov, duration_s=args.duration, fps=args.fps, width=width, height=height,
        contrast=args.contrast, wingspan_m=args.wingspan, visibility_m=args.visibility,
        horizon=True if args.horizon else None, vignetting=args.vignetting, imu_noise_deg=args.imu_noise,
        imu_bias_deg=args.imu_bias, imu_offset_s=args.imu_offset, imu_fault=args.imu_fault,
    )
    out = write_flight(scn, args.out, seed=args.seed, progress=sys.stderr.isatty(), force=args.force)
    print(f"wrote {out} ({scn.n_frames} frames, scenario {scn.name}, seed {args.seed})")
    return 0
