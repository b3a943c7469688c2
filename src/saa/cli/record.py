"""``saa record``: frames from a source (a camera, a flight, a video) into a lossless recording."""

from __future__ import annotations

import argparse

from ..core.validate import check_range


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("record", help="record frames losslessly (PNG frames or FFV1 in Matroska) with state.csv "
                                      "and meta.json: a recording is a SOURCE")
    p.add_argument("source", metavar="SOURCE", help="camera:N, flight folder, image folder or video file")
    p.add_argument("--out", required=True, metavar="FLIGHT", help="the recording folder (new or empty)")
    p.add_argument("--fps", type=float, metavar="N", help="frame rate (overrides the source's)")
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument("--realtime", action="store_true",
                   help="pace a file source at its frame rate, as a camera delivers (drops are counted)")
    p.add_argument("--codec", choices=("png", "ffv1"), default="png",
                   help="PNG frames (default: as fast to write, three times faster to replay) or FFV1 video")
    p.set_defaults(func=cmd_record)


def cmd_record(args: argparse.Namespace) -> int:
    from ..onboard.system import record

    if args.fps is not None:
        check_range("--fps", args.fps, 0, 10000, lo_open=True)
    if args.max_frames is not None:
        check_range("--max-frames", args.max_frames, 1, None, integer=True)
    f = record(args.source, args.out, fps=args.fps, max_frames=args.max_frames, realtime=args.realtime,
               codec=args.codec)
    print(f"recorded {f['frames']} frames to {args.out}/ at {f['fps_achieved']} fps; {f['dropped']} dropped by the "
          f"recorder, {f['source_dropped']} by the source" + (f"; writer {f['write_fps']} fps" if f.get('write_fps') else "")
          + (f"; stopped: {f['fault']}" if f.get("fault") else ""))
    return 0
