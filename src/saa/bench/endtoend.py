"""End to end on a recording: decoding and the whole pipeline, where the decoding runs, memory.

Rows of ``saa bench --only scale`` (:mod:`saa.bench.scale`), on the sky frames of
:func:`saa.bench.scale.sky_frames` written as a PNG flight folder and as the recorder's
lossless FFV1 Matroska file:

* ``decode``: decoding alone (the source iterated, nothing else), ms per frame and the CPU
  time of that;
* ``e2e``: decoding plus :meth:`~saa.pipeline.pipeline.Pipeline.run` (front ahead in its worker
  process), with the decoding in turn in the main process (the baseline), on a thread of it
  (:func:`saa.io.prefetch.prefetch`) and in a worker process of its own
  (:func:`saa.io.decode.decoded_ahead`, what ``saa detect`` does), run in turn in each of
  ``rounds`` rounds (medians), the CPU time per frame over every process in the note;
* ``e2e`` at 5 MP: ``saa detect``'s run (:func:`saa.runner.job.run`, results written) in a
  fresh interpreter, decoding in its worker against in turn, with the peak memory of the run's
  processes together: the sum of their proportional set sizes (``Pss`` of
  ``/proc/PID/smaps_rollup``, shared pages split between the processes that map them),
  sampled every 20 ms.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from . import BenchRow
from ..core.camera import Camera
from ..core.frame import Frame
from ..pipeline.config import PipelineConfig
from ..pipeline.pipeline import Pipeline


def write_png(frames: list[Frame], folder: Path) -> Path:
    """``frames`` as a flight folder of PNG frames (``frames/``, ``meta.json``), as
    :class:`saa.io.flight.FlightWriter` writes them."""
    from ..io.flight import FlightWriter

    with FlightWriter(folder, meta={"fps": 15.0, "hfov_deg": 51.0}) as fw:
        for f in frames:
            fw.add_frame(f.image)
    return folder


def write_ffv1(frames: list[Frame], path: Path) -> Path:
    """``frames`` as an FFV1 Matroska file, as the recorder writes its segments."""
    h, w = frames[0].image.shape
    vw = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 15.0, (w, h), False)
    for f in frames:
        vw.write(f.image)
    vw.release()
    return path


def _cpu_s() -> tuple[float, float]:
    """CPU seconds of this process and of its ended children."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime, b.ru_utime + b.ru_stime


def _timed(fn: Callable[[], int]) -> tuple[float, float, float]:
    """``(wall ms, CPU ms here, CPU ms in the workers)`` per frame of ``fn()`` (which returns
    its frame count; the workers have ended when it returns)."""
    t0, (s0, c0) = time.perf_counter(), _cpu_s()
    n = max(fn(), 1)
    s1, c1 = _cpu_s()
    return (time.perf_counter() - t0) * 1e3 / n, (s1 - s0) * 1e3 / n, (c1 - c0) * 1e3 / n


def _modes() -> dict[str, Callable[[Iterable[Frame]], Iterable[Frame]]]:
    from ..io.decode import decoded_ahead
    from ..io.prefetch import prefetch

    return {"in turn": lambda s: s, "on a thread": lambda s: prefetch(s),
            "in a worker process": lambda s: decoded_ahead(s)}  # type: ignore[arg-type]


def format_rows(path: Path, label: str, cam: Camera, rounds: int) -> list[BenchRow]:
    """The ``decode`` and ``e2e`` rows of one recording (module docstring)."""
    from ..io.source import open_source

    def decode() -> int:
        return sum(1 for _ in open_source(path))

    _timed(decode)                                             # warm the page cache
    dec = [_timed(decode) for _ in range(max(rounds, 2))]
    modes = _modes()
    got: dict[str, list[tuple[float, float, float]]] = {m: [] for m in modes}
    p = Pipeline(PipelineConfig(), cam)
    for _ in range(rounds):
        for m, wrap in modes.items():
            def e2e() -> int:
                p.reset()
                return sum(1 for _ in p.run(wrap(open_source(path))))
            got[m].append(_timed(e2e))
    size = sum(q.stat().st_size for q in ([path] if path.is_file() else (path / "frames").iterdir()))
    n = open_source(path).n_frames or 1
    med = {m: np.median(np.array(v), axis=0) for m, v in got.items()}
    dw, dc, _ = np.median(np.array(dec), axis=0)
    rows = [BenchRow("decode", f"decode only, {label}", float(dw),
                     note=f"CPU {dc:.2f} ms per frame; {size / n / 1e6:.2f} MB per frame; {_choice(path)}")]
    base = float(med["in turn"][0])
    for m, (w, here, workers) in med.items():
        # each process's CPU per frame: the decoding's is the decode-only row's
        procs = {"in turn": (here, workers), "on a thread": (here, workers),
                 "in a worker process": (here, workers - dc, dc)}[m]
        bound = max(max(procs), sum(procs) / 2)
        rows.append(BenchRow("e2e", f"decode {m} + Pipeline.run, {label}", float(w),
                             base if m != "in turn" else float("nan"),
                             note=f"CPU per frame: main {here:.1f} ms, workers {workers:.1f} ms "
                                  f"(front{' + decoding' if m == 'in a worker process' else ''}); "
                                  f"two-core bound {bound:.1f} ms ({1e3 / bound:.0f} fps: the busiest "
                                  f"process or half the total); median of {rounds}; baseline: decoding in turn"))
    return rows


