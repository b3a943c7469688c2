"""Fitting and scoring the candidate classifier (``saa train fit``, ``saa train score``).

The model is scikit-learn's :class:`~sklearn.ensemble.GradientBoostingClassifier`
(log-loss, ``init="zero"``, depth-3 trees, learning rate 0.1, row subsampling 0.8, seeded):
boosted trees need no feature scaling, handle the mixed figures of
:data:`saa.detect.classifier.FEATURES` and the -1 of missing history, fit the training
split on this machine in about a minute, and export to arrays that NumPy evaluates
(:func:`export_trees`, :class:`saa.detect.classifier.TreeModel`) so the flight core needs no
scikit-learn. scikit-learn is the ``train`` extra.

**Weights.** Each clip's positives and its negatives carry a total weight of 1 each
(a long clip with many candidates counts as much as a short one; the classes balance).

**Operating point.** Over ``combine`` (the classifier alone, or with the rule gate) and a
threshold grid 0.05 .. 0.95, replayed on the validation clips
(:func:`saa.eval.candidates.score_frames`): among the points whose Pd is at least the rule
gate's there, the one with the fewest false detections; when there is none, the largest Pd
at no more false detections than the rule gate's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..detect.classifier import FEATURES, TreeModel
from .candidates import ClipCandidates, declared_mask, load_cache, score_frames

GRID = tuple(np.round(np.arange(0.05, 0.96, 0.05), 2))


def export_trees(gbc: Any) -> TreeModel:
    """The trees of a fitted ``GradientBoostingClassifier(init="zero")`` (binary) as a
    :class:`TreeModel`: leaves point to themselves with threshold ``+inf``; values are
    scaled by the learning rate, so ``margin = sum of leaf values`` equals its
    ``decision_function``."""
    ests = gbc.estimators_[:, 0]
    M = max(e.tree_.node_count for e in ests)
    T = len(ests)
    feat = np.zeros((T, M), np.intp)
    thr = np.full((T, M), np.inf)
    left = np.tile(np.arange(M), (T, 1))
    right = left.copy()
    val = np.zeros((T, M))
    for t, e in enumerate(ests):
        tr = e.tree_
        n = tr.node_count
        inner = tr.children_left[:n] >= 0
        idx = np.flatnonzero(inner)
        feat[t, idx] = tr.feature[idx]
        thr[t, idx] = tr.threshold[idx]
        left[t, idx] = tr.children_left[idx]
        right[t, idx] = tr.children_right[idx]
        val[t, :n] = tr.value[:n, 0, 0] * gbc.learning_rate
    return TreeModel(feat, thr, left, right, val, 0.0, FEATURES)


def _weights(clips: Sequence[ClipCandidates]) -> NDArray[np.float64]:
    w = []
    for c in clips:
        wc = np.zeros(len(c.label))
        for cls in (True, False):
            m = c.label == cls
            if m.any():
                wc[m] = 1.0 / m.sum()
        w.append(wc)
    return np.concatenate(w) if w else np.zeros(0)


def fit(clips: Sequence[ClipCandidates], *, seed: int = 0, trees: int = 150, depth: int = 3) -> TreeModel:
    """Fit the model on ``clips`` (module docstring)."""
    try:
        from sklearn.ensemble import GradientBoostingClassifier
    except ImportError:  # pragma: no cover - the train extra
        raise InputError("saa train fit needs scikit-learn: pip install -e .[train]") from None
    X = np.concatenate([c.X for c in clips]).astype(np.float32)
    y = np.concatenate([c.label for c in clips]).astype(int)
    if len(np.unique(y)) < 2:
        raise InputError("saa train fit: the training clips need positive and negative candidates")
    gbc = GradientBoostingClassifier(n_estimators=trees, max_depth=depth, learning_rate=0.1, subsample=0.8,
                                     init="zero", random_state=seed)
    gbc.fit(X, y, sample_weight=_weights(clips) * len(y))
    return export_trees(gbc)


def choose_threshold(model: TreeModel, clips: Sequence[ClipCandidates]
                     ) -> tuple[str, float, list[dict[str, Any]]]:
    """``(combine, threshold, curve)``: the operating point of the module docstring on ``clips``."""
    ps = [model.predict(c.X) for c in clips]
    rule = score_frames(clips, [declared_mask(c, None, 0.0) for c in clips])
    curve = []
    for combine in ("replace", "and"):
        for t in GRID:
            s = score_frames(clips, [declared_mask(c, p, t, combine=combine) for c, p in zip(clips, ps)])
            curve.append({"combine": combine, "threshold": float(t), "pd": s.pd, "false": s.false})
    ok = [r for r in curve if r["pd"] >= rule.pd]
    if ok:                                 # as many detections as the rules, fewest false ones
        best = min(ok, key=lambda r: (r["false"], -r["pd"], r["threshold"]))
    else:                                  # else: most detections at no more false ones
        ok = [r for r in curve if r["false"] <= rule.false] or curve
        best = max(ok, key=lambda r: (r["pd"], -r["false"]))
    curve.append({"combine": "rule", "threshold": float("nan"), "pd": rule.pd, "false": rule.false})
    return best["combine"], best["threshold"], curve


def fit_cache(caches: Sequence[Path], out: Path, *, seed: int = 0, trees: int = 150, depth: int = 3,
              sensors: Sequence[str] | None = None, fixture: Path | None = None) -> dict[str, Any]:
    """``saa train fit``: fit on the caches' training clips, threshold on their validation
    clips, save the model (with its metadata) to ``out``; returns the metadata."""
    clips = [c for cache in caches for c in load_cache(cache)]
    if not clips:
        raise InputError(f"{', '.join(map(str, caches))}: no extracted clips (run saa train extract first)")
    use = [c for c in clips if not sensors or c.sensor in sensors]
    train = [c for c in use if c.split == "train"]
    val = [c for c in use if c.split == "val"]
    if not train or not val:
        raise InputError(f"{', '.join(map(str, caches))}: needs training and validation clips ({len(train)}, {len(val)})")
    model = fit(train, seed=seed, trees=trees, depth=depth)
    combine, thr, curve = choose_threshold(model, val)
    model.meta = {"threshold": thr, "combine": combine, "seed": seed, "trees": trees, "depth": depth,
                  "train_clips": sorted(c.name for c in train), "val_clips": sorted(c.name for c in val),
                  "train_candidates": int(sum(len(c.label) for c in train)),
                  "train_positive": int(sum(int(c.label.sum()) for c in train)), "val_curve": curve}
    if fixture is not None:
        held = [c for c in clips if c.split == "test"]
        rng = np.random.default_rng(seed)
        X = np.concatenate([c.X for c in held])
        pick = np.sort(rng.choice(len(X), size=min(256, len(X)), replace=False))
        np.savez_compressed(fixture, X=X[pick], p=model.predict(X[pick]))
        model.meta["fixture"] = fixture.name
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    return {k: v for k, v in model.meta.items() if k not in ("train_clips", "val_clips", "val_curve")}


def score_report(caches: Sequence[Path], model_path: str = "", *, threshold: float | None = None,
                 combine: str | None = None,
                 splits: Sequence[str] = ("train", "val"), roc: Path | None = None) -> str:
    """The replayed table (markdown): per cache, split, sensor and class, the rule gate
    and the classifier at its threshold (Pd, false detections per 10 min)."""
    model = TreeModel.load(model_path)
    t = float(model.meta.get("threshold", 0.5)) if threshold is None else threshold
    combine = str(model.meta.get("combine", "replace")) if combine is None else combine
    lines = [f"threshold {t:g}, combine {combine}", "",
             "| cache | split | sensor | class | clips | Pd rule | FD/10 min rule | Pd classifier | FD/10 min classifier |",
             "|---|---|---|---|---|---|---|---|---|"]
    roc_rows = []
    for cache in caches:
        clips = [c for c in load_cache(cache) if c.split in splits]
        ps = {c.name: model.predict(c.X) for c in clips}
        groups: dict[tuple[str, str, str], list[ClipCandidates]] = {}
        for c in clips:
            for cls in (c.cls, "ALL"):
                groups.setdefault((c.split, c.sensor, cls), []).append(c)
        for (sp, sensor, cls), g in sorted(groups.items()):
            a = score_frames(g, [declared_mask(c, None, 0.0) for c in g])
            b = score_frames(g, [declared_mask(c, ps[c.name], t, combine=combine) for c in g])
            lines.append(f"| {cache.name} | {sp} | {sensor} | {cls} | {len(g)} | {a.pd:.3f} | {a.fd_per_10min:.1f} "
                         f"| {b.pd:.3f} | {b.fd_per_10min:.1f} |")
            if roc is not None and cls == "ALL":
                for tt in GRID:
                    s = score_frames(g, [declared_mask(c, ps[c.name], tt, combine=combine) for c in g])
                    roc_rows.append([cache.name, sp, sensor, float(tt), s.pd, s.fd_per_10min])
                roc_rows.append([cache.name, sp, sensor, "rule", a.pd, a.fd_per_10min])
    if roc is not None:
        from ..io.atomic import write_csv

        write_csv(roc, ["cache", "split", "sensor", "threshold", "pd", "fd_per_10min"], roc_rows)
    return "\n".join(lines)


def model_summary(path: str | Path) -> str:
    """The model's metadata as JSON (the model card's numbers)."""
    return json.dumps(TreeModel.load(str(path)).meta, indent=1)
