#!/usr/bin/env python3
"""Per-kernel CPU time of the pipeline's back half: sky mask, temporal filter, detection, tracking.

``back_kernels.py [--size WxH] [--targets K] [--frames N] [--top M]`` runs the default pipeline
(``Pipeline.step``, every worker thread off) over in-memory frames
(:func:`saa.bench.scale.sky_frames`), once to warm up and once timed. In the timed pass every
OpenCV call made by the back-half modules (``saa.tbd.local``, ``saa.enhance.skymask``,
``saa.detect.*``, the pipeline's ground zeroing) and every listed Python function is charged
the CPU time of the calling thread (``time.thread_time``), under the module that made it
(``tbd.local:sepFilter2D``); the Python functions' times include the calls they make. Prints
the process CPU time per frame beside the calling thread's (the difference is the work of
OpenCV's own worker threads, ``--cv-threads``), each stage's ms per frame, then the kernels,
largest first, ms per frame and calls per frame. The wrappers add about a microsecond per call:
the figures of kernels called many times per frame are upper bounds.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import sys
import time
import types

ROOT_MODULES = ("saa.tbd.local", "saa.tbd.base", "saa.enhance.skymask", "saa.detect.peaks",
                "saa.detect.photometry", "saa.detect.tiles", "saa.detect.detector",
                "saa.detect.hold", "saa.pipeline.pipeline")
FUNCTIONS = (("saa.tbd.local", "positive_scale"), ("saa.tbd.local", "_affine_exp"),
             ("saa.tbd.local", "LocalHMMFilter._advance"), ("saa.tbd.local", "LocalHMMFilter.step"),
             ("saa.tbd.local", "_Grid.sums"), ("saa.tbd.local", "_Grid.scale_tiles"),
             ("saa.tbd.local", "_Grid.peaks"), ("saa.tbd.local", "_Grid.tile_product"),
             ("saa.tbd.local", "_Grid.image_sums"), ("saa.tbd.base", "check_frame"),
             ("saa.enhance.skymask", "cell_features"), ("saa.enhance.skymask", "groundness"),
             ("saa.enhance.skymask", "_column_boundary"), ("saa.enhance.skymask", "ground_supported"),
             ("saa.enhance.skymask", "boundary_to_mask"), ("saa.enhance.skymask", "SkyMasker._mask_out"),
             ("saa.detect.detector", "Detector.step"), ("saa.detect.detector", "Detector.candidates"),
             ("saa.detect.peaks", "find_peaks"), ("saa.detect.photometry", "blob_measure"),
             ("saa.detect.persistence", "Persistence.step"), ("saa.detect.hold", "ResolvedHold.step"),
             ("saa.track.tracker", "Tracker.step"),
             ("saa.pipeline.pipeline", "Pipeline._mask_ground"), ("saa.pipeline.pipeline", "Pipeline._zero_ground"))

SPENT: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
ON = [False]


def _timed(name: str, fn):
    def wrapper(*a, **k):
        if not ON[0]:
            return fn(*a, **k)
        t = time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            s = SPENT[name]
            s[0] += time.thread_time() - t
            s[1] += 1
    wrapper.__wrapped__ = fn
    return wrapper


class _TimedModule(types.ModuleType):
    """A stand-in for ``cv2`` inside one module: each function call timed under ``prefix:name``."""

    def __init__(self, real, prefix: str) -> None:
        super().__init__(real.__name__)
        self._real, self._prefix = real, prefix

    def __getattr__(self, name: str):
        v = getattr(self._real, name)
        return _timed(f"{self._prefix}:{name}", v) if callable(v) and not isinstance(v, type) else v


def instrument(also: tuple[str, ...] = ()) -> None:
    import cv2
    for m in ROOT_MODULES + tuple(also):
        mod = importlib.import_module(m)
        if getattr(mod, "cv2", None) is cv2:
            mod.cv2 = _TimedModule(cv2, m.removeprefix("saa."))
    for m, qual in FUNCTIONS:
        mod = importlib.import_module(m)
        owner, _, attr = qual.rpartition(".")
        obj = getattr(mod, owner) if owner else mod
        label = f"{m.removeprefix('saa.')}.{qual}()"
        setattr(obj, attr, _timed(label, getattr(obj, attr)))
        if not owner:          # names imported elsewhere: patch the importers too
            for other in list(sys.modules.values()):
                if other is not mod and getattr(other, "__name__", "").startswith("saa.") \
                        and getattr(other, attr, None) is getattr(obj, attr).__wrapped__:
                    setattr(other, attr, getattr(obj, attr))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--targets", type=int, default=1)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--cv-threads", type=int, default=None, metavar="N",
                    help="cv2.setNumThreads(N) first (default: OpenCV's own choice, one per core)")
    ap.add_argument("--also", nargs="*", default=[], metavar="MODULE",
                    help="more modules whose OpenCV calls are timed (e.g. saa.enhance.clutter.front)")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.lower().split("x"))
    import cv2
    if a.cv_threads is not None:
        cv2.setNumThreads(a.cv_threads)
    from saa.bench.scale import sky_frames
    from saa.core.camera import Camera
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline import pipeline as pl, stages
    instrument(tuple(a.also))
    stages.time = types.SimpleNamespace(perf_counter=time.thread_time)
    frames = sky_frames(a.frames, (h, w), targets=a.targets)
    p = pl.Pipeline(PipelineConfig(), Camera.from_hfov(51.0, w, h), threads=False)
    for f in frames:
        p.step(f)
    p.reset()
    ON[0] = True
    cpu0, main0 = time.process_time(), time.thread_time()
    for f in frames:
        p.step(f)
    cpu, main = time.process_time() - cpu0, time.thread_time() - main0
    ON[0] = False
    t = p.timings()
    n = len(frames)
    print(f"{w}x{h}, {a.targets} target(s), {n} frames: thread CPU ms per frame")
    print(f"process CPU {1e3 * cpu / n:.2f} ms per frame, of which the calling thread {1e3 * main / n:.2f} "
          f"(the rest: OpenCV's worker threads, cv2.getNumThreads() = {cv2.getNumThreads()})")
    print("stages: " + ", ".join(f"{s} {t[s]['ms_per_frame']:.2f}" for s in pl.STAGES if s in t))
    print(f"{'kernel':52s} {'ms/frame':>9s} {'calls/frame':>12s}")
    for k, (s, c) in sorted(SPENT.items(), key=lambda kv: -kv[1][0])[:a.top]:
        print(f"{k:52s} {1e3 * s / n:9.3f} {c / n:12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
