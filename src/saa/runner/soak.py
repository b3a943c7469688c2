"""A long run that must stay flat in memory and free of NaN (``saa soak``).

The simulator renders an encounter on the fly (no frames on disk) into the same job as
``saa detect`` (:func:`saa.runner.job.run`, results folder and all). Every
``sample_every`` frames the resident memory of this process and of its children (the
pipeline's forked front worker) is read from ``/proc``; every frame's statistic and every
detection's and track's position and line of sight must be finite. The default, 54,000
frames at 15 fps, is one hour of flight. The verdict: no non-finite value, and resident
memory after the warm-up (the first sample) grown by less than ``max_growth_mib``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ..core.frame import Frame
from ..io.atomic import write_json
from ..pipeline.config import PipelineConfig
from ..pipeline.pipeline import FrameResult
from .job import run


def _rss_mib(pid: int | str = "self") -> float:
    try:
        with open(f"/proc/{pid}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError, IndexError):
        return math.nan


def _children() -> list[int]:
    kids: list[int] = []
    try:
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/children") as fh:
                kids += [int(p) for p in fh.read().split()]
    except OSError:
        pass
    return kids


def memory_mib() -> tuple[float, float]:
    """Resident memory (MiB) of this process and of its child processes together."""
    return _rss_mib(), float(sum(_rss_mib(p) for p in _children()))


def _finite(r: FrameResult) -> bool:
    vals = [np.asarray([r.statistic], float), np.asarray(r.detections.xy, float)]
    for k in r.tracks:
        vals.append(np.asarray([k.xy[0], k.xy[1], k.bearing, k.elevation], float))
    return all(np.isfinite(v).all() for v in vals)


def soak(out: str | Path, *, frames: int = 54000, size: tuple[int, int] = (160, 120), fps: float = 15.0,
         scenario: str = "head-on", seed: int = 0, sample_every: int = 1000, max_growth_mib: float = 20.0,
         cfg: PipelineConfig | None = None, progress: bool | None = None, force: bool = False,
         report: Callable[[dict[str, float]], None] | None = None) -> dict[str, Any]:
    """Run the soak (module docstring); write ``OUT/soak.json`` beside the results and return it.

    ``report`` is called with every memory sample as it is taken.
    """
    from ..sim import make_scenario
    from ..sim.simulator import SimSource

    scn = make_scenario(scenario, duration_s=frames / fps, fps=fps, width=size[0], height=size[1])

    class _Source(SimSource):
        """The simulator's frames, its truth and state lists emptied as it goes (not kept)."""

        def __iter__(self) -> Iterator[Frame]:
            for frame in super().__iter__():
                self.sim.truth.clear()
                self.sim.state_rows.clear()
                yield frame

    src = _Source(scn, seed=seed)
    samples: list[dict[str, float]] = []
    bad: list[int] = []
    count = [0]

    def on_result(r: FrameResult) -> None:
        count[0] += 1
        if not _finite(r):
            bad.append(r.index)
        if count[0] == 1 or count[0] % sample_every == 0:
            own, kids = memory_mib()
            samples.append({"frame": count[0], "rss_mib": own, "children_rss_mib": kids,
                            "non_finite_frames": len(bad), "wall_s": time.perf_counter() - t0})
            if report is not None:
                report(samples[-1])

    t0 = time.perf_counter()
    summary = run(src, out, cfg, progress=progress, on_result=on_result, max_frames=frames, force=force)
    own, kids = memory_mib()
    samples.append({"frame": count[0], "rss_mib": own, "children_rss_mib": kids, "after_finish": 1})
    first = next((s for s in samples if s["frame"] >= sample_every), samples[0])
    last = samples[-2] if len(samples) > 1 else samples[-1]       # before the results were committed
    growth = (last["rss_mib"] + last["children_rss_mib"]) - (first["rss_mib"] + first["children_rss_mib"])
    result = {
        "frames": summary.frames, "size": list(size), "fps_source": fps, "scenario": scenario, "seed": seed,
        "wall_s": time.perf_counter() - t0, "fps_end_to_end": summary.fps,
        "rss_start_mib": first["rss_mib"] + first["children_rss_mib"],
        "rss_end_mib": last["rss_mib"] + last["children_rss_mib"],
        "growth_mib": growth, "max_growth_mib": max_growth_mib,
        "non_finite_frames": len(bad), "first_non_finite_frames": bad[:20],
        "warnings": summary.warnings, "samples": samples,
        "passed": not bad and growth < max_growth_mib and summary.frames == frames,
    }
    write_json(Path(out) / "soak.json", result)
    return result
