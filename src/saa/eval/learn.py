"""Fitting and scoring the candidate classifier (``saa train fit``, ``saa train score``).

Two boosted-tree models, both scikit-learn (the ``train`` extra), both exported to arrays
that NumPy evaluates (:class:`saa.detect.classifier.TreeModel`: the flight core needs no
scikit-learn): ``--kind gbc``, :class:`~sklearn.ensemble.GradientBoostingClassifier`
(log-loss, ``init="zero"``, depth-3 trees, learning rate 0.1, row subsampling 0.8, seeded;
:func:`export_trees`), and ``--kind hgb``, :class:`~sklearn.ensemble.HistGradientBoostingClassifier`
(features binned to 255 levels, ``2^depth`` leaves, L2 1.0, learning rate 0.1;
:func:`export_hist_trees`), which fits the training split in seconds rather than minutes.
Boosted trees need no feature scaling and handle the mixed figures of
:data:`saa.detect.classifier.FEATURES` and the -1 of missing history.

**Weights.** Each clip's positives and its negatives carry a total weight of 1 each
(a long clip with many candidates counts as much as a short one; the classes balance);
``--balance sensor`` scales each sensor's clips to the same total. A joint model of both
sensors is never told the sensor (the pipeline does not know it): ``saa train separate``
measures how well the features alone tell them apart (:func:`sensor_separability`).

**Operating point** (:func:`choose_threshold`). Over the temporal filter's threshold (a
grid at or above the extraction's), ``combine`` (the classifier alone, or with the rule gate)
and a ``p`` threshold grid (0.05 .. 0.95 in steps of 0.05, 0.97, 0.98, 0.99), replayed
(:func:`saa.eval.candidates.score_frames`) on the validation clips, or (``--select oof``) on
those and the training clips scored by models fitted without them (:func:`out_of_fold`, 5
folds by clip): the largest Pd at no more false detections than the rule gate at the
detector's calibrated threshold, in all and on each sensor (``--per-class``: and no class of
any sensor with its Pd below the rule gate's), then the highest ``p`` threshold of that point's
plateau. :func:`score_report` replays a model per split, sensor and class and writes the
ROC (Pd against false detections per hour, per filter threshold).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..detect.classifier import FEATURES, TreeModel
from .candidates import ClipCandidates, FrameScore, declared_mask, load_cache, score_frames

GRID = tuple(np.round(np.arange(0.05, 0.96, 0.05), 2)) + (0.97, 0.98, 0.99)
#: Pd given up on the validation clips for the highest ``p`` threshold of the best point's plateau.
PD_SLACK = 0.01


def _blank_trees(T: int, M: int) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.intp],
                                          NDArray[np.intp], NDArray[np.float64]]:
    """``T`` trees of ``M`` nodes that are all leaves pointing to themselves (threshold ``+inf``,
    value 0): features, thresholds, left and right children, values, filled in by the exporters."""
    left = np.tile(np.arange(M), (T, 1))
    return np.zeros((T, M), np.intp), np.full((T, M), np.inf), left, left.copy(), np.zeros((T, M))


def export_trees(gbc: Any) -> TreeModel:
    """The trees of a fitted ``GradientBoostingClassifier(init="zero")`` (binary) as a
    :class:`TreeModel`: leaves point to themselves with threshold ``+inf``; values are
    scaled by the learning rate, so ``margin = sum of leaf values`` equals its
    ``decision_function``."""
    ests = gbc.estimators_[:, 0]
    M = max(e.tree_.node_count for e in ests)
    T = len(ests)
    feat, thr, left, right, val = _blank_trees(T, M)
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


def export_hist_trees(hgb: Any) -> TreeModel:
    """The trees of a fitted binary ``HistGradientBoostingClassifier`` (numeric features, no
    missing values) as a :class:`TreeModel`: its nodes send ``x`` left when
    ``x[f] <= num_threshold``, its leaf values carry the learning rate, and its baseline is
    the bias, so ``margin`` equals its ``decision_function``."""
    trees = [it[0].nodes for it in hgb._predictors]
    M = max(len(n) for n in trees)
    T = len(trees)
    feat, thr, left, right, val = _blank_trees(T, M)
    for t, nodes in enumerate(trees):
        idx = np.flatnonzero(~nodes["is_leaf"].astype(bool))
        feat[t, idx] = nodes["feature_idx"][idx]
        thr[t, idx] = nodes["num_threshold"][idx]
        left[t, idx] = nodes["left"][idx]
        right[t, idx] = nodes["right"][idx]
        val[t, :len(nodes)] = nodes["value"]
    return TreeModel(feat, thr, left, right, val, float(np.ravel(hgb._baseline_prediction)[0]), FEATURES)


def _weights(clips: Sequence[ClipCandidates], balance: str = "clip") -> NDArray[np.float64]:
    """Each clip's positives and its negatives weigh 1 in all; ``balance="sensor"``: then each
    sensor's clips are scaled to the same total (``n_clips / (n_sensors * n_clips_of_sensor)``)."""
    n_sensor: dict[str, int] = {}
    for c in clips:
        n_sensor[c.sensor] = n_sensor.get(c.sensor, 0) + 1
    w = []
    for c in clips:
        wc = np.zeros(len(c.label))
        for cls in (True, False):
            m = c.label == cls
            if m.any():
                wc[m] = 1.0 / m.sum()
        if balance == "sensor":
            wc *= len(clips) / (len(n_sensor) * n_sensor[c.sensor])
        w.append(wc)
    return np.concatenate(w) if w else np.zeros(0)


