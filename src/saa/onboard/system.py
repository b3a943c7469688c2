"""Wire the onboard parts to a run: ``saa run --mavlink/--avoid/--monitor/--record`` and ``saa record``.

:func:`run_onboard` opens the source, the link (the frames then take their attitude from
it: :class:`saa.onboard.link.LinkedSource`), the recorder and the monitor, runs
:func:`saa.runner.job.run` with them as per-frame observers, and closes them in reverse
order whatever happens (the link returns the vehicle to its mission first). Each part's
figures (messages per second, viewer frame rate, recorder frames and drops) are returned
and written to ``OUT/onboard.json``.
:func:`record` is ``saa record``: frames from a source into a recording, with no pipeline.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from ..io.atomic import write_json
from ..io.source import Source, open_source
from ..pipeline.config import PipelineConfig


def run_onboard(source: str | Path | Source, out: str | Path, cfg: PipelineConfig, *, mavlink: str | None = None,
                avoid: bool = False, monitor: str | None = None, record: str | Path | None = None,
                token: str | None = None, link_kw: dict[str, Any] | None = None, fps: float | None = None,
                skip_bad_frames: bool = False, **run_kw: Any) -> tuple[Any, dict[str, Any]]:
    """Run with the onboard parts; ``(RunSummary, figures)``."""
    from ..runner.job import run

    src = source if isinstance(source, Source) else open_source(source, fps=fps, skip_bad_frames=skip_bad_frames)
    parts: list[tuple[str, Any]] = []
    observers: list[Any] = []
    figures: dict[str, Any] = {}
    try:
        link = None
        if mavlink:
            from .link import LinkedSource, MavlinkLink

            link = MavlinkLink(mavlink, avoid=avoid, **(link_kw or {})).start()
            parts.append(("mavlink", link))
            src = LinkedSource(src, link)
            observers.append(link)
            print(f"saa: mavlink {mavlink}: vehicle {link.vehicle} ({'avoidance commands on' if avoid else 'alerts only'})",
                  file=sys.stderr)
        if record:
            from .recorder import FlightRecorder

            rec = FlightRecorder(record, src.frame_size(), src.fps, dict(src.meta), state=src.state,
                                 extras=getattr(src, "extras", None), source=str(src.path))
            parts.append(("recorder", rec))
            observers.append(rec)
        if monitor:
            from .monitor import Monitor

            mon = Monitor(monitor, token=token, link=link).start()
            parts.append(("monitor", mon))
            observers.append(mon)
            mon.announce()
        summary = run(src, out, cfg, observers=observers, **run_kw)
    finally:
        for name, part in reversed(parts):
            figures[name] = part.close()
    if getattr(src, "no_attitude", 0):
        figures.setdefault("mavlink", {})["frames_without_attitude"] = src.no_attitude
    figures["pipeline_fps"] = round(summary.fps, 2)
    write_json(Path(out) / "onboard.json", figures)
    summary.files.append("onboard.json")
    return summary, figures


def record(source: str | Path, out: str | Path, *, fps: float | None = None, max_frames: int | None = None,
           realtime: bool = False, codec: str = "png") -> dict[str, Any]:
    """``saa record``: every frame of ``source`` into the recording ``out``; the recorder's figures.

    ``realtime`` paces a file source at its frame rate, as a camera delivers (the recorder's
    queue then sees the live timing: drops are counted, never waited for).
    """
    from ..io.source import CameraSource
    from .recorder import FlightRecorder

    src = open_source(source, fps=fps)
    live = realtime or isinstance(src, CameraSource)
    rec = FlightRecorder(out, src.frame_size(), src.fps, dict(src.meta), state=src.state, source=str(src.path),
                         block=not live, codec=codec)
    n = 0
    t0 = time.monotonic()
    try:
        for frame in src:
            if realtime:
                pause = t0 + n / src.fps - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
            rec(frame)
            n += 1
            if max_frames is not None and n >= max_frames:
                break
    finally:
        figures = rec.close()
    figures["source_frames"] = n
    figures["source_dropped"] = int(getattr(src, "dropped", 0))
    figures["fps_achieved"] = round(n / max(time.monotonic() - t0, 1e-9), 2)
    return figures


def print_figures(figures: dict[str, Any]) -> None:
    """One line per onboard part."""
    m = figures.get("mavlink")
    if m and "sent_per_s" in m:
        rates = ", ".join(f"{k} {v}/s" for k, v in sorted(m["sent_per_s"].items()))
        print(f"mavlink: sent {rates}; received {sum(m['received'].values())} messages; "
              f"{m['bad_messages']} bad; link lost {m['link_losses']} time(s)")
    r = figures.get("recorder")
    if r:
        print(f"recorder: {r['frames']} frames, {r['dropped']} dropped"
              + (f", writer {r['write_fps']} fps" if r.get("write_fps") else "") + (f"; {r['fault']}" if r.get("fault") else ""))
    v = figures.get("monitor")
    if v:
        print(f"monitor: {v['frames_served']} frames served ({v['viewer_fps'] or 0} fps to the viewer)")


__all__ = ["run_onboard", "record", "print_figures"]
