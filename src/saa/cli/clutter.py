"""``saa clutter-study``: the chapter chain against the clutter-aware chain on cloudy flights.

Each simulated flight is run once through both chains in lockstep (same frames):

* ``before``: the default pipeline of the chapter (bottom-hat, HMM filter bank);
* ``after``:  bottom-hat + :mod:`saa.enhance.clutter` front end + tile-local HMM
  (:mod:`saa.tbd.local`).

The detector runs with no threshold and every frame's statistic and candidate
detections are kept, so the figures are computed afterwards for any threshold
(the per-tile statistic of ``after`` is each detection's score). Metrics, per
flight and pooled per cloud cover:

* ``Pd``: visible truth frames after ``--warmup`` frames with a detection
  within 5 px; ``Pd_near``: the same over frames with a cloud edge (edge gate)
  within 40 px of the target;
* ``FA``: detections farther than 5 px from every visible target; ``FA/h`` per
  hour of flight; on target-free flights every declared frame is false;
* ``decl_s``: declaration time, the first frame detected from which >= 90 % of
  the visible frames are detected (seconds from the start).

The declarations at a threshold then pass the pipeline's persistence rule
(:mod:`saa.detect.persistence`, ``detect.confirm_*``; ``--confirm K N``, default the flight
default's 2 of 3, ``--confirm 1 1`` off), replayed on the recorded reference-frame
positions with the stabiliser's re-basings, as :class:`saa.pipeline.pipeline.Pipeline` applies it
(the pipeline sees the filter's peaks, the records the reported positions, moved to the blob
centroid on a resolved target: a difference of a few pixels against the rule's 12 px).

Writes ``OUT/study.json`` (raw per-frame records included) and ``OUT/table.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ConfigError, InputError
from .sets import add_set_option, parse_sets

MATCH_PX = 5.0
NEAR_PX = 40


def _chains(skymask: bool = False, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The two pipeline configs (tracking off, no threshold, sky mask off unless asked), each
    with ``overrides`` (``--set``: a nested dict, :func:`saa.pipeline.config.load_config`)."""
    from ..pipeline.config import PipelineConfig, load_config

    base = PipelineConfig().replace(track_enabled=False, avoid_enabled=False, candidates_k=0)
    if not skymask:
        base = base.with_stage("skymask", enabled=False)
    base = base.with_stage("detect", threshold=-1e9, confirm_frames=1)   # replayed in score_flight
    after = base.with_stage("enhance", clutter=dataclasses.replace(base.enhance.clutter, enabled=True))
    after = after.with_stage("tbd", filter="local")
    if overrides:
        base, after = (load_config(None, overrides, base=c) for c in (base, after))
    return {"before": base, "after": after}


