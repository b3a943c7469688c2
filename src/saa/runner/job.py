"""Run the pipeline over a source and write a results folder (``saa detect`` / ``saa run``).

This is the importable ``run()`` that the command line, evaluation, the
study and the closed loop reuse. Outside the flight core (it does I/O).

Results folder (``../shared/DESIGN.md``)::

    detections.csv  frame,time_s,x,y,score,statistic,branch,bearing_deg,elevation_deg
                    (branch -1: a high-contrast track's blob held by saa.detect.hold)
    candidates.csv  frame,time_s,rank,x,y,score,statistic      (top-K peaks, any threshold)
    frames.csv      frame,time_s,statistic,n_detections,stab_method,stab_ok,stab_confidence,dx_px,dy_px,sky_fraction,ms
    tracks.csv      frame,time_s,track_id,x,y,bearing_deg,elevation_deg,bearing_rate_dps,elevation_rate_dps,status,...
    alerts.csv      frame,time_s,track_id,level,reason,...
    commands.csv    frame,time_s,heading_cmd_deg,climb_cmd_mps,active,track_id,gamma_deg,waypoint_bearing_deg,reason
    run.json        config, version, git commit, source, timings (fps per stage), counts

The folder is built beside ``OUT`` and swapped into place as a whole when the run ends
well (:class:`saa.io.outdir.StagedOutput`); a failed or interrupted run leaves the previous
``OUT`` as it was, and ``OUT`` is only ever a results folder of saa's own
(:func:`saa.io.outdir.claim_output`). The source is checked as a whole before the first
frame (:func:`check_source`). Every warning of the run is logged and listed in
``run.json["warnings"]`` (:mod:`.warnlog`).
"""

from __future__ import annotations

import logging
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence


from .. import __version__
from ..avoid.avoider import COMMAND_COLUMNS, command_row
from ..pipeline.config import PipelineConfig, dump_toml
from ..core.errors import InputError
from ..core.frame import Frame
from ..io.atomic import AtomicFile, CsvSink, write_json
from ..io.decode import chosen, decoded_ahead, decodes_ahead
from ..io.outdir import StagedOutput, claim_output
from ..io.source import CameraSource, Source, open_source
from ..pipeline.pipeline import FrameResult, Pipeline
from .warnlog import WarningList, collecting

log = logging.getLogger(__name__)

DETECTIONS_HEADER = ("frame", "time_s", "x", "y", "score", "statistic", "branch", "bearing_deg", "elevation_deg")
CANDIDATES_HEADER = ("frame", "time_s", "rank", "x", "y", "score", "statistic")
FRAMES_HEADER = ("frame", "time_s", "statistic", "n_detections", "stab_method", "stab_ok",
                 "stab_confidence", "dx_px", "dy_px", "sky_fraction", "ms", "stab_reason")
TRACKS_HEADER = ("frame", "time_s", "track_id", "x", "y", "bearing_deg", "elevation_deg",
                 "bearing_rate_dps", "elevation_rate_dps", "status", "bearing_rate_std_dps",
                 "elevation_rate_std_dps", "hits", "misses", "age", "score")
ALERTS_HEADER = ("frame", "time_s", "track_id", "level", "reason", "los_rate_dps", "los_rate_std_dps",
                 "looming", "ttc_s", "confidence")
COMMANDS_HEADER = ("frame", "time_s") + COMMAND_COLUMNS


@dataclass
class RunSummary:
    """What a run did (also written into run.json)."""

    out: Path
    frames: int = 0
    skipped: list[str] = field(default_factory=list)
    detections: int = 0
    first_detection_frame: int = -1
    first_warning_frame: int = -1
    first_command_frame: int = -1
    wall_s: float = 0.0
    fps: float = 0.0
    timings: dict[str, dict[str, float]] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    statistic: list[float] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    missing: int = 0
    #: Frames a live source (camera, stream) delivered while the pipeline was busy, left out.
    dropped: int = 0


