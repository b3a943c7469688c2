"""``saa detect`` and ``saa run``: the pipeline over a flight folder, image folder, video or camera."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..tbd.base import FILTERS
from ..core.errors import InputError
from ..io.source import VIDEO_EXTS, is_stream_url


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", metavar="SOURCE", help="flight folder, image folder, video file, camera:N, or a stream URL (rtsp://...)")
    p.add_argument("--out", required=True, metavar="OUT",
                   help="results folder (an earlier one is replaced as a whole; anything else is refused)")
    p.add_argument("--force", action="store_true", help="replace whatever is at --out")
    p.add_argument("--config", metavar="FILE", help="TOML configuration (every key: saa config --defaults, docs/config.md)")
    p.add_argument("--filter", choices=FILTERS,
                   help="detection chain: local (default; clutter gates + tile-local HMM bank) or one of the "
                        "chapter's filters on the plain morphology output (hmm, viterbi, bank)")
    p.add_argument("--threshold", type=float, help="detection threshold on the test statistic")
    p.add_argument("--stabilise", choices=("auto", "prc", "flow", "imu", "none"), help="image stabilisation method")
    p.add_argument("--hfov", type=float, metavar="DEG", help="horizontal field of view (overrides meta.json)")
    p.add_argument("--lens", choices=("wide51", "narrow17"), help="the chapter's lens presets")
    p.add_argument("--fps", type=float, metavar="N", help="frame rate (overrides meta.json / the video)")
    p.add_argument("--profile", choices=("auto", "flight", "video"), default="auto",
                   help="flight: the default chain for lossless frames; video: the compressed-video profile "
                        "(chapter bank + conditioning); auto (default): video for video files and streams unless "
                        "--filter or --config is given")
    p.add_argument("--video-conditioning", action="store_true",
                   help="for compressed real video: both contrast polarities, codec block grid removed, noise floor")
    p.add_argument("--detect-below-horizon", action="store_true", help="allow detections on terrain below the horizon")
    p.add_argument("--skip-bad-frames", action="store_true",
                   help="skip corrupt frames with a warning (counted in run.json) instead of failing")
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None, help="always show a progress bar")
    g.add_argument("--quiet", dest="progress", action="store_false", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    d = sub.add_parser("detect", help="detection (and tracking) on a recording: detections.csv, tracks.csv, run.json")
    _common(d)
    d.add_argument("--no-track", action="store_true", help="detection only (no tracks.csv / alerts.csv)")
    d.set_defaults(func=cmd_detect)

    r = sub.add_parser("run", help="the whole pipeline: detections, tracks, alerts, commands, annotated video, report")
    _common(r)
    r.add_argument("--video", choices=("lossless", "high", "none"), default="lossless",
                   help="annotated video: lossless FFV1 .mkv (default), high-quality .mp4, or none")
    r.add_argument("--no-report", action="store_true", help="skip the one-page report")
    r.add_argument("--truth", metavar="PATH", help="truth (flight folder or truth.csv) for the report's markers "
                   "(default: the source's own truth.csv; saa evaluate scores a run against truth)")
    o = r.add_argument_group("on the aircraft (docs/onboard.md)")
    o.add_argument("--mavlink", metavar="URL", help="autopilot link (pymavlink connection string: udpin:HOST:PORT, "
                   "udpout:..., tcp:..., a serial device): state in (replaces state.csv), COLLISION out")
    o.add_argument("--avoid", action="store_true", help="with --mavlink: send the avoidance commands (guided mode)")
    o.add_argument("--monitor", metavar="[HOST:]PORT", help="live monitor web page (host 127.0.0.1 unless given)")
    o.add_argument("--record", metavar="FLIGHT", help="also record the frames losslessly (a new folder)")
    r.set_defaults(func=cmd_run)


def build_config(args: argparse.Namespace, **extra: Any):  # type: ignore[no-untyped-def]
    """The pipeline config from ``--config`` plus command-line overrides (validated)."""
    from ..pipeline.config import PipelineConfig, load_config
    from ..core.validate import check_range

    o: dict[str, dict[str, Any]] = {}
    if args.threshold is not None:
        check_range("--threshold", args.threshold, None, None)
        o.setdefault("detect", {})["threshold"] = args.threshold
    if args.stabilise:
        o.setdefault("stabilise", {})["method"] = args.stabilise
    if args.hfov is not None:
        check_range("--hfov", args.hfov, 0, 180, lo_open=True, hi_open=True)
        o.setdefault("camera", {})["hfov_deg"] = args.hfov
    if args.lens:
        o.setdefault("camera", {})["lens"] = args.lens
    if args.detect_below_horizon:
        o.setdefault("skymask", {})["detect_below_horizon"] = True
    if args.fps is not None:
        from ..io.meta import MAX_FPS, MIN_FPS

        check_range("--fps", args.fps, MIN_FPS, MAX_FPS)
    if args.max_frames is not None:
        check_range("--max-frames", args.max_frames, 1, None, integer=True)
    for k, v in extra.items():
        o[k] = v  # type: ignore[assignment]
    video_file = Path(str(args.source)).suffix.lower() in VIDEO_EXTS or is_stream_url(str(args.source))
    profile = args.profile == "video" or (args.profile == "auto" and video_file and not args.filter
                                          and not args.config)
    # the config file and the command line apply on top of the profile (they win over it)
    cfg = load_config(args.config, o, base=PipelineConfig().for_compressed_video() if profile else None)
    if args.video_conditioning:
        cfg = cfg.replace(video_conditioning=True)
    return cfg.with_filter(args.filter) if args.filter else cfg


def _print_summary(summary: Any) -> None:
    print(f"{summary.frames} frames at {summary.fps:.1f} fps; {summary.detections} detections"
          + (f", first at frame {summary.first_detection_frame}" if summary.first_detection_frame >= 0 else "")
          + (f"; first warning at frame {summary.first_warning_frame}" if summary.first_warning_frame >= 0 else ""))
    if summary.dropped:
        print(f"dropped {summary.dropped} frame(s) of the live source while the pipeline was busy "
              "(a live camera or stream is read at its own rate; a recording file is read whole)")
    if summary.skipped:
        print(f"skipped {len(summary.skipped)} bad frame(s): {', '.join(summary.skipped[:5])}"
              + (" ..." if len(summary.skipped) > 5 else ""))
    print(f"wrote {summary.out}/: {', '.join(summary.files)}")


def cmd_detect(args: argparse.Namespace) -> int:
    from ..runner.job import run

    cfg = build_config(args)
    cfg = cfg.replace(avoid_enabled=False, track_enabled=not args.no_track)
    summary = run(args.source, args.out, cfg, fps=args.fps, skip_bad_frames=args.skip_bad_frames,
                  progress=args.progress, max_frames=args.max_frames, force=args.force)
    _print_summary(summary)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from ..runner.job import run

    cfg = build_config(args)
    if args.truth is not None:
        from ..io.flight import Truth

        Truth.read(args.truth)                       # a missing or unreadable truth fails before the run
    video = None if args.video == "none" else args.video
    kw = dict(fps=args.fps, skip_bad_frames=args.skip_bad_frames, progress=args.progress, video=video,
              report=not args.no_report, truth=args.truth, max_frames=args.max_frames, force=args.force)
    if args.avoid and not args.mavlink:
        raise InputError("--avoid needs --mavlink")
    if args.mavlink or args.monitor or args.record:
        from ..onboard.system import print_figures, run_onboard

        summary, figures = run_onboard(args.source, args.out, cfg, mavlink=args.mavlink, avoid=args.avoid,
                                       monitor=args.monitor, record=args.record, **kw)
        _print_summary(summary)
        print_figures(figures)
        return 0
    summary = run(args.source, args.out, cfg, **kw)
    _print_summary(summary)
    return 0


__all__ = ["register", "build_config", "InputError"]