def run_flight(scn: Any, seed: int, chains: tuple[str, ...] = ("before", "after"),
               skymask: bool = False, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one flight through both chains; per-frame records for each."""
    from ..enhance.clutter import edge_gate
    from ..pipeline.pipeline import Pipeline
    from ..sim import Simulator

    sim = Simulator(scn, seed=seed)
    cfgs = _chains(skymask, overrides)
    pipes = {k: Pipeline(c, sim.camera) for k, c in cfgs.items() if k in chains}
    rec: dict[str, list] = {k: [] for k in pipes}
    truth: list = []
    ms = {k: 0.0 for k in pipes}
    for frame, tt in sim.frames():
        vis = [(t.x, t.y) for t in tt if t.visible and math.isfinite(t.x)]
        near = []
        if vis:
            gate = edge_gate(frame.image)
            H, W = gate.shape
            for x, y in vis:
                x0, x1 = max(0, int(x) - NEAR_PX), min(W, int(x) + NEAR_PX + 1)
                y0, y1 = max(0, int(y) - NEAR_PX), min(H, int(y) + NEAR_PX + 1)
                near.append(bool((gate[y0:y1, x0:x1] == 0).any()))
        truth.append({"vis": vis, "near": near})
        for k, p in pipes.items():
            t0 = time.perf_counter()
            r = p.step(frame)
            ms[k] += (time.perf_counter() - t0) * 1e3
            d = r.detections
            tr = r.transform
            rec[k].append({"stat": r.statistic, "xy": d.xy.round(2).tolist(),
                           "ref": tr.to_ref(d.xy).round(2).tolist() if len(d) else [],
                           "rebase": None if tr.rebase is None else np.asarray(tr.rebase).tolist(),
                           "score": np.round(d.score, 4).tolist()})
    n = max(len(truth), 1)
    return {"truth": truth, "rec": rec, "fps": scn.fps, "ms": {k: v / n for k, v in ms.items()}}


def declared(records: list[dict[str, Any]], per_tile: bool, threshold: float,
             confirm: tuple[int, int] = (1, 1)) -> list[list[list[float]]]:
    """Per frame, the recorded detections (raw px) declared at ``threshold`` (per detection
    score for the tile-local chain, else the frame statistic) that pass the persistence rule
    ``confirm = (k, n)`` of :class:`saa.detect.detector.DetectorConfig` (its other ``confirm_*``
    settings), replayed on the reference-frame positions (``ref``; ``xy`` in records
    without them) with the re-basings."""
    from ..detect.detector import DetectorConfig

    rule = DetectorConfig(confirm_frames=confirm[0], confirm_window_frames=confirm[1]).persistence()
    out = []
    for r in records:
        if r.get("rebase") is not None:
            rule.shift(np.asarray(r["rebase"]))
        if per_tile:
            idx = [i for i, s in enumerate(r["score"]) if s > threshold]
        else:
            idx = list(range(len(r["xy"]))) if r["stat"] > threshold else []
        ref = r.get("ref") or r["xy"]
        keep = rule.step(np.array([ref[i] for i in idx], np.float64).reshape(-1, 2))
        out.append([r["xy"][i] for i, ok in zip(idx, keep) if ok])
    return out


def score_flight(fl: dict[str, Any], chain: str, threshold: float, warmup: int,
                 confirm: tuple[int, int] = (1, 1)) -> dict[str, float]:
    """Counts of one chain at one threshold, after the persistence rule ``confirm``
    (see module docstring)."""
    tp = vis_n = near_tp = near_n = fa = fa_frames = 0
    hits: list[bool] = []
    decl = declared(fl["rec"][chain], chain == "after", threshold, confirm)
    for k, (tr, dets) in enumerate(zip(fl["truth"], decl)):
        used = set()
        det_hit = []
        for (x, y) in tr["vis"]:
            j = next((j for j, d in enumerate(dets) if j not in used
                      and max(abs(d[0] - x), abs(d[1] - y)) <= MATCH_PX), None)
            if j is not None:
                used.add(j)
            det_hit.append(j is not None)
        fa += len(dets) - len(used)
        fa_frames += len(dets) > len(used)
        if tr["vis"]:
            hits.append(det_hit[0])
            if k >= warmup:
                vis_n += len(det_hit)
                tp += sum(det_hit)
                for h, nr in zip(det_hit, tr["near"]):
                    if nr:
                        near_n += 1
                        near_tp += h
    decl_s = float("nan")
    for i, h in enumerate(hits):
        if h and np.mean(hits[i:]) >= 0.9:
            decl_s = i / fl["fps"]
            break
    hours = len(fl["truth"]) / fl["fps"] / 3600.0
    return {"tp": tp, "vis": vis_n, "near_tp": near_tp, "near": near_n, "fa": fa,
            "frames_fa": fa_frames,
            "hours": hours, "decl_s": decl_s}


def _size(s: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WxH, got {s!r}") from None
    return w, h


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("clutter-study", help="cloud clutter: chapter chain vs clutter-aware chain",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="folder for study.json and table.md")
    p.add_argument("--covers", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    p.add_argument("--jitter", type=float, nargs="+", default=[0.0, 1.0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--free-seeds", type=int, nargs="+", default=None,
                   help="seeds of the target-free flights (default: --seeds)")
    p.add_argument("--scenario", default="head-on")
    p.add_argument("--snr", type=float, default=4.0)
    p.add_argument("--duration", type=float, default=20.0, help="seconds per target flight (0: none)")
    p.add_argument("--size", default="1024x768")
    p.add_argument("--free-duration", type=float, default=20.0, help="seconds per target-free flight (0: none)")
    p.add_argument("--warmup", type=int, default=30, help="frames ignored for Pd")
    p.add_argument("--thresholds", type=float, nargs="+", default=None,
                   help="thresholds (before after); default: the calibrated defaults")
    p.add_argument("--skymask", action="store_true",
                   help="keep the sky mask on (default off: the simulated skies have no ground)")
    p.add_argument("--chains", nargs="+", default=["before", "after"], choices=["before", "after"])
    add_set_option(p)
    p.add_argument("--rescore", action="store_true",
                   help="render nothing: score OUT/study.json again at --thresholds / --warmup / --confirm "
                        "and print the table (OUT/table.md is left as it is)")
    p.add_argument("--confirm", type=int, nargs=2, default=None, metavar=("K", "N"),
                   help="persistence rule: declare a new point seen on K of the last N frames "
                        "(default: the pipeline's detect.confirm_frames / confirm_window_frames; 1 1: off)")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from ..detect.detector import DetectorConfig, default_threshold
    from ..sim import make_scenario

    try:
        dc = (DetectorConfig() if args.confirm is None else
              DetectorConfig(confirm_frames=args.confirm[0], confirm_window_frames=args.confirm[1]))
    except ConfigError as exc:
        raise InputError(f"--confirm: {exc}") from None
    confirm = (dc.confirm_frames, dc.confirm_window_frames)
    overrides = parse_sets(args.set)
    try:
        _chains(args.skymask, overrides)
    except ConfigError as exc:
        raise InputError(f"--set: {exc}") from None
    for name, v in (("--duration", args.duration), ("--free-duration", args.free_duration)):
        if not 0 <= v <= 3600:
            raise InputError(f"{name}: must be in [0, 3600] seconds (0: no such flights), got {v:g}")
    if args.duration == 0 and args.free_duration == 0:
        raise InputError("--duration and --free-duration are both 0: no flight to run")
    w, h = _size(args.size)
    thr = {"before": default_threshold("bank"), "after": default_threshold("local")}
    if args.thresholds:
        if len(args.thresholds) != 2:
            raise InputError("--thresholds: give two values (before after)")
        thr = dict(zip(("before", "after"), args.thresholds))
    if args.rescore:
        return _rescore(Path(args.out) / "study.json", thr, args.warmup, confirm)
    from ..io.outdir import claim_folder

    out = claim_folder(args.out, "study.json", force=args.force)
    out.mkdir(parents=True, exist_ok=True)
    flights = []
    for cover in args.covers:
        for jit in args.jitter:
            for seed in sorted(set(args.seeds) | set(args.free_seeds or args.seeds)):
                for kind, name, dur in (("target", args.scenario, args.duration),
                                        ("free", "no-intruder", args.free_duration)):
                    seeds = args.seeds if kind == "target" else (args.free_seeds or args.seeds)
                    if dur <= 0 or seed not in seeds:
                        continue
                    kw = {"snr": args.snr} if kind == "target" else {}
                    scn = make_scenario(name, clouds=cover, jitter_px=jit, duration_s=dur,
                                        width=w, height=h, **kw)
                    t0 = time.perf_counter()
                    fl = run_flight(scn, seed, tuple(args.chains), args.skymask, overrides)
                    fl.update(kind=kind, cover=cover, jitter=jit, seed=seed, scenario=name)
                    flights.append(fl)
                    print(f"{kind:6s} cover {cover:.2f} jitter {jit:.1f} seed {seed}: "
                          f"{len(fl['truth'])} frames in {time.perf_counter() - t0:.0f} s", flush=True)
    table = summarise(flights, thr, args.warmup, confirm)
    (out / "table.md").write_text(table, encoding="utf-8")
    (out / "study.json").write_text(json.dumps({"thresholds": thr, "confirm": list(confirm), "size": [w, h],
                                                "overrides": overrides,
                                                "flights": flights}),
                                    encoding="utf-8")
    print(table)
    return 0


def _rescore(path: Path, thr: dict[str, float], warmup: int, confirm: tuple[int, int]) -> int:
    """``--rescore``: the table of a written study at other thresholds (nothing rendered)."""
    try:
        flights = json.loads(path.read_text(encoding="utf-8"))["flights"]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (--rescore reads the study.json of --out)") from None
    except (json.JSONDecodeError, KeyError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a study.json of saa clutter-study ({type(exc).__name__})") from None
    print(summarise(flights, thr, warmup, confirm), end="")
    return 0


def summarise(flights: list[dict], thr: dict[str, float], warmup: int,
              confirm: tuple[int, int] = (1, 1)) -> str:
    """Markdown table pooled per (kind, cover, jitter) and chain, declarations through the
    persistence rule ``confirm`` (:func:`declared`)."""
    rows = ["| flights | cover | jitter | chain | thr | frames | Pd | Pd near clouds | FA | FA/h | "
            "FA frames | decl s (median) | ms/frame |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(f["kind"], f["cover"], f["jitter"]) for f in flights})
    for kind, cover, jit in keys:
        group = [f for f in flights if (f["kind"], f["cover"], f["jitter"]) == (kind, cover, jit)]
        for chain in ("before", "after"):
            if any(chain not in f["rec"] for f in group):
                continue
            s = [score_flight(f, chain, thr[chain], warmup, confirm) for f in group]
            tot = {k: sum(x[k] for x in s) for k in ("tp", "vis", "near_tp", "near", "fa", "frames_fa", "hours")}
            pd = tot["tp"] / tot["vis"] if tot["vis"] else float("nan")
            pdn = tot["near_tp"] / tot["near"] if tot["near"] else float("nan")
            decl = [x["decl_s"] for x in s if math.isfinite(x["decl_s"])]
            med = f"{np.median(decl):.1f}" if decl else "-"
            dec = f"{med} ({len(decl)}/{len(s)})" if kind == "target" else "-"
            frames = sum(len(f["truth"]) for f in group)
            ms = np.mean([f["ms"][chain] for f in group])
            rows.append(f"| {kind} x{len(group)} | {cover:.2f} | {jit:.1f} | {chain} | {thr[chain]:g} | "
                        f"{frames} | {pd:.3f} | {pdn:.3f} ({tot['near']}) | {tot['fa']} | "
                        f"{tot['fa'] / tot['hours']:.3g} | {tot['frames_fa']} | {dec} | {ms:.1f} |")
    return "\n".join(rows) + "\n"