def balanced_subset(clips: Sequence[Any], per_class: int, seed: int = 0) -> list[Any]:
    """At most ``per_class`` clips of each (sensor, class), drawn without replacement with
    ``seed`` (a class-balanced training set; every clip of a smaller class is kept), in name
    order; ``clips`` are :class:`ClipCandidates` or :class:`saa.io.halmstad.Clip` (named by
    ``sequence``), so ``saa train extract`` and ``fit`` draw the same clips."""
    def name(c: Any) -> str:
        return str(getattr(c, "sequence", None) or c.name)

    rng = np.random.default_rng(seed)
    keep: list[Any] = []
    for key in sorted({(c.sensor, c.cls) for c in clips}):
        grp = sorted((c for c in clips if (c.sensor, c.cls) == key), key=name)
        pick = rng.permutation(len(grp))[:per_class] if len(grp) > per_class else range(len(grp))
        keep += [grp[i] for i in pick]
    return sorted(keep, key=name)


def fit(clips: Sequence[ClipCandidates], *, seed: int = 0, trees: int = 150, depth: int = 3,
        kind: str = "gbc", balance: str = "clip") -> TreeModel:
    """Fit the model on ``clips`` (module docstring): ``kind`` ``"gbc"``, scikit-learn's
    ``GradientBoostingClassifier``; ``"hgb"``, its ``HistGradientBoostingClassifier`` (binned
    features, ``2^depth`` leaves at most, L2 1.0 on the leaf values, no early stopping); the
    weights of :func:`_weights` (``balance``)."""
    try:
        from sklearn.ensemble import GradientBoostingClassifier, HistGradientBoostingClassifier
    except ImportError:  # pragma: no cover - the train extra
        raise InputError("saa train fit needs scikit-learn: pip install -e .[train]") from None
    X = np.concatenate([c.X for c in clips]).astype(np.float32)
    y = np.concatenate([c.label for c in clips]).astype(int)
    if len(np.unique(y)) < 2:
        raise InputError("saa train fit: the training clips need positive and negative candidates")
    if balance not in ("clip", "sensor"):
        raise InputError(f"saa train fit: --balance must be clip or sensor, got {balance}")
    w = _weights(clips, balance) * len(y)
    if kind == "hgb":
        hgb = HistGradientBoostingClassifier(max_iter=trees, max_depth=depth, max_leaf_nodes=2 ** depth,
                                             learning_rate=0.1, l2_regularization=1.0, early_stopping=False,
                                             random_state=seed)
        hgb.fit(X, y, sample_weight=w)
        return export_hist_trees(hgb)
    if kind != "gbc":
        raise InputError(f"saa train fit: --kind must be gbc or hgb, got {kind}")
    gbc = GradientBoostingClassifier(n_estimators=trees, max_depth=depth, learning_rate=0.1, subsample=0.8,
                                     init="zero", random_state=seed)
    gbc.fit(X, y, sample_weight=w)
    return export_trees(gbc)


