"""Benchmark of the clutter-aware chain at 1024x768 against the chapter's chain.

Rows (the baseline of each is the chapter's corresponding work in the same run):

* ``front end``: :class:`saa.clutter.ClutterFilter` (edge gate, texture gate,
  censored CFAR, border) on a bottom-hat; baseline: the bottom-hat itself;
* ``local filter``: :class:`saa.tbd.local.LocalHMMFilter` step; baseline: the
  chapter's HMM filter bank step;
* ``chain``: bottom-hat + front end + local filter + detection; baseline:
  bottom-hat + bank + detection (the detection core's 150 fps goal);
* ``chain, worker threads``: the same with the stages' worker threads on (the
  front end's coarse levels and row bands, the filter's second tiling), as the
  pipeline runs it on this 2-core machine.

Frames: a simulated 30 %-cloud sky (``saa.sim``), 1024x768.
"""

from __future__ import annotations

import numpy as np

from . import BenchRow, time_ms
from ..clutter import ClutterConfig, ClutterFilter
from ..detect import Detector
from ..enhance import bottom_hat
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


def run(quick: bool = False) -> list[BenchRow]:
    frames = _frames(4 if quick else 8)
    rep = 5 if quick else 20
    front = ClutterFilter(ClutterConfig(enabled=True))
    B = [bottom_hat(f) for f in frames]
    it = {"k": 0}

    def nxt() -> int:
        it["k"] = (it["k"] + 1) % len(frames)
        return it["k"]

    t_bh = time_ms(lambda: bottom_hat(frames[nxt()]), repeat=rep)
    t_front = time_ms(lambda: front.step(frames[(k := nxt())], B[k]), repeat=rep)
    Z = [front.step(f, b) for f, b in zip(frames, B)]
    bank = make_filter(TBDConfig(filter="bank"), frames[0].shape)
    local = make_filter(TBDConfig(filter="local"), frames[0].shape)
    t_bank = time_ms(lambda: bank.step(B[nxt()]), repeat=rep)
    t_local = time_ms(lambda: local.step(Z[nxt()]), repeat=rep)
    det_b, det_l = Detector(filter="bank"), Detector(filter="local")

    def chapter() -> None:
        det_b.step(bank.step(bottom_hat(frames[nxt()])))

    def clutter_chain() -> None:
        k = nxt()
        det_l.step(local.step(front.step(frames[k], bottom_hat(frames[k]))))

    t_chap = time_ms(chapter, repeat=rep)
    t_new = time_ms(clutter_chain, repeat=rep)
    # the same chain with the stages' worker threads (what the pipeline uses on 2 cores)
    front_p = ClutterFilter(ClutterConfig(enabled=True), parallel=True)
    local_p = make_filter(TBDConfig(filter="local"), frames[0].shape)
    local_p.parallel = True  # type: ignore[attr-defined]
    det_p = Detector(filter="local")

    def clutter_chain_threads() -> None:
        k = nxt()
        det_p.step(local_p.step(front_p.step(frames[k], bottom_hat(frames[k]))))

    t_par = time_ms(clutter_chain_threads, repeat=rep)
    return [
        BenchRow(GROUP, "front end (gates + CFAR)", t_front, t_bh, "baseline: the bottom-hat alone"),
        BenchRow(GROUP, "tile-local HMM step", t_local, t_bank, "baseline: chapter bank step"),
        BenchRow(GROUP, "BH + front + local + detect", t_new, t_chap,
                 "baseline: BH + bank + detect; goal 6.7 ms (150 fps)"),
        BenchRow(GROUP, "BH + front + local + detect, worker threads", t_par, t_chap,
                 "coarse levels, row bands and 2nd tiling on workers; baseline as above"),
    ]