def git_commit() -> str:
    """The git commit of the installed source tree, or 'unknown'."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def _deg(v: float) -> float:
    return math.degrees(v) if v == v else float("nan")


class ResultSinks:
    """The CSV files of one results folder, committed together or not at all."""

    def __init__(self, out: Path, *, tracking: bool, avoidance: bool) -> None:
        self.sinks: dict[str, CsvSink] = {}
        self.out = out
        specs = {"detections.csv": DETECTIONS_HEADER, "candidates.csv": CANDIDATES_HEADER,
                 "frames.csv": FRAMES_HEADER}
        if tracking:
            specs.update({"tracks.csv": TRACKS_HEADER, "alerts.csv": ALERTS_HEADER})
        if avoidance:
            specs["commands.csv"] = COMMANDS_HEADER
        for name, header in specs.items():
            self.sinks[name] = CsvSink(out / name, header)

    def write(self, r: FrameResult, camera: Any) -> None:
        s = self.sinks
        t = round(r.time_s, 6)
        if len(r.detections):
            lam, dl = camera.pixel_to_los(r.detections.xy[:, 0], r.detections.xy[:, 1])
            for i in range(len(r.detections)):
                x, y = r.detections.xy[i]
                s["detections.csv"].write((r.index, t, float(x), float(y), float(r.detections.score[i]),
                                           r.statistic, int(r.detections.branch[i]), _deg(lam[i]), _deg(dl[i])))
        for i in range(len(r.candidates)):
            x, y = r.candidates.xy[i]
            s["candidates.csv"].write((r.index, t, i, float(x), float(y), float(r.candidates.score[i]), r.statistic))
        tr = r.transform
        dx, dy = tr.shift_xy
        s["frames.csv"].write((r.index, t, r.statistic, len(r.detections), tr.method, int(bool(tr.ok)),
                               float(tr.confidence), dx, dy, r.sky_fraction, sum(r.ms.values()), tr.reason))
        if "tracks.csv" in s:
            for k in r.tracks:
                s["tracks.csv"].write((r.index, t, k.track_id, float(k.xy[0]), float(k.xy[1]), _deg(k.bearing),
                                       _deg(k.elevation), _deg(k.bearing_rate), _deg(k.elevation_rate), k.status,
                                       _deg(float(k.rate_std[0])), _deg(float(k.rate_std[1])), k.hits, k.misses,
                                       k.age, float(k.score)))
            for a in r.alerts:
                s["alerts.csv"].write((r.index, t, a.track_id, a.level, a.reason, _deg(a.los_rate),
                                       _deg(a.los_rate_std), a.looming, a.ttc_s, a.confidence))
        if "commands.csv" in s:
            s["commands.csv"].write(list(command_row(r.index, t, r.command).values()))

    def close(self) -> list[str]:
        for s in self.sinks.values():
            s.close()
        return list(self.sinks)

    def abort(self) -> None:
        for s in self.sinks.values():
            s.abort()


def check_source(src: Source, cfg: PipelineConfig, max_frames: int | None = None) -> None:
    """Check the source's state log against its frames and the config, before the first frame.

    ``--stabilise imu`` needs a state log; a log must cover the frames' times (an error) and
    its gaps longer than :meth:`StateLog.gap_tolerance_s` are warnings (the frames in them are
    not stabilised inertially).
    """
    if cfg.stabilise.method == "imu" and src.state is None:
        raise InputError(f"{src.path}: --stabilise imu needs a state log (state.csv in the flight folder, "
                         "or VIDEO_state.csv beside a video)")
    if src.state is None:
        return
    n = src.n_frames
    if n is not None and max_frames is not None:
        n = min(n, max_frames)
    t_last = (n - 1) / src.fps if n else 0.0
    gaps = src.state.check_covers(0.0, t_last, src.fps)
    tol = src.state.gap_tolerance_s(src.fps)
    for a, b in gaps:
        log.warning("%s: time_s: no rows from %.3f s to %.3f s (a gap over the %.3f s tolerance); "
                    "frames there are not stabilised inertially", src.state.path, a, b, tol)


@dataclass
class _Job:
    """What :func:`run`'s set-up prepares for its loop and its finish."""

    src: Source
    cfg: PipelineConfig
    camera: Any
    out: Path
    staged: StagedOutput
    tmp: Path
    pipeline: Pipeline
    sinks: ResultSinks
    summary: RunSummary
    warnings: WarningList
    writer: Any = None
    bar: Any = None
    observers: Sequence[Callable[[Frame, FrameResult], None]] = ()
    decoder: Any = None            # saa.io.decode.DecodedAhead when the source decodes in a worker
    decode_cost_ms: float | None = None   # the first frames' decoding, CPU ms per frame (measured or not)

    def abort(self) -> None:
        self.sinks.abort()
        if self.writer is not None:
            self.writer.abort()
        self.staged.abort()


def _source_paths(source: str | Path | Source) -> list[str]:
    if isinstance(source, Source):
        return [] if isinstance(source, CameraSource) else [str(source.path)]
    return [] if str(source).startswith("camera:") else [str(source)]