def out_of_fold(clips: Sequence[ClipCandidates], *, folds: int = 5, **kw: Any) -> list[NDArray[np.float64]]:
    """``p`` of every candidate of ``clips`` from a model fitted on the other folds (clips
    dealt to ``folds`` folds in name order): scores on clips no fit saw, for choosing the
    operating point on the training clips as well as the validation ones."""
    order = sorted(range(len(clips)), key=lambda i: clips[i].name)
    fold = np.empty(len(clips), int)
    fold[order] = np.arange(len(clips)) % folds
    ps: list[NDArray[np.float64]] = [np.zeros(0)] * len(clips)
    for k in range(folds):
        model = fit([c for c, f in zip(clips, fold) if f != k], **kw)
        for i in np.flatnonzero(fold == k):
            ps[i] = model.predict(clips[i].X)
    return ps


def _curve(clips: Sequence[ClipCandidates], ps: Sequence[NDArray[np.float64]], filter_grid: Sequence[float | None],
           by_class: bool = False) -> list[dict[str, Any]]:
    """Pd and false detections of the rule gate and of every (filter threshold, combine,
    threshold) point, replayed on ``clips`` (``by_class``: also each class's Pd, and with
    clips of several sensors each sensor's false detections, the classes then named
    ``SENSOR_CLASS``)."""
    multi = len({c.sensor for c in clips}) > 1
    key = [f"{c.sensor}_{c.cls}" if multi else c.cls for c in clips]
    classes = sorted(set(key)) if by_class else []
    sensors = sorted({c.sensor for c in clips}) if by_class and multi else []

    def row(g: float | None, combine: str, t: float, masks: list[NDArray[np.bool_]]) -> dict[str, Any]:
        per = [score_frames([c], [m]) for c, m in zip(clips, masks)]
        sc = _pooled(per)
        r = {"filter_threshold": g if g is None else float(g), "combine": combine, "threshold": t, "pd": sc.pd,
             "false": sc.false, "fd_per_hour": sc.fd_per_hour, "frames": sc.frames}
        if classes:
            r["pd_class"] = {k: _pooled([q for q, kk in zip(per, key) if kk == k]).pd for k in classes}
        if sensors:
            r["false_sensor"] = {s: _pooled([q for q, c in zip(per, clips) if c.sensor == s]).false for s in sensors}
        return r

    rows = []
    for g in filter_grid:
        rows.append(row(g, "rule", float("nan"), [declared_mask(c, None, 0.0, filter_threshold=g) for c in clips]))
        for combine in ("replace", "and"):
            for t in GRID:
                rows.append(row(g, combine, float(t), [declared_mask(c, p, t, combine=combine, filter_threshold=g)
                                                       for c, p in zip(clips, ps)]))
    return rows


def _pooled(scores: Sequence[FrameScore]) -> FrameScore:
    """The clips' scores as one (what :func:`score_frames` gives for their union)."""
    return FrameScore(sum(q.objects for q in scores), sum(q.detected for q in scores),
                      sum(q.false for q in scores), sum(q.frames for q in scores),
                      scores[-1].fps if scores else 30.0)


def _no_class_worse(r: dict[str, Any], rule: dict[str, Any]) -> bool:
    return all(not np.isfinite(v) or r["pd_class"][k] >= v for k, v in rule["pd_class"].items())


def _no_more_false(r: dict[str, Any], rule: dict[str, Any]) -> bool:
    """No more false detections than the rule gate, in all and on each sensor."""
    return r["false"] <= rule["false"] and all(r["false_sensor"][k] <= v for k, v in rule.get("false_sensor", {}).items())


