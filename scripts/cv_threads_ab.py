#!/usr/bin/env python3
"""Per-stage CPU time of the pipeline with OpenCV on one thread against OpenCV's default pool.

``cv_threads_ab.py [--size WxH] [--frames N] [--passes P]`` builds the default pipeline twice
(``Pipeline.step``, the pipeline's own worker threads off) and runs both over the same in-memory
frames (:func:`saa.bench.scale.sky_frames`), pass by pass in alternating order, one with
``cv2.setNumThreads(1)`` and one with OpenCV's default (one thread per core). Each stage is
timed by the CPU time of the whole process (``time.process_time``), so the work OpenCV hands to
its own worker threads counts; the wall time per frame is printed beside it. Prints each stage's
median over the passes (ms per frame), one thread against the default, and the sum.
``--run`` times ``Pipeline.run`` instead (the front ahead in a worker process, a new pipeline
per pass): the wall time per frame and the CPU time of both processes
(``resource.getrusage``, the worker counted once it has exited).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import types

import cv2
import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="2448x2048", help="frame size WxH (default 2448x2048)")
    ap.add_argument("--frames", type=int, default=8, help="frames per pass")
    ap.add_argument("--passes", type=int, default=3, help="timed passes per setting (median)")
    ap.add_argument("--run", action="store_true", help="time Pipeline.run (wall, CPU of both processes)")
    a = ap.parse_args()
    if a.run:
        return _run(a)
    from saa.bench.scale import sky_frames
    from saa.core.camera import Camera
    from saa.pipeline import pipeline as pl, stages
    from saa.pipeline.config import PipelineConfig
    stages.time = types.SimpleNamespace(perf_counter=time.process_time)
    w, h = (int(v) for v in a.size.lower().split("x"))
    frames = sky_frames(a.frames, (h, w))
    cam = Camera.from_hfov(51.0, w, h)
    default = cv2.getNumThreads()
    if default <= 1:
        print("OpenCV runs on one thread here already (cv2.getNumThreads() = 1): nothing to compare")
        return 0
    settings = (1, default)
    pipes = {n: pl.Pipeline(PipelineConfig(), cam, threads=False) for n in settings}
    res: dict[int, list[list[float]]] = {n: [] for n in settings}
    for k in range(a.passes + 1):                     # pass 0 warms both up
        for n in (settings if k % 2 else settings[::-1]):
            cv2.setNumThreads(n)
            p = pipes[n]
            p.reset()
            t0 = time.perf_counter()
            for f in frames:
                p.step(f)
            wall = (time.perf_counter() - t0) / len(frames) * 1e3
            t = p.timings()
            if k:
                res[n].append([t[s]["ms_per_frame"] for s in pl.STAGES] + [wall])
    cv2.setNumThreads(default)
    med = {n: np.median(np.array(r), axis=0) for n, r in res.items()}
    print(f"{w}x{h}: process CPU ms per frame, median of {a.passes} passes of {a.frames} frames")
    print(f"{'stage':10s} {'1 thread':>9s} {f'{default} (default)':>13s} {'ratio':>7s}")
    for i, s in enumerate(pl.STAGES):
        one, dflt = med[1][i], med[default][i]
        print(f"{s:10s} {one:9.2f} {dflt:13.2f} {dflt / one if one else float('nan'):7.2f}")
    one, dflt = med[1][:-1].sum(), med[default][:-1].sum()
    print(f"{'sum':10s} {one:9.2f} {dflt:13.2f} {dflt / one:7.2f}")
    print(f"{'wall':10s} {med[1][-1]:9.2f} {med[default][-1]:13.2f} {med[default][-1] / med[1][-1]:7.2f}")
    return 0


def _cpu_s() -> float:
    """User + system CPU seconds of this process and of its exited children."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _run(a: argparse.Namespace) -> int:
    """``--run``: ``Pipeline.run`` with OpenCV on one thread and on its pool, alternating passes."""
    from saa.bench.scale import sky_frames
    from saa.core.camera import Camera
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline
    w, h = (int(v) for v in a.size.lower().split("x"))
    frames = sky_frames(a.frames, (h, w))
    cam = Camera.from_hfov(51.0, w, h)
    default = cv2.getNumThreads()
    settings = (1, default)
    res: dict[int, list[tuple[float, float]]] = {n: [] for n in settings}
    for k in range(a.passes + 1):                     # pass 0 warms both up
        for n in (settings if k % 2 else settings[::-1]):
            cv2.setNumThreads(n)
            p = Pipeline(PipelineConfig(), cam)
            c0, t0 = _cpu_s(), time.perf_counter()
            for _ in p.run(frames):
                pass
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
            if k:
                res[n].append((wall * 1e3 / len(frames), cpu * 1e3 / len(frames)))
    cv2.setNumThreads(default)
    print(f"{w}x{h}: Pipeline.run, median of {a.passes} passes of {a.frames} frames (ms per frame)")
    for n in settings:
        r = np.median(np.array(res[n]), axis=0)
        print(f"cv2 threads {n}: wall {r[0]:.2f}, CPU of both processes {r[1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
