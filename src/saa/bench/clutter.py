"""Benchmark of the clutter-aware chain at 1024x768 against the chapter's chain.

Rows (the baseline of each is the chapter's corresponding work in the same run):

* ``front end``: :class:`saa.enhance.clutter.ClutterFilter` (edge gate, texture gate, censored
  CFAR, border, resolved-object levels) on a bottom-hat, as the flight default runs it
  (``gate_every = 4``: every level's gates new on every fourth frame, the CFAR scales on
  every frame), with new gates on every frame (``gate_every = 1``), and with new
  coarse-level gates on every frame (as while a resolved aircraft is in view,
  ``gate_refresh_z = 0``); baseline: the bottom-hat itself; and without the resolved-object
  levels (``scales = 0``: what they cost); baseline: the flight default;
* ``full-level CFAR and product``: ``z = g Y`` of the full level from its kept gates, fused
  (:func:`saa.enhance.clutter.cfar._z_half`: the gates applied to the uint8 ``Y``, no gain
  image); baseline: the gain image :func:`~saa.enhance.clutter.cfar._gain_half`, then the
  product (the same values, two full-resolution float passes more);
* ``local filter``: :class:`saa.tbd.local.LocalHMMFilter` step; baseline: the
  chapter's HMM filter bank step; and the step with its outputs let go (the posterior canvas
  reused, :class:`saa.core.buffers.Reusable`) against the step whose last three outputs are
  kept (a new canvas, and its page faults, on every frame);
* ``chain``: bottom-hat + front end + local filter + detection; baseline:
  bottom-hat + bank + detection (the detection core's 150 fps goal), each on one core;
* ``chain, worker threads``: the same with the stages' worker threads on (the
  front end's coarse levels and row bands, the filter's second tiling);
* ``chain, front ahead on a thread``: the same, one frame ahead on a worker thread (the two
  stages share the interpreter lock: the comparison that shows the worker process's gain);
* ``chain, front ahead``: the two cores as :meth:`saa.pipeline.pipeline.Pipeline.run` uses them:
  the bottom-hat and front end (the pipeline's :class:`~saa.enhance.enhancer.Enhancer`) in a forked
  worker process, up to two frames ahead, while frame ``k``'s filter and detection run here
  (:func:`saa.bench.time_ahead`; ``z`` comes back through shared memory); baseline: the
  chapter chain run the same way (its bottom-hat ahead); and the same with ``gate_every = 1``
  and with new coarse-level gates on every frame.

Frames: a simulated 30 %-cloud sky (``saa.sim``), 1024x768. Each figure is the mean time
per frame over a pass through the frames (so the frames that compute new gates count in
their share), median of the passes.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Callable

import numpy as np

from . import BenchRow, time_ahead, time_per_frame
from ..enhance.clutter import ClutterConfig, ClutterFilter
from ..enhance.clutter.cfar import _gain_half, _z_half
from ..enhance.clutter.gates import _level_mask
from ..enhance.clutter.levels import _apply
from ..pipeline.config import PipelineConfig
from ..detect.detector import Detector
from ..enhance.enhancer import EnhanceConfig, Enhancer
from ..enhance.morphology import bottom_hat, enhance
from ..tbd import TBDConfig, make_filter

GROUP = "clutter"


def _frames(n: int) -> list[np.ndarray]:
    from ..sim import Simulator, make_scenario

    scn = make_scenario("head-on", clouds=0.3, snr=4.0, duration_s=max(1.0, n / 15.0))
    out = []
    for frame, _ in Simulator(scn, seed=3).frames():
        out.append(frame.image)
        if len(out) == n:
            break
    return out


def _pass_rows(frames: list[np.ndarray], B8: list[np.ndarray], Z: list[np.ndarray], local: object,
               flight: ClutterConfig, timed: Callable[[Callable[[int], object]], float],
               t_local: float) -> tuple[BenchRow, BenchRow]:
    """The fused full-level ``z = g Y`` against the gain image then the product, and the local
    filter's step with its outputs let go (``t_local``) against one whose outputs are kept."""
    held: deque = deque(maxlen=3)                 # a caller that keeps its last three outputs
    t_kept = timed(lambda k: held.append(local.step(Z[k])))        # type: ignore[attr-defined]
    held.clear()
    masks = [_level_mask(f, f.shape, flight) for f in frames]
    zbuf = np.empty(frames[0].shape, np.float32)
    scratch: dict = {}
    t_z = timed(lambda k: _z_half(B8[k], masks[k], flight, scratch, None, zbuf))
    t_gz = timed(lambda k: _apply(B8[k], _gain_half(B8[k], masks[k], flight, scratch), None, zbuf))
    return (BenchRow(GROUP, "full-level CFAR and product z = g Y (fused)", t_z, t_gz,
                     "kept gates, uint8 Y; baseline: the gain image, then the product (same values)"),
            BenchRow(GROUP, "tile-local HMM step, outputs let go", t_local, t_kept,
                     "posterior canvas reused; baseline: the last three outputs kept (a new "
                     "canvas every frame)"))