def choose_threshold(model: TreeModel, clips: Sequence[ClipCandidates], *, filter_grid: Sequence[float] = (),
                     default_filter: float | None = None, ps: Sequence[NDArray[np.float64]] | None = None,
                     per_class: bool = False) -> tuple[str, float, float | None, list[dict[str, Any]]]:
    """``(combine, threshold, filter_threshold, curve)`` on ``clips`` (the validation split,
    or with ``ps`` given, any clips with scores no fit of theirs made): the rule gate at
    ``default_filter`` (the detector's calibrated threshold) is the reference; among the
    points (filter threshold in ``filter_grid``, combine, threshold) with no more false
    detections than it, in all and on each sensor (``per_class``: and no class's Pd, each
    sensor's classes apart, below the rule gate's, when any
    point has that), the largest Pd (ties: fewer false detections, the higher filter
    threshold), then, at its filter threshold and combine, the highest ``p`` threshold within
    ``PD_SLACK`` of that Pd (a small selection set measures false detections coarsely: the
    stricter point of a plateau); when none, the fewest false detections. An empty
    ``filter_grid`` keeps the extraction's threshold."""
    ps = [model.predict(c.X) for c in clips] if ps is None else list(ps)
    grid: list[float | None] = list(filter_grid) or [None]
    ref = default_filter if default_filter is not None else grid[-1]
    curve = _curve(clips, ps, grid + ([ref] if ref not in grid else []), by_class=per_class)
    rule = next(r for r in curve if r["combine"] == "rule" and r["filter_threshold"] == ref)
    pts = [r for r in curve if r["combine"] != "rule" and r["filter_threshold"] in grid]
    ok = [r for r in pts if _no_more_false(r, rule)]
    if per_class and any(_no_class_worse(r, rule) for r in ok):
        ok = [r for r in ok if _no_class_worse(r, rule)]
    if ok:
        best = max(ok, key=lambda r: (r["pd"], -r["false"], r["filter_threshold"] or 0.0, r["threshold"]))
        near = [r for r in ok if r["filter_threshold"] == best["filter_threshold"] and r["combine"] == best["combine"]
                and r["pd"] >= best["pd"] - PD_SLACK]
        best = max(near, key=lambda r: r["threshold"])        # the most conservative point of the plateau
    else:
        best = min(pts, key=lambda r: (r["false"], -r["pd"]))
    return best["combine"], best["threshold"], best["filter_threshold"], curve


def load_caches(caches: Sequence[str | Path]) -> list[ClipCandidates]:
    """Every clip of the cache folders; one-line InputError when they hold none (a mistyped
    ``--cache``, or ``saa train extract`` not yet run)."""
    clips = [c for cache in caches for c in load_cache(cache)]
    if not clips:
        raise InputError(f"{', '.join(map(str, caches))}: no extracted clips (run saa train extract first)")
    return clips