def _choice(path: Path) -> str:
    """Where ``saa detect`` decodes ``path`` (:func:`saa.io.decode.chosen`), and why."""
    from ..io.decode import DECODE_AHEAD_MIN_MS, decode_cost_ms, pays
    from ..io.source import open_source

    cost = decode_cost_ms(open_source(path))
    if cost is None:
        return "saa detect decodes it in turn (its decoding not measured)"
    where = "in a worker process" if pays(cost) else "in turn"
    return (f"saa detect decodes it {where} (first frames {cost:.1f} ms of CPU per frame; "
            f"a worker from {DECODE_AHEAD_MIN_MS:g} ms)")


def _pss_kb(pid: int) -> int:
    """The proportional set size of ``pid`` and of its children, in kB (0 once gone)."""
    total = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    total += int(line.split()[1])
                    break
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                total += sum(_pss_kb(int(c)) for c in f.read().split())
    except (OSError, ValueError):
        pass
    return total


_RUN = ("import json, resource, sys\nfrom saa.runner.job import run\n"
        "def cpu():\n"
        "    a, b = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))\n"
        "    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime\n"
        "c0 = cpu()\n"
        "s = run(sys.argv[1], sys.argv[2], progress=False, decode_ahead=sys.argv[3] == '1')\n"
        "print(json.dumps({'fps': s.fps, 'frames': s.frames, 'cpu_ms': (cpu() - c0) * 1e3 / s.frames}))\n")


def detect_run(path: Path, out: Path, *, decode_ahead: bool) -> tuple[float, float, float]:
    """``(end-to-end ms per frame, CPU ms per frame over all its processes, peak MB)`` of
    :func:`saa.runner.job.run` on ``path`` in a fresh interpreter (module docstring)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.Popen([sys.executable, "-c", _RUN, str(path), str(out), "1" if decode_ahead else "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peak = [0]

    def sample() -> None:
        while proc.poll() is None:
            peak[0] = max(peak[0], _pss_kb(proc.pid))
            time.sleep(0.02)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    stdout, stderr = proc.communicate()
    t.join()
    if proc.returncode != 0:
        raise RuntimeError(f"saa bench: the run on {path} failed: {stderr.strip().splitlines()[-1:]}")
    got = json.loads(stdout.strip().splitlines()[-1])
    return 1e3 / got["fps"], got["cpu_ms"], peak[0] / 1024


def large_rows(frames: list[Frame], label: str, rounds: int) -> list[BenchRow]:
    """``saa detect``'s run end to end on a PNG flight folder of ``frames`` (5 MP), decoding in
    its worker against in turn, and the peak memory of each."""
    with tempfile.TemporaryDirectory(prefix="saa-bench-") as tmp:
        folder = write_png(frames, Path(tmp) / "flight")
        got: dict[bool, list[tuple[float, float, float]]] = {True: [], False: []}
        for _ in range(rounds):
            for ahead in (False, True):
                got[ahead].append(detect_run(folder, Path(tmp) / "out", decode_ahead=ahead))
    med = {k: np.median(np.array(v), axis=0) for k, v in got.items()}
    rows = []
    for ahead in (False, True):
        ms, cpu, mb = med[ahead]
        where = "in a worker process" if ahead else "in turn"
        rows.append(BenchRow("e2e", f"saa detect, decode {where}, {label}", float(ms),
                             float(med[False][0]) if ahead else float("nan"),
                             note=f"results written; CPU {cpu:.0f} ms per frame over all processes "
                                  f"({1e3 / (cpu / 2):.1f} fps if two cores shared it evenly); "
                                  f"peak memory {mb:.0f} MB (Pss, all processes); "
                                  f"{len(frames)} frames, median of {rounds}; baseline: decoding in turn"))
    return rows
