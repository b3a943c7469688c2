"""How the pipeline's cost grows: frame size, number of targets, decoding, the memory floor.

Rows, all measured in one run on in-memory frames (:func:`saa.bench.pipeline.synthetic_frames`
style: sky gradient, soft clouds, noise, dim targets):

* ``scale``: the default pipeline at 0.3, 0.8, 2 and 5 MP. ``ms_per_frame`` is the total stage
  work of :meth:`~saa.pipeline.pipeline.Pipeline.step` with every worker thread off (the sum
  over both cores when the front runs ahead), the note gives each stage and the wall time of
  :meth:`~saa.pipeline.pipeline.Pipeline.run` (front ahead in a worker process) and the
  memory floor: one read and one write of the frame (``np.copyto`` of a uint8 frame), each
  stage's time given as a multiple of it (how many frame-passes the stage costs);
* ``targets``: 0, 1, 4 and 16 targets at 1024x768 (total stage work);
* ``decode`` and ``e2e``: a PNG flight folder against the same frames as a lossless FFV1
  Matroska file, decoding alone and decoding plus :meth:`~saa.pipeline.pipeline.Pipeline.run`
  end to end, the decoding in turn, on a thread or in a worker process of its own; ``saa
  detect``'s run end to end at 5 MP with its peak memory (:mod:`saa.bench.endtoend`).

The peak resident memory of the process after the largest frame size is in that row's note.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from . import BenchRow, time_ms
from ..core.camera import Camera
from ..core.frame import Frame
from ..pipeline.config import PipelineConfig
from ..pipeline.pipeline import STAGES, Pipeline

GROUP = "scale"
#: (label, (height, width)): VGA, the chapter's 1024x768, 2 MP, the AOT challenge's 5 MP sensor.
SIZES = (("0.3 MP 640x480", (480, 640)), ("0.8 MP 1024x768", (768, 1024)),
         ("2 MP 1600x1200", (1200, 1600)), ("5 MP 2448x2048", (2048, 2448)))
TARGETS = (0, 1, 4, 16)
#: The frame size of the ``decode`` and ``e2e`` rows on recordings (the 5 MP row: ``SIZES[-1]``).
E2E = (768, 1024)


def sky_frames(n: int, shape: tuple[int, int], *, targets: int = 1, seed: int = 0) -> list[Frame]:
    """``n`` frames of a cloudy sky with ``targets`` dim dark dots drifting, 0.5 px jitter."""
    rng = np.random.default_rng(seed)
    h, w = shape
    ys = np.linspace(0, 1, h + 40, dtype=np.float32)[:, None]
    big = np.broadcast_to(150 + 40 * ys, (h + 40, w + 40)).astype(np.float32)
    low = rng.standard_normal((12, 16)).astype(np.float32)
    big += 35 * np.clip(cv2.resize(low, (w + 40, h + 40), interpolation=cv2.INTER_CUBIC) - 0.3, 0, None)
    place = np.random.default_rng([seed, 1])           # the same sky whatever the targets
    start = place.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h], (targets, 2))
    vel = place.uniform(-0.3, 0.3, (targets, 2))
    frames = []
    for k in range(n):
        dx, dy = rng.normal(0, 0.5, 2)
        M = np.float32([[1, 0, -20 + dx], [0, 1, -20 + dy]])
        img = cv2.warpAffine(big, M, (w, h), flags=cv2.INTER_LINEAR)
        img += rng.standard_normal((h, w), dtype=np.float32) * 2.0
        for x, y in start + k * vel:
            cv2.circle(img, (int(x), int(y)), 1, float(img[int(y), int(x)] - 12), -1)
        frames.append(Frame(k, k / 15.0, np.clip(img, 0, 255).astype(np.uint8)))
    return frames


def _stage_work(frames: list[Frame], cam: Camera) -> tuple[float, dict[str, float]]:
    """Total and per-stage ms per frame of ``step()`` with every worker thread off, after one
    pass of warm-up."""
    p = Pipeline(PipelineConfig(), cam, threads=False)
    for f in frames:
        p.step(f)
    p.reset()
    for f in frames:
        p.step(f)
    t = p.timings()
    return t["total"]["ms_per_frame"], {s: t[s]["ms_per_frame"] for s in STAGES if s in t}


def _run_wall(frames: list[Frame], cam: Camera) -> float:
    """Wall ms per frame of ``Pipeline.run`` (front ahead) over ``frames``, second pass."""
    p = Pipeline(PipelineConfig(), cam)
    ms = 0.0
    for _ in range(2):
        p.reset()
        t0 = time.perf_counter()
        for _ in p.run(frames):
            pass
        ms = (time.perf_counter() - t0) * 1e3 / len(frames)
    return ms


def _floor_ms(frames: list[Frame]) -> float:
    """One read and one write of a uint8 frame (the memory-bandwidth floor of a full pass),
    the source cycling through ``frames`` so that it is not all in the cache."""
    b = np.empty_like(frames[0].image)
    i = [0]

    def copy() -> None:
        np.copyto(b, frames[i[0]].image)
        i[0] = (i[0] + 1) % len(frames)

    return time_ms(copy, repeat=60, warmup=len(frames))


def _decode_rows(frames: list[Frame], cam: Camera, rounds: int) -> list[BenchRow]:
    """PNG folder vs FFV1 .mkv: decoding alone and end to end, the decoding in turn, on a
    thread and in a worker process (:func:`saa.bench.endtoend.format_rows`)."""
    from .endtoend import format_rows, write_ffv1, write_png

    with tempfile.TemporaryDirectory(prefix="saa-bench-") as tmp:
        png = write_png(frames, Path(tmp) / "png")
        mkv = write_ffv1(frames, Path(tmp) / "flight.mkv")
        rows = format_rows(png, "PNG flight folder", cam, rounds)
        if mkv.exists():
            rows += format_rows(mkv, "FFV1 .mkv (lossless)", cam, rounds)
    return rows


def run(quick: bool) -> list[BenchRow]:
    n = 12 if quick else 40
    rows = []
    for label, shape in SIZES:
        frames = sky_frames(n, shape)
        cam = Camera.from_hfov(51.0, shape[1], shape[0])
        work, parts = _stage_work(frames, cam)
        wall = _run_wall(frames, cam)
        floor = _floor_ms(frames)
        stages = ", ".join(f"{s} {v:.2f} ({v / floor:.0f}x floor)" for s, v in parts.items())
        note = f"run() {wall:.2f} ms ({1e3 / wall:.0f} fps); floor {floor:.3f} ms; stages: {stages}"
        if shape == SIZES[-1][1]:
            note += f"; peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB"
        rows.append(BenchRow(GROUP, f"total stage work, {label}", work, note=note))
        del frames
    cam = Camera.from_hfov(51.0, 1024, 768)
    for k in TARGETS:
        work, parts = _stage_work(sky_frames(n, (768, 1024), targets=k, seed=1), cam)
        rows.append(BenchRow("targets", f"total stage work, {k} target(s), 1024x768", work,
                             note=", ".join(f"{s} {v:.2f}" for s, v in parts.items())))
    h, w = E2E
    rows += _decode_rows(sky_frames(24 if quick else 120, E2E), Camera.from_hfov(51.0, w, h), 1 if quick else 3)
    from .endtoend import large_rows

    label, shape = SIZES[-1]
    rows += large_rows(sky_frames(8 if quick else 30, shape), label, 1 if quick else 2)
    return rows