def fit_cache(caches: Sequence[Path], out: Path, *, seed: int = 0, trees: int = 150, depth: int = 3,
              sensors: Sequence[str] | None = None, fixture: Path | None = None,
              filter_grid: Sequence[float] = (), default_filter: float | None = None, kind: str = "gbc",
              select: str = "val", per_class: bool = False, folds: int = 5, balance: str = "clip",
              clips_per_class: int | None = None) -> dict[str, Any]:
    """``saa train fit``: fit on the caches' training clips of ``sensors`` (at most
    ``clips_per_class`` of each sensor and class: :func:`balanced_subset`, drawn with ``seed``),
    choose the operating point (:func:`choose_threshold`) on their validation clips
    (``select="val"``) or on those and the training clips' out-of-fold scores (``"oof"``,
    :func:`out_of_fold`), save the model (with its metadata) to ``out``; returns the metadata."""
    clips = load_caches(caches)
    use = [c for c in clips if not sensors or c.sensor in sensors]
    train = [c for c in use if c.split == "train"]
    if clips_per_class is not None:
        if clips_per_class < 1:
            raise InputError(f"saa train fit: --clips-per-class must be >= 1, got {clips_per_class}")
        train = balanced_subset(train, clips_per_class, seed)
    val = [c for c in use if c.split == "val"]
    if not train or not val:
        raise InputError(f"{', '.join(map(str, caches))}: needs training and validation clips ({len(train)}, {len(val)})")
    if select not in ("val", "oof"):
        raise InputError(f"saa train fit: --select must be val or oof, got {select}")
    kw = dict(seed=seed, trees=trees, depth=depth, kind=kind, balance=balance)
    model = fit(train, **kw)
    sel, ps = list(val), [model.predict(c.X) for c in val]
    if select == "oof":
        sel, ps = list(train) + sel, out_of_fold(train, folds=folds, **kw) + ps
    combine, thr, g, curve = choose_threshold(model, sel, filter_grid=filter_grid, default_filter=default_filter,
                                              ps=ps, per_class=per_class)
    model.meta = {"threshold": thr, "combine": combine, "filter_threshold": g, "seed": seed, "trees": trees,
                  "depth": depth, "kind": kind, "select": select, "per_class": per_class, "balance": balance,
                  "clips_per_class": clips_per_class, "sensors": sorted({c.sensor for c in train}),
                  "train_clips": sorted(c.name for c in train), "val_clips": sorted(c.name for c in val),
                  "train_candidates": int(sum(len(c.label) for c in train)),
                  "train_positive": int(sum(int(c.label.sum()) for c in train)), "val_curve": curve}
    if fixture is not None:
        write_fixture(model, clips, fixture, seed=seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    return {k: v for k, v in model.meta.items() if k not in ("train_clips", "val_clips", "val_curve")}


def write_fixture(model: TreeModel, clips: Sequence[ClipCandidates], path: Path, *, seed: int = 0) -> None:
    """Write 256 held-out candidates of ``clips`` (drawn with ``seed``) and the model's ``p``
    on them to ``path`` (the tests check that the shipped weights reproduce them)."""
    held = [c for c in clips if c.split == "test"]
    rng = np.random.default_rng(seed)
    X = np.concatenate([c.X for c in held])
    pick = np.sort(rng.choice(len(X), size=min(256, len(X)), replace=False))
    np.savez_compressed(path, X=X[pick], p=model.predict(X[pick]))
    model.meta["fixture"] = path.name


def _groups(clips: Sequence[ClipCandidates], by_class: bool, pool: bool = False
            ) -> dict[tuple[str, str, str], list[ClipCandidates]]:
    groups: dict[tuple[str, str, str], list[ClipCandidates]] = {}
    for c in clips:
        for cls in ((c.cls, "ALL") if by_class else ("ALL",)):
            groups.setdefault(("all" if pool else c.split, c.sensor, cls), []).append(c)
    return dict(sorted(groups.items()))


def score_report(caches: Sequence[Path], model_path: str = "", *, threshold: float | None = None,
                 combine: str | None = None, filter_threshold: float | None = None,
                 default_filter: float | None = None, splits: Sequence[str] = ("train", "val"),
                 roc: Path | None = None, filter_grid: Sequence[float] = (), plot: Path | None = None,
                 pool: bool = False, names: Sequence[str] | None = None) -> str:
    """The replayed table (markdown): per cache, split, sensor and class (``names``: of
    those clips only), the rule gate at
    ``default_filter`` and the classifier at its operating point (its threshold, combine and
    filter threshold; each overridable): Pd, false detections per hour and per frame.
    ``roc``: a CSV of every (filter threshold in ``filter_grid``, ``p`` threshold) point
    of the classifier and the rule gate per cache, split and sensor; ``plot``: those curves.
    ``pool``: the splits scored as one (``"all"``: a test set that no fit ever saw)."""
    model = TreeModel.load(model_path)
    meta = model.meta
    t = float(meta.get("threshold", 0.5)) if threshold is None else threshold
    combine = str(meta.get("combine", "replace")) if combine is None else combine
    g = meta.get("filter_threshold") if filter_threshold is None else filter_threshold
    lines = [f"classifier: threshold {t:g}, combine {combine}, filter threshold {g}; rule gate: filter threshold "
             f"{default_filter}", "",
             "| cache | split | sensor | class | clips | Pd rule | FD/h rule | FD/frame rule "
             "| Pd classifier | FD/h classifier | FD/frame classifier |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    roc_rows: list[list[Any]] = []
    for cache in caches:
        clips = [c for c in load_caches([cache]) if c.split in splits and (names is None or c.name in names)]
        ps = {c.name: model.predict(c.X) for c in clips}
        for (sp, sensor, cls), grp in _groups(clips, True, pool).items():
            a = score_frames(grp, [declared_mask(c, None, 0.0, filter_threshold=default_filter) for c in grp])
            b = score_frames(grp, [declared_mask(c, ps[c.name], t, combine=combine, filter_threshold=g) for c in grp])
            lines.append(f"| {cache.name} | {sp} | {sensor} | {cls} | {len(grp)} | {a.pd:.3f} | {a.fd_per_hour:.0f} "
                         f"| {a.fd_per_frame:.1e} | {b.pd:.3f} | {b.fd_per_hour:.0f} | {b.fd_per_frame:.1e} |")
            if roc is not None or plot is not None:
                if cls != "ALL":
                    continue
                for row in _curve(grp, [ps[c.name] for c in grp], list(filter_grid) or [g]):
                    if row["combine"] in ("rule", combine):
                        roc_rows.append([cache.name, sp, sensor, row["filter_threshold"], row["combine"],
                                         row["threshold"], row["pd"], row["fd_per_hour"], row["frames"]])
    header = ["cache", "split", "sensor", "filter_threshold", "test", "threshold", "pd", "fd_per_hour", "frames"]
    if roc is not None:
        from ..io.atomic import write_csv

        write_csv(roc, header, roc_rows)
    if plot is not None:
        plot_roc_grid([dict(zip(header, r)) for r in roc_rows], plot)
    return "\n".join(lines)


def plot_roc_grid(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """One panel per (cache, split, sensor): Pd against false detections per hour, the
    classifier's curve over its ``p`` threshold per filter threshold, the rule gate a point
    per filter threshold (zero false detections drawn at a floor below the axis' least); sets
    without targets (no Pd) are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.atomic import AtomicFile

    panels = sorted({(r["cache"], r["split"], r["sensor"]) for r in rows if np.isfinite(r["pd"])})   # with targets
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, key in zip(axes[0], panels):
        sel = [r for r in rows if (r["cache"], r["split"], r["sensor"]) == key]
        pos = [r["fd_per_hour"] for r in sel if r["fd_per_hour"] > 0]
        floor = min(pos) / 3 if pos else 1.0
        gs = sorted({r["filter_threshold"] for r in sel})
        for k, gv in enumerate(gs):
            colour = plt.cm.viridis(k / max(len(gs) - 1, 1))
            cl = sorted([r for r in sel if r["filter_threshold"] == gv and r["test"] != "rule"],
                        key=lambda r: r["threshold"])
            ax.plot([max(r["fd_per_hour"], floor) for r in cl], [r["pd"] for r in cl], "-", color=colour,
                    label=f"classifier, gamma > {gv:g}")
            for r in sel:
                if r["filter_threshold"] == gv and r["test"] == "rule":
                    ax.plot(max(r["fd_per_hour"], floor), r["pd"], "s", color=colour, mfc="none", ms=8,
                            label=f"rule gate, gamma > {gv:g}")
        ax.set_xscale("log")
        ax.axvline(floor * 1.5, color="0.8", lw=0.8)
        ax.set_xlabel("false detections per hour (0: left of the grey line)", fontsize=8)
        ax.set_ylabel("Pd (labelled frames)")
        ax.set_title(" / ".join(key), fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=6, loc="lower right")
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    with AtomicFile(path, "wb") as f:
        f.write(buf.getvalue())


def sensor_separability(clips: Sequence[ClipCandidates], *, folds: int = 5, seed: int = 0,
                        trees: int = 50, depth: int = 3) -> dict[str, Any]:
    """How well the features alone tell a thermal candidate from a visible one (the model is
    never told the sensor): the out-of-fold AUC (folds by clip, dealt in name order) of
    ``trees`` histogram-boosted trees predicting ``sensor == "IR"``, each clip weighing 1, and
    each feature's own AUC (``max(a, 1 - a)``: either direction), the five best first."""
    try:
        from sklearn.ensemble import HistGradientBoostingClassifier
        from sklearn.metrics import roc_auc_score
    except ImportError:  # pragma: no cover - the train extra
        raise InputError("saa train separate needs scikit-learn: pip install -e .[train]") from None
    clips = sorted(clips, key=lambda c: c.name)
    if len({c.sensor for c in clips}) < 2 or len(clips) < folds:
        raise InputError(f"saa train separate: needs clips of both sensors, at least {folds}")
    X = np.concatenate([c.X for c in clips]).astype(np.float32)
    y = np.concatenate([np.full(len(c.label), c.sensor == "IR") for c in clips]).astype(int)
    w = np.concatenate([np.full(len(c.label), 1.0 / max(len(c.label), 1)) for c in clips])
    fold = np.concatenate([np.full(len(c.label), i % folds) for i, c in enumerate(clips)])
    p = np.zeros(len(y))
    for k in range(folds):
        tr = fold != k
        h = HistGradientBoostingClassifier(max_iter=trees, max_depth=depth, early_stopping=False, random_state=seed)
        h.fit(X[tr], y[tr], sample_weight=w[tr] * tr.sum())
        p[~tr] = h.predict_proba(X[~tr])[:, 1]
    single = {f: float(roc_auc_score(y, X[:, j], sample_weight=w)) for j, f in enumerate(FEATURES)}
    single = {f: max(a, 1.0 - a) for f, a in single.items()}
    best = sorted(single, key=lambda f: -single[f])[:5]
    return {"clips": {s: sum(c.sensor == s for c in clips) for s in sorted({c.sensor for c in clips})},
            "candidates": int(len(y)), "oof_auc": float(roc_auc_score(y, p, sample_weight=w)),
            "best_single": {f: round(single[f], 4) for f in best}}


def model_summary(path: str | Path) -> str:
    """The model's metadata as JSON (the model card's numbers)."""
    return json.dumps(TreeModel.load(str(path)).meta, indent=1)
