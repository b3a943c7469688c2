"""Per-frame cost of the tracker (both back ends) and the assessor.

A replayed synthetic sequence: ``n`` targets moving on straight lines plus
``c`` uniform clutter detections per frame, 1024x768 wide lens, attitude given
(level frame); the cost is the mean wall time of ``Tracker.step`` (+ assessor)
over the sequence after a warm-up pass, which includes track births, gating,
assignment and updates.
"""

from __future__ import annotations

import time

import numpy as np

from ..assess.assessor import AssessConfig, Assessor
from ..core.camera import Camera
from ..core.frame import Attitude
from ..track import Tracker, TrackerConfig
from ..core.types import Detections
from . import BenchRow


def _sequence(n_targets: int, n_clutter: int, n_frames: int, seed: int = 0) -> list[Detections]:
    rng = np.random.default_rng(seed)
    start = rng.uniform([100, 100], [900, 650], (n_targets, 2))
    vel = rng.uniform(-3, 3, (n_targets, 2))
    seq = []
    for k in range(n_frames):
        xy = start + vel * k + rng.normal(0, 0.7, (n_targets, 2))
        cl = rng.uniform([0, 0], [1023, 767], (n_clutter, 2))
        seq.append(Detections(np.vstack([xy, cl]), rng.uniform(1, 2, n_targets + n_clutter)))
    return seq


def _ms_per_frame(backend: str, seq: list[Detections], with_assess: bool) -> float:
    cam = Camera.from_hfov(51.0, 1024, 768)
    trk = Tracker(TrackerConfig(backend=backend), cam)
    asr = Assessor(AssessConfig())
    best = float("inf")
    for _ in range(2):  # first pass warms up imports and caches
        trk.reset()
        asr.reset()
        t0 = time.perf_counter()
        for k, d in enumerate(seq):
            att = Attitude(0.0, 0.01, 0.5 + 0.001 * k)
            tracks = trk.step(k / 15.0, d, att)
            if with_assess:
                asr.step(k / 15.0, tracks)
        best = min(best, (time.perf_counter() - t0) * 1000.0 / len(seq))
    return best


def run(quick: bool) -> list[BenchRow]:
    n_frames = 30 if quick else 150
    rows = []
    for n_t, n_c in ((3, 5), (10, 20)):
        seq = _sequence(n_t, n_c, n_frames)
        ss = _ms_per_frame("stonesoup", seq if n_t == 3 else seq[: max(10, n_frames // 5)], False)
        lean = _ms_per_frame("lean", seq, False)
        rows.append(BenchRow("tracking", f"tracker lean, {n_t} targets + {n_c} clutter", lean, ss,
                             "baseline: the same tracker on Stone Soup components"))
    seq = _sequence(3, 5, n_frames)
    rows.append(BenchRow("tracking", "tracker lean + assessor, 3 targets + 5 clutter",
                         _ms_per_frame("lean", seq, True)))
    return rows