def run(quick: bool = False) -> list[BenchRow]:
    frames = _frames(4 if quick else 16)
    n = len(frames)
    passes = 2 if quick else 5
    shape = frames[0].shape
    flight = PipelineConfig().enhance.clutter           # the flight default's front end
    fresh = dataclasses.replace(flight, gate_every=1)   # every level's gates on every frame
    resolved = dataclasses.replace(flight, gate_refresh_z=0.0)   # the coarse ones on every frame
    B = [bottom_hat(f) for f in frames]
    B8 = [enhance(f, as_float=False) for f in frames]    # as the pipeline's enhancer hands it on

    def timed(fn: Callable[[int], object]) -> float:
        return time_per_frame(fn, n, passes=passes)

    t_bh = timed(lambda k: bottom_hat(frames[k]))
    t_front = {}
    levels_off = dataclasses.replace(flight, scales=0)   # no resolved-object levels
    for name, cfg in (("flight", flight), ("fresh", fresh), ("resolved", resolved), ("no levels", levels_off)):
        f = ClutterFilter(cfg)
        t_front[name] = timed(lambda k, f=f: f.step(frames[k], B8[k]))
    Z = [ClutterFilter(flight).step(f, b) for f, b in zip(frames, B)]
    bank = make_filter(TBDConfig(filter="bank"), shape)
    local = make_filter(TBDConfig(filter="local"), shape)
    t_bank = timed(lambda k: bank.step(B[k]))
    t_local = timed(lambda k: local.step(Z[k]))
    passes_rows = _pass_rows(frames, B8, Z, local, flight, timed, t_local)

    def chains(parallel: bool, cfg: ClutterConfig = flight) -> tuple[Callable[[int], object], ...]:
        front = Enhancer(EnhanceConfig(clutter=cfg))          # the pipeline's enhance stage
        front.parallel = parallel
        loc = make_filter(TBDConfig(filter="local"), shape)
        loc.parallel = parallel
        bk = make_filter(TBDConfig(filter="bank"), shape)
        det_l, det_b = Detector(filter="local"), Detector(filter="bank")
        return (lambda k, dst=None: front.step(frames[k], out=dst),
                lambda z: det_l.step(loc.step(z)),
                lambda k, dst=None: bottom_hat(frames[k]),
                lambda y: det_b.step(bk.step(y)))

    fl, bl, fc, bc = chains(False)
    t_chap = timed(lambda k: bc(fc(k)))
    t_new = timed(lambda k: bl(fl(k)))
    fl, bl, _, _ = chains(True)
    t_par = timed(lambda k: bl(fl(k)))
    fl, bl, fc, bc = chains(False)
    out = (shape, np.float32)                  # the front's Y / z: back through shared memory
    t_chap_ahead = time_ahead(fc, bc, n, passes=passes, out=out)
    t_ahead = time_ahead(fl, bl, n, passes=passes, out=out)
    fl, bl, _, _ = chains(False)
    t_thread = time_ahead(lambda k: fl(k), bl, n, passes=passes, lookahead=1)   # a thread, one frame ahead
    t_ahead_cfg = {}
    for name, cfg in (("fresh", fresh), ("resolved", resolved)):
        fl, bl, _, _ = chains(False, cfg)
        t_ahead_cfg[name] = time_ahead(fl, bl, n, passes=passes, out=out)
    return [
        BenchRow(GROUP, "front end (gates + CFAR + levels)", t_front["flight"], t_bh,
                 f"flight default (gate_every = {flight.gate_every}); baseline: the bottom-hat alone"),
        BenchRow(GROUP, "front end, gate_every = 1", t_front["fresh"], t_bh,
                 "every level's gates on every frame; baseline as above"),
        BenchRow(GROUP, "front end, coarse gates every frame", t_front["resolved"], t_bh,
                 "as while a resolved aircraft is in view (gate_refresh_z = 0); baseline as above"),
        BenchRow(GROUP, "front end without the resolved-object levels (scales = 0)", t_front["no levels"],
                 t_front["flight"], "the full level alone: the levels' cost; baseline: the flight default"),
        passes_rows[0],
        BenchRow(GROUP, "tile-local HMM step", t_local, t_bank, "baseline: chapter bank step"),
        passes_rows[1],
        BenchRow(GROUP, "BH + front + local + detect, one core", t_new, t_chap,
                 "baseline: BH + bank + detect; goal 6.7 ms (150 fps)"),
        BenchRow(GROUP, "BH + front + local + detect, worker threads", t_par, t_chap,
                 "coarse levels, row bands and 2nd tiling on workers; baseline as above"),
        BenchRow(GROUP, "BH + front + local + detect, front ahead", t_ahead, t_chap_ahead,
                 "two cores as Pipeline.run: BH + front in a worker process, up to two "
                 "frames ahead; baseline: chapter chain the same way"),
        BenchRow(GROUP, "BH + front + local + detect, front ahead on a thread", t_thread, t_chap_ahead,
                 "one frame ahead on a worker thread (the two stages share "
                 "the GIL); baseline as above"),
        BenchRow(GROUP, "BH + front + local + detect, front ahead, gate_every = 1",
                 t_ahead_cfg["fresh"], t_chap_ahead, "every level's gates on every frame; baseline as above"),
        BenchRow(GROUP, "BH + front + local + detect, front ahead, coarse gates every frame",
                 t_ahead_cfg["resolved"], t_chap_ahead, "a resolved aircraft in view; baseline as above"),
    ]
