"""``saa dataset``: run every clip of the Halmstad dataset through the pipeline and score it.

Prints, per sensor and class, detection probability on labelled frames after a warm-up,
false detections and false-alarm events per minute, sustained events and declaration
delay (definitions: :mod:`saa.eval.dataset`); writes ``clips.csv``, ``summary.csv``,
``summary.json`` and ``detections.csv`` to ``--out``, example frames of failures with
``--examples``, and the table of every run beside ``--out`` into ``--docs``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from ..tbd.base import FILTERS
from ..core.errors import InputError
from .sets import add_set_option, parse_sets

DEFAULT_DATASET = Path("../shared/data/real/halmstad_drone_detection")
CONDITIONS = ("none", "grid", "polarity", "both")
TABLE_COLUMNS = ("run", "sensor", "cls", "clips", "eval_min", "pd", "fa_per_min", "fa_per_min_scene", "fd_per_min",
                 "sustained", "terrain_sustained", "clips_pd_ge_goal", "delay_median_s", "never_declared")
GOALS = {"AIRPLANE": 0.9, "HELICOPTER": 0.9, "DRONE": 0.7, "BIRD": 0.7}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("dataset", help="run and score every clip of the Halmstad drone-detection dataset")
    p.add_argument("dataset", nargs="?", metavar="DATASET_DIR",
                   help=f"dataset folder with sequences.csv (default {DEFAULT_DATASET})")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder")
    p.add_argument("--sensor", action="append", choices=("V", "IR"), help="sensor(s) to run (default both)")
    p.add_argument("--classes", metavar="LIST", help="comma-separated classes (default all)")
    p.add_argument("--bins", metavar="LIST", help="comma-separated distance bins (default all present)")
    p.add_argument("--clips", metavar="LIST", help="comma-separated clip names, e.g. V_BIRD_015,V_DRONE_041 "
                   "(only those; the other filters still apply)")
    p.add_argument("--limit", type=int, metavar="N", help="at most N clips per sensor and class, spread evenly")
    p.add_argument("--max-frames", type=int, metavar="N", help="at most N frames per clip")
    p.add_argument("--filter", choices=FILTERS,
                   help="detection chain: local (default, clutter-aware) or a chapter filter (hmm, viterbi, bank)")
    p.add_argument("--config", metavar="FILE", help="pipeline TOML configuration")
    add_set_option(p)
    p.add_argument("--condition", choices=CONDITIONS, default="none",
                   help="real-footage conditioning (saa.enhance.conditioning): codec grid, polarity, both, none (default)")
    p.add_argument("--declare", choices=("detections", "tracks"), default="detections",
                   help="score the detector's detections (default) or the tracker's confirmed tracks")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="processes (default 1)")
    p.add_argument("--label", metavar="NAME", help="name of this run in the docs table (default: DIR's name)")
    p.add_argument("--docs", metavar="FILE", help="update the Halmstad table in this markdown file")
    p.add_argument("--table-only", action="store_true",
                   help="run nothing: rebuild the --docs table from the runs beside --out")
    p.add_argument("--examples", type=int, default=0, metavar="N", help="write N example frames of failures")
    p.add_argument("--margin", type=float, default=8.0, metavar="PX", help="box enlargement for a match (px)")
    p.add_argument("--gate", type=float, default=15.0, metavar="PX", help="centre gate for a match (px)")
    p.add_argument("--warmup", type=float, default=1.0, metavar="S", help="warm-up excluded from scoring (s)")
    p.add_argument("--scale", type=float, default=1.0, metavar="S",
                   help="run the clips resized by S (0 < S <= 1, INTER_AREA), boxes scaled alike: smaller, "
                        "fainter targets, a proxy for a longer range (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_dataset)


def _select(clips: list[Any], args: argparse.Namespace) -> list[Any]:
    from ..io.halmstad import CLASSES

    sensors = args.sensor or ["V", "IR"]
    classes = [c.strip().upper() for c in args.classes.split(",")] if args.classes else list(CLASSES)
    bad = [c for c in classes if c not in CLASSES]
    if bad:
        raise InputError(f"--classes: unknown class(es) {', '.join(bad)} (expected {', '.join(CLASSES)})")
    bins = [b.strip().upper() for b in args.bins.split(",")] if args.bins else None
    sel = [c for c in clips if c.sensor in sensors and c.cls in classes and (bins is None or c.distance_bin in bins)]
    if getattr(args, "clips", None):
        names = [n.strip() for n in args.clips.split(",") if n.strip()]
        unknown = sorted(set(names) - {c.sequence for c in clips})
        if unknown:
            raise InputError(f"--clips: unknown clip(s) {', '.join(unknown)}")
        sel = [c for c in sel if c.sequence in set(names)]
    if args.limit is not None:
        if args.limit < 1:
            raise InputError(f"--limit: must be >= 1, got {args.limit}")
        out = []
        for s in sensors:
            for k in classes:
                g = [c for c in sel if c.sensor == s and c.cls == k]
                if len(g) > args.limit:
                    step = len(g) / args.limit
                    g = [g[int(i * step)] for i in range(args.limit)]
                out.extend(g)
        sel = out
    if not sel:
        raise InputError("no clip matches the selection (--sensor / --classes / --bins / --clips)")
    return sel


def build_config(args: argparse.Namespace) -> Any:
    """The pipeline config of a run: ``--config`` and ``--set``, then the chain.

    ``--filter`` picks a chain; otherwise, without ``--config`` or ``--condition``, the clips
    (H.264) get :meth:`PipelineConfig.for_compressed_video`, and ``--set`` values win over
    the profile (``--set declare.enabled=false`` gives the profile without its gate).
    """
    from ..pipeline.config import PipelineConfig, load_config

    overrides = parse_sets(args.set)
    if args.filter is None and args.config is None and args.condition == "none":
        return load_config(None, overrides, base=PipelineConfig().for_compressed_video())
    cfg = load_config(args.config, overrides)
    return cfg.with_filter(args.filter) if args.filter else cfg


def _work(job: tuple[Any, Any, Any, Any, int | None, str, float]) -> Any:
    import cv2

    from ..eval.dataset import run_clip

    cv2.setNumThreads(1)
    clip, cfg, art, match, max_frames, declare, scale = job
    return run_clip(clip, cfg, artefacts=art, match=match, max_frames=max_frames, declare=declare, scale=scale)


def _write_results(out: Path, runs: list, rows: list, summary: dict) -> None:
    """``clips.csv``, ``summary.csv``, ``detections.csv`` and ``summary.json`` of a dataset run."""
    from ..io.atomic import write_csv, write_json

    scores = [r.score for r in runs]
    out.mkdir(parents=True, exist_ok=True)
    clip_rows = [s.as_row() for s in scores]
    cols = list(clip_rows[0].keys())
    write_csv(out / "clips.csv", cols, [[r.get(c, "") for c in cols] for r in clip_rows])
    scol = ["run", "sensor", "cls", "clips", "eval_min", "pd", "fd_per_min", "fa_per_min", "fa_per_min_scene", "sustained",
            "terrain_fd", "terrain_sustained", "clips_pd_ge_goal", "delay_median_s", "never_declared"]
    write_csv(out / "summary.csv", scol, [[r[c] for c in scol] for r in rows])
    det_rows = []
    for r in runs:
        for f, (x, y), (u, v), sc, fa, te in zip(r.det_frame, r.det_xy, r.det_scene, r.det_score, r.det_false,
                                                 r.det_terrain):
            det_rows.append([r.score.name, int(f), round(float(x), 2), round(float(y), 2), float(sc), int(fa), int(te),
                             round(float(u), 2), round(float(v), 2)])
    write_csv(out / "detections.csv", ["sequence", "frame", "x", "y", "score", "false", "terrain", "scene_x", "scene_y"],
              det_rows)
    write_json(out / "summary.json", summary)


def cmd_dataset(args: argparse.Namespace) -> int:
    from ..enhance.conditioning import ArtefactConfig
    from ..eval.dataset import BoxMatchConfig, markdown_table, summarise
    from ..io.halmstad import read_sequences
    from ..core.validate import to_mapping

    if args.table_only:
        if not args.docs:
            raise InputError("--table-only needs --docs FILE")
        update_docs(Path(args.docs), Path(args.out).parent)
        print(f"updated {args.docs}")
        return 0
    if args.docs:
        from ..io.atomic import check_out_file

        check_out_file(args.docs, "markdown file")
    ds = Path(args.dataset) if args.dataset else DEFAULT_DATASET
    clips = _select(read_sequences(ds), args)
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError(f"--max-frames: must be >= 1, got {args.max_frames}")
    if not (0.0 < args.scale <= 1.0):
        raise InputError(f"--scale: must be in (0, 1], got {args.scale}")
    cfg = build_config(args)
    art = None
    if args.condition != "none":
        art = ArtefactConfig(grid=args.condition in ("grid", "both"),
                             polarity="auto" if args.condition in ("polarity", "both") else "config")
    try:
        match = BoxMatchConfig(margin_px=args.margin, gate_px=args.gate, warmup_s=args.warmup)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    from ..io.outdir import claim_folder

    out = claim_folder(args.out, "summary.json", force=args.force)
    label = args.label or out.name

    jobs = [(c, cfg, art, match, args.max_frames, args.declare, args.scale) for c in clips]
    runs = []
    from ..sim.executor import map_ordered

    it = map_ordered(_work, jobs, workers=args.workers)
    try:
        for k, r in enumerate(it, 1):
            runs.append(r)
            s = r.score
            if not args.quiet:
                print(f"[{k}/{len(jobs)}] {s.name}: Pd {100 * s.pd:.1f}%  false {s.false_detections}  "
                      f"events {s.fa_events} (scene {s.fa_events_scene})  sustained {s.sustained_events}  {r.ms_per_frame:.1f} ms/frame", flush=True)
    finally:
        it.close()

    scores = [r.score for r in runs]
    rows = summarise(scores, goals=GOALS)
    for row in rows:  # terrain-sourced sustained events per group
        g = [s for s in scores if s.sensor == row["sensor"] and (row["cls"] == "ALL" or s.cls == row["cls"])]
        row["terrain_sustained"] = int(sum(s.extra.get("terrain_sustained", 0) for s in g))
        row["terrain_fd"] = int(sum(s.extra.get("terrain_fd", 0) for s in g))
        row["run"] = label
    mismatched = [f"{r.score.name} ({r.decoded_frames} decoded, {c.n_frames} listed)"
                  for r, c in zip(runs, clips) if args.max_frames is None and r.decoded_frames != c.n_frames]

    _write_results(out, runs, rows, dict(
        label=label, dataset=str(ds), clips=len(clips), rows=rows, condition=args.condition, declare=args.declare,
        artefacts=to_mapping(art) if art else None, config=cfg.to_dict(), match=to_mapping(match),
        max_frames=args.max_frames, limit=args.limit, sensors=args.sensor or ["V", "IR"],
        frame_count_mismatches=mismatched, scale=args.scale,
        ms_per_frame_mean=sum(r.ms_per_frame for r in runs) / len(runs),
        command="saa dataset " + " ".join(_argv_echo(args))))
    print(markdown_table(rows, [c for c in TABLE_COLUMNS if c != "run"]))
    if mismatched:
        print(f"frame counts differ from sequences.csv: {', '.join(mismatched[:5])}")
    if args.examples:
        from ..eval.dataset import write_examples

        paths = write_examples(runs, clips, out / "examples", n=args.examples, match=match, scale=args.scale)
        print(f"{len(paths)} example frame(s) in {out / 'examples'}")
    if args.docs:
        update_docs(Path(args.docs), out.parent)
        print(f"updated {args.docs}")
    return 0


def _argv_echo(args: argparse.Namespace) -> list[str]:
    parts = [str(args.dataset or DEFAULT_DATASET), "--out", str(args.out)]
    for k in ("sensor",):
        for v in getattr(args, k) or []:
            parts += [f"--{k}", v]
    for k in ("clips", "classes", "bins", "limit", "max_frames", "filter", "config", "label"):
        v = getattr(args, k)
        if v is not None:
            parts += [f"--{k.replace('_', '-')}", str(v)]
    for v in args.set:
        parts += ["--set", v]
    if args.condition != "none":
        parts += ["--condition", args.condition]
    if args.declare != "detections":
        parts += ["--declare", args.declare]
    if args.workers != 1:
        parts += ["--workers", str(args.workers)]
    if args.scale != 1.0:
        parts += ["--scale", f"{args.scale:g}"]
    return parts


TABLE_START = "<!-- halmstad-table:start (written by saa dataset --docs; do not edit by hand) -->"
TABLE_END = "<!-- halmstad-table:end -->"


def compact_table(runs: list[dict[str, Any]]) -> str:
    """One row per run and sensor: Pd per class, then the pooled false-alarm figures."""
    from ..eval.dataset import markdown_table
    from ..io.halmstad import CLASSES

    rows = []
    for run in runs:
        for sensor in ("V", "IR"):
            by = {r["cls"]: r for r in run["rows"] if r["sensor"] == sensor}
            if "ALL" not in by:
                continue
            a = by["ALL"]
            row: dict[str, Any] = {"run": run["label"], "sensor": sensor, "clips": a["clips"], "minutes": a["eval_min"]}
            for k in sorted(CLASSES, key=("AIRPLANE", "HELICOPTER", "DRONE", "BIRD").index):
                row[f"Pd {k.lower()}"] = by[k]["pd"] if k in by else None
            row["Pd all"] = a["pd"]
            row["FA events/min"] = a["fa_per_min"]
            row["scene events/min"] = a.get("fa_per_min_scene")
            row["false det./min"] = a["fd_per_min"]
            row["sustained (terrain)"] = f"{a['sustained']} ({a.get('terrain_sustained', 0)})"
            row["median delay s"] = a["delay_median_s"]
            row["never declared"] = a["never_declared"]
            rows.append(row)
    cols = list(rows[0].keys()) if rows else []
    return markdown_table(rows, cols)


def update_docs(path: Path, root: Path) -> None:
    """Rewrite the table between the markers of the Halmstad section from every run under ``root``."""
    from ..eval.dataset import SECTION, write_docs_section
    from ..io.atomic import AtomicFile

    runs = []
    for p in sorted(root.glob("*/summary.json")):
        try:
            runs.append(json.loads(p.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError):
            continue
    lines = [TABLE_START, ""]
    if runs:
        lines.append(compact_table(runs))
        lines.append("")
        lines.append("Runs (exact commands):")
        lines.append("")
        for run in runs:
            sens = "+".join(run.get("sensors") or ["V", "IR"])
            full = (f"every {sens} clip" if run.get("limit") is None
                    else f"subset, --limit {run['limit']} per sensor and class")
            if run.get("scale", 1.0) != 1.0:
                full += f", frames and boxes resized by {run['scale']:g}"
            lines.append(f"- `{run['label']}` ({full}, {run['clips']} clips, "
                         f"{run.get('ms_per_frame_mean', math.nan):.0f} ms/frame on the shared 2-core machine): "
                         f"`{run.get('command', '')}`")
    lines += ["", TABLE_END]
    table = "\n".join(lines)
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    if SECTION in text and TABLE_START in text and TABLE_END in text:
        a = text.index(TABLE_START)
        b = text.index(TABLE_END) + len(TABLE_END)
        with AtomicFile(path, "w", newline=None) as fh:
            fh.write(text[:a] + table + text[b:])
    else:
        write_docs_section(path, table)