def _set_up(source: str | Path | Source, out: str | Path, cfg: PipelineConfig, *, fps: float | None,
            skip_bad_frames: bool, progress: bool | None, video: str | None, max_frames: int | None,
            force: bool, warnings: WarningList) -> _Job:
    """Check the output folder and the whole source, open the staging folder and the sinks."""
    out_path = claim_output(out, manifest="run.json", sources=_source_paths(source), force=force,
                            what="results folder")
    src = source if isinstance(source, Source) else open_source(source, fps=fps, skip_bad_frames=skip_bad_frames)
    w, h = src.frame_size()
    camera = cfg.camera_for(src.camera(), w, h)
    check_source(src, cfg, max_frames)
    pipeline = Pipeline(cfg, camera, state=src.state)
    staged = StagedOutput(out_path)
    tmp = staged.__enter__()
    try:
        sinks = ResultSinks(tmp, tracking=cfg.track_enabled, avoidance=cfg.track_enabled and cfg.avoid_enabled)
    except BaseException:
        staged.abort()
        raise
    job = _Job(src, cfg, camera, out_path, staged, tmp, pipeline, sinks, RunSummary(out=out_path), warnings)
    try:
        if video:
            from ..report.video import AnnotatedVideo

            job.writer = AnnotatedVideo(tmp, camera, fps=src.fps, quality=video)
    except BaseException:
        job.abort()
        raise
    if sys.stderr.isatty() if progress is None else progress:
        from tqdm import tqdm

        job.bar = tqdm(total=src.n_frames if max_frames is None else min(max_frames, src.n_frames or max_frames),
                       unit="frame", desc="saa", dynamic_ncols=True)
    return job


def _loop(job: _Job, max_frames: int | None, on_result: Callable[[FrameResult], None] | None,
          decode_ahead: bool | None = None) -> None:
    """Every frame through the pipeline into the sinks and the observers."""
    summary = job.summary
    t_start = time.perf_counter()
    # a live camera: one frame of look-ahead (each further frame waits for the camera)
    live = isinstance(job.src, CameraSource) or bool(getattr(job.src, "live", False))
    # a recording with the front ahead: decoding in a process of its own (saa.io.decode), so
    # that decode, front and back spread over the two cores, when its decoding is costly enough
    frames: Iterable[Frame] = job.src
    if job.pipeline.pipelined and decode_ahead is None:
        frames, job.decode_cost_ms = chosen(job.src)
    elif job.pipeline.pipelined and decode_ahead and decodes_ahead(job.src):
        frames = decoded_ahead(job.src)
    job.decoder = frames if frames is not job.src else None
    try:
        _frames(job, frames, live, max_frames, on_result, t_start)
    finally:
        if job.decoder is not None:
            job.decoder.close()
    if summary.frames == 0:
        raise InputError(f"{job.src.path}: no usable frames")
    summary.wall_s = time.perf_counter() - t_start
    summary.fps = summary.frames / summary.wall_s if summary.wall_s > 0 else float("inf")


def _frames(job: _Job, frames: Iterable[Frame], live: bool, max_frames: int | None,
            on_result: Callable[[FrameResult], None] | None, t_start: float) -> None:
    """:func:`_loop`'s frames through the pipeline, the sinks and the observers."""
    summary, bar = job.summary, job.bar
    for frame, r in job.pipeline.iterate(frames, lookahead=1 if live else 2):
        job.sinks.write(r, job.camera)
        if job.writer is not None:
            job.writer.write(frame.image, r)
        summary.frames += 1
        summary.statistic.append(r.statistic)
        if len(r.detections):
            summary.detections += len(r.detections)
            if summary.first_detection_frame < 0:
                summary.first_detection_frame = r.index
        if summary.first_warning_frame < 0 and any(a.level == "warning" for a in r.alerts):
            summary.first_warning_frame = r.index
        if summary.first_command_frame < 0 and r.command.active:
            summary.first_command_frame = r.index
        if on_result is not None:
            on_result(r)
        for observe in job.observers:
            observe(frame, r)
        if bar is not None:
            bar.update(1)
            if summary.frames % 10 == 0:
                el = time.perf_counter() - t_start
                bar.set_postfix(fps=f"{summary.frames / el:.1f}", det=summary.detections)
        if max_frames is not None and summary.frames >= max_frames:
            break


