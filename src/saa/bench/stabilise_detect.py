"""Detection with a moving camera and faulty IMUs (``saa stabilisation --detection``).

Three simulated cloudy flights (clouds 0.5, cloud drift 0) of ``seconds``
each, rendered once:

- ``still``: a head-on intruder at a fixed SNR, platform jitter off;
- ``walk``: the same encounter and seed with a 2 px/frame random walk of pitch
  and yaw plus 0.6 deg of roll at 0.3 Hz (:class:`saa.sim.platform.Walk`);
- ``empty``: the walk without an intruder (every declaration is false).

The whole pipeline (avoidance off) runs on each with the image-only
stabiliser (``flow``) and with ``auto``; on ``walk`` also with each IMU fault
of :data:`saa.bench.stabilise.FAULTS`, whose records are made from the
flight's true attitude by the simulator's own IMU model
(:class:`saa.sim.platform.Imu`, attitude interpolated between frames for the
time offset). Pd is the frame-level detection probability of
:func:`saa.eval.metrics.frame_metrics` (declared detections, 5 px gate).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..core.frame import Attitude, Frame


def _render(seconds: float, seed: int, snr: float, *, walk: bool, intruder: bool) -> tuple[Any, list[Frame], Any]:
    from ..io.flight import Truth
    from ..sim import Simulator, make_scenario

    kw: dict[str, Any] = {"clouds": 0.5, "cloud_drift_dps": 0.0, "duration_s": seconds, "imu_noise_deg": 0.005}
    if walk:
        kw.update(jitter_walk_px=2.0, roll_osc_deg=0.6)
    else:
        kw.update(jitter_px=0.0)
    scn = make_scenario("head-on" if intruder else "no-intruder", snr=snr if intruder else None, **kw)
    sim = Simulator(scn, seed=seed)
    frames, rows = [], []
    for frame, truths in sim.frames():
        frames.append(frame)
        for t in truths:
            rows.append((t.frame, t.time_s, t.target_id, t.x, t.y, t.range_m, float(t.visible)))
    a = np.asarray(rows, dtype=float).reshape(-1, 7)
    truth = Truth(a[:, 0].astype(np.int64), a[:, 1], a[:, 2].astype(np.int64), a[:, 3], a[:, 4], a[:, 5],
                  {"visible": a[:, 6]})
    return sim, frames, truth


def faulty_frames(sim: Any, frames: list[Frame], fault: str, seed: int) -> list[Frame]:
    """The frames with the IMU record of ``fault`` made from the flight's true attitude."""
    from ..sim.platform import Imu

    t = np.array([f.time_s for f in frames])
    true = np.array([r[5:8] for r in sim.state_rows], dtype=float)
    true[:, 2] = np.unwrap(true[:, 2])
    imu = Imu(sim.imu.noise, 0.0, 0.0, np.random.default_rng(seed + 17), fault=fault)
    out = []
    for k, f in enumerate(frames):
        ts = f.time_s - imu.offset_s
        a = np.array([np.interp(ts, t, true[:, i]) for i in range(3)])
        m = imu.measure(a, f.time_s, k)
        att = Attitude(float(m[0]), float(m[1]), float(m[2])) if np.isfinite(m).all() else None
        out.append(dataclasses.replace(f, attitude=att))
    return out


def _run(frames: list[Frame], camera: Any, truth: Any, fps: float, **stab: Any) -> dict[str, Any]:
    from ..eval.metrics import frame_metrics
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline

    pipe = Pipeline(PipelineConfig(avoid_enabled=False).with_stage("stabilise", **stab), camera)
    fr, xy = [], []
    for f in frames:
        r = pipe.step(f)
        for p in r.detections.xy:
            fr.append(r.index)
            xy.append(p)
    m = frame_metrics(np.array(fr, np.int64), np.array(xy, float).reshape(-1, 2), truth, n_frames=len(frames),
                      fps=fps)
    return {"pd": m.pd, "declared": m.n_detections, "false": m.n_false_alarms,
            "warnings": list(pipe.stabiliser.warnings)}


def detection_study(seconds: float = 12.0, seed: int = 0, snr: float = 5.0) -> list[dict[str, Any]]:
    """Rows ``flight, imu, method, pd, declared, false, warnings`` (see the module docstring)."""
    from .stabilise import FAULTS

    rows: list[dict[str, Any]] = []
    for name, walk, intruder in (("still", False, True), ("walk", True, True), ("empty", True, False)):
        sim, frames, truth = _render(seconds, seed, snr, walk=walk, intruder=intruder)
        fps = float(sim.scenario.fps)
        for method in ("flow", "auto"):
            rows.append({"flight": name, "imu": "ok", "method": method,
                         **_run(frames, sim.camera, truth, fps, method=method)})
        if name == "walk":
            for fault in FAULTS:
                if not fault:
                    continue
                ff = faulty_frames(sim, frames, fault, seed)
                rows.append({"flight": name, "imu": fault, "method": "auto",
                             **_run(ff, sim.camera, truth, fps, method="auto")})
    return rows


def format_detection_table(rows: list[dict[str, Any]]) -> str:
    """The study as text, with Pd against the image-only run of the same flight."""
    ref = {r["flight"]: r["pd"] for r in rows if r["method"] == "flow"}
    lines = [f"{'flight':<7} {'imu':<16} {'method':<6} {'Pd':>6} {'dPd':>6} {'declared':>8} {'false':>6}  warning",
             "-" * 100]
    for r in rows:
        d = r["pd"] - ref.get(r["flight"], math.nan)
        pd = f"{r['pd']:6.3f}" if math.isfinite(r["pd"]) else f"{'-':>6}"
        dd = f"{d:+6.3f}" if math.isfinite(d) else f"{'-':>6}"
        w = r["warnings"][0].replace("stabilise: ", "") if r["warnings"] else ""
        lines.append(f"{r['flight']:<7} {r['imu']:<16} {r['method']:<6} {pd} {dd} {r['declared']:8d} "
                     f"{r['false']:6d}  {w}")
    return "\n".join(lines)
