"""The tile-local filter on frames with ground: empty tile rows held at the prior or propagated.

The bench's cloudy sky frames (:func:`saa.bench.scale.sky_frames`) with the lower
:data:`GROUND` of each frame replaced by a dark textured ground, through the default pipeline
(``Pipeline.step``, every worker thread off): the sky mask zeroes ``Y`` on the ground, so whole
tile rows of the filter's input are zero. Two pipelines, ``tbd.local_skip_empty`` off (the
baseline) and on, run over the same frames in alternating passes; each row is the median pass
of the temporal filter's CPU time per frame (``time.thread_time`` of the calling thread) and of
the whole pipeline's stage work. The note gives the sky fraction of the frames and the largest
difference of the filter's statistic between the two.
"""

from __future__ import annotations

import time
import types

import cv2
import numpy as np

from . import BenchRow
from ..core.camera import Camera
from ..core.frame import Frame
from ..pipeline import stages as _stages
from ..pipeline.config import PipelineConfig
from ..pipeline.pipeline import Pipeline
from .scale import sky_frames

GROUP = "ground"
#: Share of the frame's rows below the horizon.
GROUND = 0.4
#: Frame size (height, width).
SHAPE = (768, 1024)
PASSES = 3


def ground_frames(n: int, shape: tuple[int, int] = SHAPE, *, seed: int = 0) -> list[Frame]:
    """:func:`saa.bench.scale.sky_frames` with the lower :data:`GROUND` of the rows a dark
    textured ground (grey 40-90, a fixed texture moving with the frames' jitter)."""
    h, w = shape
    rng = np.random.default_rng([seed, 2])
    tex = cv2.resize(rng.uniform(40, 90, (h // 8 + 8, w // 8 + 8)).astype(np.float32),
                     (w + 64, h + 64), interpolation=cv2.INTER_LINEAR)
    top = int(round(h * (1 - GROUND)))
    out = []
    for f in sky_frames(n, shape, seed=seed):
        img = f.image.copy()
        k = f.index
        img[top:] = np.clip(tex[32 + top + k % 3:32 + h + k % 3, 32:32 + w], 0, 255).astype(np.uint8)
        out.append(Frame(f.index, f.time_s, img))
    return out


def run(quick: bool) -> list[BenchRow]:
    shape = SHAPE
    frames = ground_frames(12 if quick else 40, shape)
    cam = Camera.from_hfov(51.0, shape[1], shape[0])
    base = PipelineConfig().with_stage("stabilise", method="none")
    cfgs = [base, base.with_stage("tbd", local_skip_empty=True)]
    saved = _stages.time
    _stages.time = types.SimpleNamespace(perf_counter=time.thread_time)     # stage CPU time
    try:
        pipes = [Pipeline(c, cam, threads=False) for c in cfgs]
        for p in pipes:
            for f in frames:
                p.step(f)
        res: list[list[tuple[float, float]]] = [[], []]
        stat_diff, sky = 0.0, []
        for _ in range(1 if quick else PASSES):
            for p in pipes:
                p.reset()
            for f in frames:
                r = [p.step(f) for p in pipes]
                stat_diff = max(stat_diff, abs(r[0].statistic - r[1].statistic))
                sky.append(r[0].sky_fraction)
            for p, out in zip(pipes, res):
                t = p.timings()
                out.append((t["tbd"]["ms_per_frame"], t["total"]["ms_per_frame"]))
    finally:
        _stages.time = saved
    (b_tbd, b_all), (n_tbd, n_all) = (np.median(np.asarray(r), axis=0) for r in res)
    note = (f"sky fraction {np.mean(sky):.2f}; stage work {n_all:.2f} ms against {b_all:.2f} ms "
            f"propagated; largest statistic difference {stat_diff:.2g}")
    name = (f"temporal filter, {shape[1]}x{shape[0]} with {100 * GROUND:.0f} % ground, empty tile rows "
            "held at the prior (baseline: propagated)")
    return [BenchRow(GROUP, name, float(n_tbd), baseline_ms=float(b_tbd), note=note)]