def _finish(job: _Job, *, report: bool, truth: str | Path | None) -> None:
    """Close the sinks, write config.toml, run.json and the report, swap the folder into place."""
    src, summary, cfg = job.src, job.summary, job.cfg
    summary.skipped = list(src.skipped)
    summary.missing = int(getattr(src, "missing", 0))
    summary.dropped = int(getattr(src, "dropped", 0))
    summary.timings = job.pipeline.timings()
    summary.files = job.sinks.close()
    if job.writer is not None:
        summary.files.append(job.writer.close())
    summary.warnings = list(job.warnings.messages)
    info = {
        "saa_version": __version__,
        "written_by": "saa run",
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "source": getattr(src, "url", None) or str(src.path),
        "source_meta": src.meta,
        "camera": job.camera.to_dict(),
        "fps_source": src.fps,
        "frames": summary.frames,
        "frames_announced": src.n_frames,
        "skipped_frames": len(summary.skipped),
        "skipped_names": summary.skipped,
        "missing_frames": summary.missing,
        "dropped_frames": summary.dropped,
        "detections": summary.detections,
        "first_detection_frame": summary.first_detection_frame,
        "first_warning_frame": summary.first_warning_frame,
        "first_command_frame": summary.first_command_frame,
        "wall_s": summary.wall_s,
        "fps_end_to_end": summary.fps,
        "decoding": "worker process" if job.decoder is not None else "in turn",
        "decode_cost_ms": job.decode_cost_ms,
        "timings": summary.timings,
        "warnings": summary.warnings,
        "warnings_count": job.warnings.count,
        "config": cfg.to_dict(),
        "stabilise_imu": (job.pipeline.stabiliser.monitor.summary()
                          if getattr(job.pipeline.stabiliser, "monitor", None) is not None else None),
    }
    with AtomicFile(job.tmp / "config.toml") as f:
        f.write(dump_toml(cfg))
    write_json(job.tmp / "run.json", info)
    summary.files += ["config.toml", "run.json"]
    if report:
        from ..report.page import make_report

        truth_path = Path(truth) if truth else (src.path / "truth.csv" if (src.path / "truth.csv").is_file() else None)
        summary.files += make_report(job.tmp, truth_path)
    job.staged.commit()


def run(
    source: str | Path | Source,
    out: str | Path,
    cfg: PipelineConfig | None = None,
    *,
    fps: float | None = None,
    skip_bad_frames: bool = False,
    progress: bool | None = None,
    video: str | None = None,
    report: bool = False,
    truth: str | Path | None = None,
    max_frames: int | None = None,
    on_result: Callable[[FrameResult], None] | None = None,
    force: bool = False,
    observers: Sequence[Callable[[Frame, FrameResult], None]] = (),
    decode_ahead: bool | None = None,
) -> RunSummary:
    """Run the pipeline over ``source`` and write the results folder ``out``.

    Parameters
    ----------
    source : path, ``camera:N`` or Source
        Flight folder, image folder, video file or live camera.
    out : path
        Results folder: created, or replaced as a whole on success when it is an earlier
        results folder (or empty); anything else there is refused unless ``force``.
    cfg : PipelineConfig
        Defaults when None.
    fps : float, optional
        Frame rate override.
    skip_bad_frames : bool
        Skip unreadable frames (and a video's missing tail) with a warning, counted in
        run.json, instead of failing.
    progress : bool, optional
        Progress bar; default: only when stderr is a terminal.
    video : {None, "lossless", "high"}
        Also write ``annotated.mkv`` (FFV1, lossless) or ``annotated.mp4`` (high quality).
    report : bool
        Also write the one-page report (``report.png`` and ``report.html``).
    truth : path, optional
        Flight folder or truth.csv for the report's detection and miss markers
        (default: the source's own truth.csv when it has one).
    max_frames : int, optional
        Stop after this many frames.
    on_result : callable, optional
        Called with every FrameResult (live displays, closed loop).
    force : bool
        Replace whatever is at ``out``.
    observers : sequence of callables
        Each called with ``(frame, result)`` after the frame's rows are written, in the
        loop (the autopilot link, the live monitor, the recorder: :mod:`saa.onboard`);
        an observer must not block (they queue and return). One with an ``attach``
        method gets the :class:`Pipeline` first (the monitor's operator controls).
    decode_ahead : bool, optional
        Decode a file source in a worker process of its own (:mod:`saa.io.decode`) when the
        pipeline runs its front ahead (:attr:`Pipeline.pipelined`); False: in turn, in this
        process (the same results; ``saa bench --only scale`` compares the two); None (the
        default): in the worker when the first frames' decoding costs
        :data:`saa.io.decode.DECODE_AHEAD_MIN_MS` or more per frame (:func:`saa.io.decode.chosen`;
        ``run.json``: ``decoding``, ``decode_cost_ms``).
    """
    cfg = cfg or PipelineConfig()
    with collecting() as warnings:
        job = _set_up(source, out, cfg, fps=fps, skip_bad_frames=skip_bad_frames, progress=progress,
                      video=video, max_frames=max_frames, force=force, warnings=warnings)
        job.observers = tuple(observers)
        try:
            for observe in job.observers:         # those that control the pipeline (the monitor)
                attach = getattr(observe, "attach", None)
                if attach is not None:
                    attach(job.pipeline)
            _loop(job, max_frames, on_result, decode_ahead)
            _finish(job, report=report, truth=truth)
        except BaseException:
            job.abort()
            raise
        finally:
            if job.bar is not None:
                job.bar.close()
    return job.summary
