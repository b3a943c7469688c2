"""``saa train``: make the candidate classifier's training data, fit it, score it.

``saa train synth --out DIR`` renders synthetic clips with real-scene clutter
(:mod:`saa.sim.clutter`) in the Halmstad layout; ``saa train extract --cache DIR`` records the labelled candidates of the Halmstad clips
(:mod:`saa.eval.candidates`; one ``.npz`` per clip, clips already there are kept);
``saa train fit --cache DIR [--cache DIR ...] --sensor V,IR --out MODEL.npz`` fits the boosted
trees on the training split of the caches' clips of those sensors and picks the operating point
on the validation split (:mod:`saa.eval.learn`; needs the
``train`` extra: ``pip install -e .[train]``); ``saa train score --cache DIR`` replays the
rule gate and a model on each split and class; ``saa train separate`` measures how well the
features alone tell thermal candidates from visible ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..core.errors import InputError

DEFAULT_DATASET = Path("../shared/data/real/halmstad_drone_detection")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("train", help="candidate classifier: extract labelled candidates, fit, score",
                       description="Make the candidate classifier's training data, fit it, score it.")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    e = verbs.add_parser("extract", help="record the labelled candidates of the clips")
    e.add_argument("dataset", nargs="?", metavar="DATASET_DIR", help=f"default {DEFAULT_DATASET}")
    e.add_argument("--cache", required=True, metavar="DIR", help="cache folder (one .npz per clip)")
    e.add_argument("--sensor", choices=("V", "IR"), action="append", help="sensor(s) (default both)")
    e.add_argument("--splits", default="train,val,test", help="splits to extract (default all)")
    e.add_argument("--clips", help="comma-separated clip names (only those)")
    e.add_argument("--clips-per-class", type=int, default=None, metavar="N", help="at most N clips of each "
                   "sensor and class (of those selected), drawn with --seed (default all)")
    e.add_argument("--seed", type=int, default=0, help="the draw of --clips-per-class (default 0)")
    e.add_argument("--max-frames", type=int, default=None, metavar="N", help="at most N frames per clip")
    e.add_argument("--scale", type=float, default=1.0, help="resize the clips by S (0 < S <= 1)")
    e.add_argument("--filter-threshold", type=float, default=None, metavar="G",
                   help="the temporal filter's threshold during extraction (default: the calibrated one); "
                   "a lower one records the candidates of every higher threshold as well")
    e.add_argument("--quiet", action="store_true")
    y = verbs.add_parser("synth", help="render synthetic clips with real-scene clutter (Halmstad layout)")
    y.add_argument("--out", required=True, metavar="DIR")
    y.add_argument("--clips", type=int, default=8, help="clips per kind (default 8)")
    y.add_argument("--seed", type=int, default=0)
    y.add_argument("--frames", type=int, default=120)
    y.add_argument("--kinds", help="comma-separated kinds (default all: NONE,POINT,AIRPLANE,HELICOPTER,BIRD)")
    y.add_argument("--snr", type=float, default=None, help="fix the point targets' SNR (default drawn in 2-6)")
    y.add_argument("--coverage", help="comma-separated cloud covers, taken in turn (default drawn in 0-0.7)")
    f = verbs.add_parser("fit", help="fit the model on the training split; threshold on validation")
    f.add_argument("--cache", required=True, metavar="DIR", action="append", help="cache folder(s)")
    f.add_argument("--out", required=True, metavar="MODEL.npz")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--trees", type=int, default=150)
    f.add_argument("--depth", type=int, default=3)
    f.add_argument("--kind", choices=("gbc", "hgb"), default="gbc", help="boosted trees: gbc, scikit-learn's "
                   "GradientBoostingClassifier (default); hgb, its HistGradientBoostingClassifier")
    f.add_argument("--select", choices=("val", "oof"), default="val", help="clips the operating point is chosen "
                   "on: val, the validation split (default); oof, those and the training clips' out-of-fold scores")
    f.add_argument("--per-class", action="store_true", help="the operating point must not lose Pd against the "
                   "rule gate on any class of those clips (when some point does not)")
    f.add_argument("--sensor", action="append", metavar="V,IR", help="training clips' sensor(s): V, IR or V,IR "
                   "(default every sensor in the caches)")
    f.add_argument("--balance", choices=("clip", "sensor"), default="clip", help="weights: clip, each clip's "
                   "positives and negatives 1 in all (default); sensor, and each sensor's clips the same total")
    f.add_argument("--clips-per-class", type=int, default=None, metavar="N", help="at most N training clips of "
                   "each sensor and class, drawn with --seed (default all)")
    f.add_argument("--fixture", metavar="FILE.npz", help="also write a small fixture of held-out "
                   "candidates with the model's scores on it (for the tests)")
    f.add_argument("--filter-grid", metavar="G,G,...", help="temporal-filter thresholds the operating point may "
                   "use (each at least the extraction's; default: the extraction's own)")
    f.add_argument("--default-filter", type=float, default=None, metavar="G",
                   help="the rule gate's filter threshold, the reference (default: the bank's calibrated one)")
    s = verbs.add_parser("score", help="replay the rule gate and a model per split and class")
    s.add_argument("--cache", required=True, metavar="DIR", action="append")
    s.add_argument("--model", default="", metavar="MODEL.npz", help="default: the shipped model")
    s.add_argument("--threshold", type=float, default=None, help="default: the model's own")
    s.add_argument("--combine", choices=("replace", "and"), default=None, help="default: the model's own")
    s.add_argument("--splits", default="train,val", help="splits to score (default train,val; the held-out "
                   "split only when asked: --splits test)")
    s.add_argument("--filter-threshold", type=float, default=None, metavar="G",
                   help="the classifier's filter threshold (default: the model's own)")
    s.add_argument("--default-filter", type=float, default=None, metavar="G",
                   help="the rule gate's filter threshold (default: the bank's calibrated one)")
    s.add_argument("--filter-grid", metavar="G,G,...", help="filter thresholds of the --roc / --plot curves")
    s.add_argument("--roc", metavar="FILE.csv", help="write Pd and false detections per hour per threshold")
    s.add_argument("--plot", metavar="FILE.png", help="plot those curves")
    s.add_argument("--clips", help="comma-separated clip names (only those)")
    s.add_argument("--pool", action="store_true", help="score the splits as one (a test set no fit saw, "
                   "e.g. saa train synth --seed 7)")
    q = verbs.add_parser("separate", help="how well the features alone tell thermal from visible candidates")
    q.add_argument("--cache", required=True, metavar="DIR", action="append")
    q.add_argument("--splits", default="train,val", help="splits to use (default train,val)")
    q.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    if args.verb == "extract":
        return _extract(args)
    if args.verb == "synth":
        from ..sim.clutter import KINDS, write_dataset

        if args.clips < 1 or args.frames < 10:
            raise InputError("saa train synth: --clips must be >= 1 and --frames >= 10")
        kinds = tuple(args.kinds.split(",")) if args.kinds else KINDS
        if any(k not in KINDS for k in kinds):
            raise InputError(f"saa train synth: --kinds: each of {', '.join(KINDS)}, got {args.kinds}")
        try:
            cov = tuple(float(v) for v in args.coverage.split(",")) if args.coverage else None
        except ValueError:
            raise InputError(f"saa train synth: --coverage: numbers, got {args.coverage}") from None
        if cov and not all(0.0 <= v <= 0.9 for v in cov):
            raise InputError(f"saa train synth: --coverage: values in [0, 0.9], got {args.coverage}")
        if args.snr is not None and not args.snr > 0:
            raise InputError(f"saa train synth: --snr: must be > 0, got {args.snr}")
        names = write_dataset(args.out, clips_per_kind=args.clips, seed=args.seed, frames=args.frames,
                              kinds=kinds, snr=args.snr, coverage=cov)
        print(f"{len(names)} clips in {args.out}")
        return 0
    if args.verb == "fit":
        from ..eval.learn import fit_cache

        meta = fit_cache([Path(c) for c in args.cache], Path(args.out),
                         seed=args.seed, trees=args.trees, depth=args.depth, sensors=_sensors(args.sensor),
                         balance=args.balance, clips_per_class=args.clips_per_class,
                         fixture=Path(args.fixture) if args.fixture else None,
                         filter_grid=_grid(args.filter_grid), default_filter=_default_filter(args.default_filter),
                         kind=args.kind, select=args.select, per_class=args.per_class)
        print(json.dumps(meta, indent=1))
        return 0
    if args.verb == "score":
        from ..eval.learn import score_report

        print(score_report([Path(c) for c in args.cache], args.model, threshold=args.threshold, combine=args.combine,
                           filter_threshold=args.filter_threshold,
                           default_filter=_default_filter(args.default_filter), splits=args.splits.split(","),
                           roc=Path(args.roc) if args.roc else None, filter_grid=_grid(args.filter_grid),
                           plot=Path(args.plot) if args.plot else None, pool=args.pool,
                           names=args.clips.split(",") if args.clips else None))
        return 0
    if args.verb == "separate":
        from ..eval.learn import load_caches, sensor_separability

        splits = args.splits.split(",")
        clips = [c for c in load_caches([Path(c) for c in args.cache]) if c.split in splits]
        print(json.dumps(sensor_separability(clips, seed=args.seed), indent=1))
        return 0
    raise InputError("give a verb: synth, extract, fit, score or separate (saa train --help)")


def _sensors(values: list[str] | None) -> list[str] | None:
    """``--sensor V --sensor IR`` or ``--sensor V,IR``: the sensors named (None: every one)."""
    if not values:
        return None
    out = [v for text in values for v in text.split(",") if v]
    if not out or any(v not in ("V", "IR") for v in out):
        raise InputError(f"saa train fit: --sensor: V, IR or V,IR, got {','.join(values)}")
    return out


def _grid(text: str | None) -> tuple[float, ...]:
    if not text:
        return ()
    try:
        return tuple(sorted(float(v) for v in text.split(",")))
    except ValueError:
        raise InputError(f"--filter-grid: comma-separated numbers, got {text}") from None


def _default_filter(value: float | None) -> float:
    """The rule gate's filter threshold: ``value``, else the bank's calibrated one (the
    compressed-video profile's filter)."""
    from ..detect.detector import default_threshold

    return float(value) if value is not None else default_threshold("bank")


def _extract(args: argparse.Namespace) -> int:
    import cv2

    from ..eval.candidates import extract_clip, save_clip, split_of
    from ..io.halmstad import read_sequences
    from ..pipeline.config import PipelineConfig

    cv2.setNumThreads(1)
    if not (0.0 < args.scale <= 1.0):
        raise InputError(f"--scale: must be in (0, 1], got {args.scale}")
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError(f"--max-frames: must be >= 1, got {args.max_frames}")
    clips = read_sequences(Path(args.dataset) if args.dataset else DEFAULT_DATASET)
    splits = set(args.splits.split(","))
    names = set(args.clips.split(",")) if args.clips else None
    clips = [c for c in clips if (not args.sensor or c.sensor in args.sensor) and split_of(c.sequence) in splits
             and (names is None or c.sequence in names)]
    if args.clips_per_class is not None:
        from ..eval.learn import balanced_subset

        if args.clips_per_class < 1:
            raise InputError(f"--clips-per-class: must be >= 1, got {args.clips_per_class}")
        clips = balanced_subset(clips, args.clips_per_class, args.seed)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    cfg = PipelineConfig().for_compressed_video()
    if args.filter_threshold is not None:
        cfg = cfg.with_stage("detect", threshold=args.filter_threshold)
    for k, c in enumerate(clips, 1):
        out = cache / f"{c.sequence}.npz"
        if out.exists():
            continue
        r = extract_clip(c, cfg, max_frames=args.max_frames, scale=args.scale)
        save_clip(r, out)
        if not args.quiet:
            print(f"[{k}/{len(clips)}] {c.sequence} ({split_of(c.sequence)}): {len(r.frame)} candidates, "
                  f"{int(r.label.sum())} positive, {r.n_frames} frames", flush=True)
    return 0
