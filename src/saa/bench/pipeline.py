"""Whole-pipeline benchmark: frames per second end to end from decoded 1024x768 frames.

The frames are made in memory (sky gradient, soft clouds, sensor noise, a dim
dark target drifting, small platform jitter), so the figure excludes decoding
and disk I/O, as the issue asks ("from decoded frames"). The ``run()`` rows go
through :meth:`saa.pipeline.pipeline.Pipeline.run` (what ``saa run`` uses: the front
stages of the next two frames in a forked worker process while this frame's back
stages run); the ``step()`` rows call :meth:`~saa.pipeline.pipeline.Pipeline.step` frame by
frame (live use, closed loop). With the front ahead, the per-stage figures are
each thread's own wall time, so they add up to more than the frame time.
Each row is the median of :data:`PASSES` passes over the frames (one with ``--quick``).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from ..core.camera import Camera
from ..enhance.clutter import ClutterConfig
from ..pipeline.config import PipelineConfig
from ..core.frame import Frame
from ..pipeline.pipeline import STAGES, TUNE_FRAMES, Pipeline
from . import BenchRow

#: Passes over the frames per row; the median pass is reported (this 2-core VM's run-to-run
#: spread is about 10 %).
PASSES = 3


def synthetic_frames(n: int, shape: tuple[int, int] = (768, 1024), *, seed: int = 0,
                     clouds: bool = True, jitter_px: float = 0.5) -> list[Frame]:
    """``n`` decoded frames of a cloudy sky with one dim target."""
    rng = np.random.default_rng(seed)
    h, w = shape
    big = np.zeros((h + 40, w + 40), np.float32)
    ys = np.linspace(0, 1, h + 40, dtype=np.float32)[:, None]
    big += 150 + 40 * ys
    if clouds:
        low = rng.standard_normal((12, 16)).astype(np.float32)
        field = cv2.resize(low, (w + 40, h + 40), interpolation=cv2.INTER_CUBIC)
        big += 35 * np.clip(field - 0.3, 0, None)
    frames = []
    for k in range(n):
        dx, dy = rng.normal(0, jitter_px, 2)
        M = np.float32([[1, 0, -20 + dx], [0, 1, -20 + dy]])
        img = cv2.warpAffine(big, M, (w, h), flags=cv2.INTER_LINEAR)
        img += rng.standard_normal((h, w), dtype=np.float32) * 2.0
        x, y = 400 + 0.2 * k, 300 + 0.1 * k
        cv2.circle(img, (int(x), int(y)), 1, float(img[int(y), int(x)] - 12), -1)
        frames.append(Frame(k, k / 15.0, np.clip(img, 0, 255).astype(np.uint8)))
    return frames


def run(quick: bool) -> list[BenchRow]:
    n = 30 if quick else 150
    frames = synthetic_frames(n)
    cam = Camera.from_hfov(51.0, 1024, 768)
    rows = []
    chapter = (PipelineConfig().with_stage("tbd", filter="bank")
               .with_stage("enhance", clutter=ClutterConfig(enabled=False)))
    full_prc = PipelineConfig().with_stage("stabilise", prc_level=0)
    for label, cfg, threads, ahead, base in (
        ("pipeline, default (auto stabilise, clutter front end + local), run()", PipelineConfig(), "auto", True,
         full_prc),
        ("pipeline, default, run(): OpenCV's threads shared by the two processes", PipelineConfig(), "auto", True,
         "pool"),
        ("pipeline, default, run(), front 1 frame ahead on a thread", PipelineConfig(), "auto", "thread", None),
        ("pipeline, default, step() frame by frame", PipelineConfig(), "auto", False, None),
        ("pipeline, default, step(), worker threads on", PipelineConfig(), True, False, None),
        ("pipeline, default, step(), no worker threads", PipelineConfig(), False, False, None),
        ("pipeline, stabilise=none, run()", PipelineConfig().with_stage("stabilise", method="none"), "auto", True,
         None),
        ("pipeline, chapter chain (bottom-hat + bank), run()", chapter, "auto", True, None),
    ):
        lookahead = 1 if ahead == "thread" else 2   # "thread": the front one frame ahead on a thread
        pipes = [Pipeline(c, cam, threads=threads, ahead="thread" if ahead == "thread" else "auto")
                 for c in ([cfg] if base is None else [cfg, cfg if base == "pool" else base])]
        if base == "pool":                 # the baseline: OpenCV's own pool in each process
            pipes[1].opencv_threads = cv2.getNumThreads()
        for p in pipes:
            for f in frames[:TUNE_FRAMES + 2]:   # warm-up; threads="auto" settles within TUNE_FRAMES
                p.step(f)
        passes: list[list[tuple[float, dict]]] = [[] for _ in pipes]
        for _ in range(1 if quick else PASSES):
            for p, out in zip(pipes, passes):   # with a baseline: its passes alternate with these
                p.reset()
                t0 = time.perf_counter()
                if ahead:                  # Pipeline.run: the front stages ahead (worker process)
                    for _ in p.run(frames, lookahead=lookahead):
                        pass
                else:
                    for f in frames:
                        p.step(f)
                out.append(((time.perf_counter() - t0) * 1e3 / len(frames), p.timings()))
        for out in passes:
            out.sort(key=lambda x: x[0])
        p = pipes[0]
        wall, tim = passes[0][len(passes[0]) // 2]          # the median pass
        parts = ", ".join(f"{s} {tim[s]['ms_per_frame']:.2f}" for s in STAGES if s in tim)
        how = "in a worker process" if p._fork_ahead() else "on a worker thread"
        mode = (f"front {lookahead} frame(s) ahead {how}, stage threads off" if ahead and p.pipelined
                else "threads on" if p.threads_on else "threads off")
        note = f"{mode}; ms/stage: {parts}"
        base_ms = float("nan")
        if base is not None:
            base_ms, btim = passes[1][len(passes[1]) // 2]
            note += (f"; baseline: OpenCV's pool of {pipes[1].opencv_threads} threads in each process"
                     if base == "pool" else
                     f"; baseline: projection correlation on the full frame (stabilise.prc_level = 0), "
                     f"stabilise {btim['stabilise']['ms_per_frame']:.2f} ms/frame")
        rows.append(BenchRow("pipeline", label, wall, baseline_ms=base_ms, note=note))
    return rows
