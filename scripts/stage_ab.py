#!/usr/bin/env python3
"""Per-stage cost of this checkout against another commit, measured in one process, interleaved.

``stage_ab.py [--base REF] [--size WxH] [--stabilise METHOD] [--passes N] [--targets K]`` copies
``src/saa`` of ``REF`` (default ``main``) out of git as the package ``saa_base``, builds the
default pipeline of both (``Pipeline.step``, every worker thread off), and runs both over the
same in-memory frames (:func:`saa.bench.scale.sky_frames`), frame by frame in alternating order,
so that the load of a shared machine falls on both alike. Each stage is timed by the CPU time of
the calling thread (``time.thread_time``): what the stage itself costs, not the wait for a core;
``--clock process`` times it by the CPU time of the whole process instead, which adds the work of
OpenCV's own worker threads (from about 2 MP up OpenCV splits the large kernels over both cores;
``--cv-threads 1`` keeps them on the calling thread).
Prints each stage's median over the passes (ms per frame), base against this checkout, and the
speed-up; the sum is the total stage work of one frame.
"""

from __future__ import annotations

import argparse
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _base_package(ref: str, into: Path) -> None:
    """``src/saa`` of ``ref`` as the package ``into/saa_base`` (its registry names rewritten)."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "src/saa"], check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(into, filter="data")
    pkg = into / "saa_base"
    (into / "src" / "saa").rename(pkg)
    for f in pkg.rglob("*.py"):
        s = f.read_text()
        if '"saa.' in s:
            f.write_text(s.replace('", "saa.', '", "saa_base.'))


def _pipeline(name: str, shape: tuple[int, int], stabilise: str, clock: str = "thread"
              ) -> tuple[object, type, tuple]:
    stages = importlib.import_module(name + ".pipeline.stages")
    cpu = time.thread_time if clock == "thread" else time.process_time
    stages.time = types.SimpleNamespace(perf_counter=cpu)                # the stage timer: CPU
    camera = importlib.import_module(name + ".core.camera").Camera.from_hfov(51.0, shape[1], shape[0])
    config = importlib.import_module(name + ".pipeline.config").PipelineConfig()
    if stabilise != "auto":
        config = config.with_stage("stabilise", method=stabilise)
    pipe = importlib.import_module(name + ".pipeline.pipeline")
    frame = importlib.import_module(name + ".core.frame").Frame
    return pipe.Pipeline(config, camera, threads=False), frame, pipe.STAGES


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="main", help="git ref to compare against (default main)")
    ap.add_argument("--size", default="1024x768", help="frame size WxH (default 1024x768)")
    ap.add_argument("--stabilise", default="none", help="stabilise method (default none; auto)")
    ap.add_argument("--passes", type=int, default=5, help="passes over the frames (median)")
    ap.add_argument("--frames", type=int, default=30, help="frames per pass")
    ap.add_argument("--targets", type=int, default=1, help="dim targets in the frames")
    ap.add_argument("--clock", choices=("thread", "process"), default="thread",
                    help="CPU time of the calling thread (default) or of the whole process")
    ap.add_argument("--cv-threads", type=int, default=None, metavar="N",
                    help="cv2.setNumThreads(N) first (default: OpenCV's own choice)")
    a = ap.parse_args()
    if a.cv_threads is not None:
        import cv2
        cv2.setNumThreads(a.cv_threads)
    w, h = (int(v) for v in a.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="saa-ab-") as tmp:
        _base_package(a.base, Path(tmp))
        sys.path.insert(0, tmp)
        pipes = {n: _pipeline(n, (h, w), a.stabilise, a.clock) for n in ("saa_base", "saa")}
        from saa.bench.scale import sky_frames
        frames = sky_frames(a.frames, (h, w), targets=a.targets)
        own = {n: [fr(f.index, f.time_s, f.image) for f in frames] for n, (_, fr, _) in pipes.items()}
        for n, (p, _, _) in pipes.items():                   # warm-up pass
            for f in own[n]:
                p.step(f)
        res: dict[str, list[dict[str, float]]] = {n: [] for n in pipes}
        order = list(pipes)
        for _ in range(a.passes):
            for p, _, _ in pipes.values():
                p.reset()
            for i in range(len(frames)):
                for n in (order if i % 2 else order[::-1]):
                    pipes[n][0].step(own[n][i])
            for n, (p, _, stages) in pipes.items():
                t = p.timings()
                res[n].append({s: t[s]["ms_per_frame"] for s in stages if s in t})
    print(f"{w}x{h}, stabilise={a.stabilise}, {a.targets} target(s): {a.clock} CPU ms per frame, "
          f"median of {a.passes} passes of {a.frames} frames")
    print(f"{'stage':10s} {a.base:>9s} {'this':>9s} {'speed-up':>9s}")
    tb = tn = 0.0
    for s in res["saa"][0]:
        b = float(np.median([r[s] for r in res["saa_base"]]))
        n = float(np.median([r[s] for r in res["saa"]]))
        tb, tn = tb + b, tn + n
        print(f"{s:10s} {b:9.2f} {n:9.2f} {b / n if n else float('nan'):9.2f}")
    print(f"{'sum':10s} {tb:9.2f} {tn:9.2f} {tb / tn:9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
