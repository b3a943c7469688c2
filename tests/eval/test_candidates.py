"""The classifier's training path on a tiny synthetic set: render, extract, fit, export,
replay; the split rule; the replayed scores against a count by hand."""

from __future__ import annotations

import numpy as np
import pytest

from saa.detect.classifier import FEATURES, TreeModel
from saa.eval.candidates import (ClipCandidates, declared_mask, extract_clip, load_cache, save_clip, score_frames,
                                 split_of)


def test_split_rule_is_a_hash_of_the_name():
    import hashlib

    names = [f"V_DRONE_{i:03d}" for i in range(400)]
    for n in names[:20]:
        h = int(hashlib.sha256(n.encode()).hexdigest()[:8], 16) % 10
        assert split_of(n) == ("test" if h < 3 else "val" if h == 3 else "train")
    share = np.mean([split_of(n) == "test" for n in names])
    assert 0.22 < share < 0.38


def _clip(frames, xy, label, declared, truth_frame, truth_box, n_frames=60):
    N = len(frames)
    return ClipCandidates("V_X_001", "V", "DRONE", 30.0, n_frames, np.asarray(frames), np.asarray(xy, float),
                          np.linspace(1, 0.5, N), np.zeros((N, len(FEATURES)), np.float32), np.ones(N, bool),
                          np.asarray(declared), np.asarray(label), np.asarray(truth_frame),
                          np.asarray(truth_box, float), np.zeros((N, 3, 40, 40), np.uint8), np.ones(N))


def test_replayed_score_counts_by_hand():
    # objects on frames 40, 41, 42 (after the 30-frame warm-up) and 10 (warm-up, not counted)
    tf = [10, 40, 41, 42]
    tb = [[50, 50, 10, 10]] * 4
    c = _clip([10, 40, 41, 41, 50], [[50, 50], [52, 51], [200, 200], [49, 50], [300, 10]],
              [True, True, False, True, False], [True, True, True, True, True], tf, tb)
    s = score_frames([c], [c.rule_declared])
    assert (s.objects, s.detected, s.false, s.frames) == (3, 2, 2, 30)
    assert s.pd == pytest.approx(2 / 3) and s.fd_per_10min == pytest.approx(600 * 2 * 30 / 30)
    p = np.array([0.9, 0.9, 0.2, 0.9, 0.6])
    d = declared_mask(c, p, 0.5, relative_contrast=0.0, relative_score=0.0)
    assert d.tolist() == [True, True, False, True, True]
    c.statistic = np.array([5.0, 3.2, 4.5, 4.5, 3.9])         # per frame: 10, 40, 41, 41, 50
    d = declared_mask(c, p, 0.5, relative_contrast=0.0, relative_score=0.0, filter_threshold=4.0)
    assert d.tolist() == [True, False, False, True, False]     # frames 40 and 50 are under 4.0
    assert declared_mask(c, None, 0.0, filter_threshold=4.0).tolist() == [True, False, True, True, False]
    s = score_frames([c], [declared_mask(c, None, 0.0, filter_threshold=4.0)])
    assert (s.detected, s.false) == (1, 1)
    assert s.fd_per_hour == pytest.approx(3600 * 30 / 30) and s.fd_per_frame == pytest.approx(1 / 30)


def _score_by_loop(clips, declared, warmup_s=1.0):
    """The replayed score as its definition reads: per labelled object after the warm-up,
    detected when a declared candidate of its frame matches its box."""
    from saa.eval.dataset import match_boxes

    obj = det = false = 0
    for c, d in zip(clips, declared):
        warm = int(round(warmup_s * c.fps))
        live = d & (c.frame >= warm)
        false += int((live & ~c.label).sum())
        for f, box in zip(c.truth_frame, c.truth_box):
            if f < warm:
                continue
            obj += 1
            m = live & (c.frame == f)
            det += bool(m.any() and match_boxes(c.xy[m], box[None]).any())
    return obj, det, false


def test_replayed_score_agrees_with_the_loop_over_objects():
    rng = np.random.default_rng(5)
    clips, masks = [], []
    for _ in range(6):
        n = 400
        frames = np.sort(rng.integers(0, 60, n))
        xy = rng.uniform(0, 120, (n, 2))
        tf = np.sort(rng.integers(0, 60, 50))
        tb = np.column_stack([rng.uniform(0, 120, (50, 2)), rng.uniform(2, 20, (50, 2))])
        clips.append(_clip(frames, xy, rng.random(n) < 0.3, rng.random(n) < 0.5, tf, tb))
        masks.append(rng.random(n) < 0.4)
    s = score_frames(clips, masks)
    assert (s.objects, s.detected, s.false) == _score_by_loop(clips, masks) and s.detected > 10
    s2 = score_frames(clips, [~m for m in masks])                   # the cached pairs serve any mask
    assert (s2.objects, s2.detected, s2.false) == _score_by_loop(clips, [~m for m in masks])


def test_declared_mask_agrees_with_the_frame_by_frame_selection():
    """The grouped selection against select_declared called frame by frame (candidates best
    first within a frame, the filter's statistic one per frame)."""
    from saa.detect.classifier import select_declared

    rng = np.random.default_rng(2)
    n = 900
    frames = np.sort(rng.integers(0, 120, n))
    score = rng.uniform(0.1, 5, n)
    order = np.lexsort((-score, frames))
    c = _clip(frames, rng.uniform(0, 100, (n, 2)), rng.random(n) < 0.3, rng.random(n) < 0.5, [], np.zeros((0, 4)))
    c.score = score[order]
    c.X[:, FEATURES.index("logA")] = np.log1p(rng.uniform(1, 60, n))
    c.rule_ok = rng.random(n) < 0.6
    c.statistic = rng.uniform(2, 6, 120)[frames]
    p = rng.random(n)
    A = np.expm1(c.X[:, FEATURES.index("logA")].astype(np.float64))
    for combine, rc, rs, mt, g in [("replace", 0.25, 0.5, 3, None), ("and", 0.25, 0.5, 3, 4.0),
                                   ("replace", 0.0, 0.0, 2, 3.0), ("and", 0.6, 0.9, 1, None)]:
        want = np.zeros(n, bool)
        for f in np.unique(frames):
            idx = np.flatnonzero(frames == f)
            if g is not None and not c.statistic[idx[0]] > g:
                continue
            ok = (p[idx] >= 0.5) & (c.rule_ok[idx] if combine == "and" else True)
            want[idx[select_declared(ok, A[idx], c.score[idx], relative_contrast=rc, relative_score=rs,
                                     max_targets=mt)]] = True
        got = declared_mask(c, p, 0.5, combine=combine, relative_contrast=rc, relative_score=rs, max_targets=mt,
                            filter_threshold=g)
        assert np.array_equal(got, want) and 0 < got.sum() < n


@pytest.mark.slow
def test_training_path_end_to_end(tmp_path):
    """Render one clip of each kind, extract its candidates through the video profile,
    fit a small model, check the export against scikit-learn and replay it."""
    pytest.importorskip("sklearn")
    from sklearn.ensemble import GradientBoostingClassifier

    from saa.eval.learn import GRID, choose_threshold, export_hist_trees, export_trees, fit, out_of_fold, score_report
    from saa.io.halmstad import read_sequences
    from saa.pipeline.config import PipelineConfig
    from saa.sim.clutter import write_dataset

    names = write_dataset(tmp_path / "ds", clips_per_kind=1, seed=3, frames=40, width=192, height=144)
    clips = read_sequences(tmp_path / "ds")
    assert sorted(c.sequence for c in clips) == sorted(names)
    cfg = PipelineConfig().for_compressed_video()
    got = [extract_clip(c, cfg) for c in clips]
    (tmp_path / "cache").mkdir()
    for g in got:
        save_clip(g, tmp_path / "cache" / f"{g.name}.npz")
    back = load_cache(tmp_path / "cache")
    assert [b.name for b in back] == sorted(names)
    assert all(np.array_equal(a.X, b.X) for a, b in zip(sorted(got, key=lambda g: g.name), back))
    none = [b for b in back if b.cls == "NONE"][0]
    assert len(none.truth_frame) == 0 and not none.label.any()
    X = np.concatenate([b.X for b in back])
    y = np.concatenate([b.label for b in back])
    assert y.any() and not y.all()                # targets found, and hard negatives
    g = GradientBoostingClassifier(n_estimators=10, max_depth=2, init="zero", random_state=0).fit(X, y)
    m = export_trees(g)
    assert np.allclose(m.predict(X), g.predict_proba(X)[:, 1], atol=1e-12)
    from sklearn.ensemble import HistGradientBoostingClassifier

    h = HistGradientBoostingClassifier(max_iter=8, max_depth=3, early_stopping=False, random_state=0).fit(X, y)
    assert np.allclose(export_hist_trees(h).margin(X), h.decision_function(X), atol=1e-9)
    hm = fit(back, trees=6, depth=2, kind="hgb")
    assert hm.depth <= 2 and hm.predict(X).shape == (len(X),)
    assert np.array_equal(fit(back, trees=6, depth=2, kind="hgb", balance="sensor").predict(X), hm.predict(X))
    oof = out_of_fold(back, folds=2, trees=4, depth=2, kind="hgb")
    assert [len(p) for p in oof] == [len(b.label) for b in back]
    model = fit(back, trees=5, depth=2)
    assert isinstance(model, TreeModel) and model.predict(X).shape == (len(X),)
    s = score_frames(back, [declared_mask(b, model.predict(b.X), 0.5) for b in back])
    assert s.objects == sum(int((b.truth_frame >= 30).sum()) for b in back)
    # the operating point: no more false detections than the rule gate at the reference threshold
    combine, t, gf, curve = choose_threshold(model, back, filter_grid=(3.0, 4.0), default_filter=4.81)
    rule = [r for r in curve if r["combine"] == "rule" and r["filter_threshold"] == 4.81][0]
    best = [r for r in curve if (r["combine"], r["threshold"], r["filter_threshold"]) == (combine, t, gf)][0]
    assert gf in (3.0, 4.0) and best["false"] <= rule["false"]
    assert all(r["pd"] <= best["pd"] for r in curve if r["combine"] != "rule" and r["false"] <= rule["false"]
               and r["filter_threshold"] in (3.0, 4.0))
    # per class: no class below the rule gate's Pd, when some point has that
    combine, t, gf, curve = choose_threshold(model, back, filter_grid=(3.0, 4.0), default_filter=4.81, ps=oof,
                                             per_class=True)
    rule = [r for r in curve if r["combine"] == "rule" and r["filter_threshold"] == 4.81][0]
    best = [r for r in curve if (r["combine"], r["threshold"], r["filter_threshold"]) == (combine, t, gf)][0]
    fair = [r for r in curve if r["combine"] != "rule" and r["false"] <= rule["false"] and r["filter_threshold"] != 4.81
            and all(not np.isfinite(v) or r["pd_class"][k] >= v for k, v in rule["pd_class"].items())]
    assert best["false"] <= rule["false"] and (not fair or best in fair)
    model.meta = {"threshold": t, "combine": combine, "filter_threshold": gf}
    model.save(tmp_path / "m.npz")
    table = score_report([tmp_path / "cache"], str(tmp_path / "m.npz"), default_filter=4.81,
                         splits=("train", "val", "test"), roc=tmp_path / "roc.csv", filter_grid=(3.0, 4.0),
                         plot=tmp_path / "roc.png")
    assert "| cache |" in table and (tmp_path / "roc.png").stat().st_size > 1000
    rows = (tmp_path / "roc.csv").read_text().splitlines()
    assert rows[0].startswith("cache,split,sensor,filter_threshold") and len(rows) > 1 + 2 * len(GRID)


def _sensor_clip(name, sensor, cls, label, rule_declared, truth_frames=()):
    """One candidate on each of frames 30..59 at (50, 50); labelled objects there on ``truth_frames``."""
    import dataclasses

    f = np.arange(30, 60)
    c = _clip(f, [[50, 50]] * 30, label, rule_declared, list(truth_frames), [[50, 50, 10, 10]] * len(truth_frames))
    return dataclasses.replace(c, name=name, sensor=sensor, cls=cls, score=np.ones(30))


def test_weights_and_balanced_subset():
    from saa.eval.learn import _weights, balanced_subset

    lab = np.arange(30) % 3 == 0
    v = [_sensor_clip(f"V_DRONE_{i:03d}", "V", "DRONE", lab, lab) for i in range(2)]
    ir = [_sensor_clip("IR_DRONE_001", "IR", "DRONE", lab, lab)]
    w = _weights(v + ir)
    assert np.allclose([w[k * 30:(k + 1) * 30][lab].sum() for k in range(3)], 1.0)     # each clip's positives: 1
    assert np.allclose([w[k * 30:(k + 1) * 30][~lab].sum() for k in range(3)], 1.0)    # and its negatives: 1
    ws = _weights(v + ir, "sensor")
    assert ws[:60].sum() == pytest.approx(ws[60:].sum()) and ws.sum() == pytest.approx(w.sum())
    clips = ([_sensor_clip(f"IR_DRONE_{i:03d}", "IR", "DRONE", lab, lab) for i in range(7)]
             + [_sensor_clip(f"IR_BIRD_{i:03d}", "IR", "BIRD", lab, lab) for i in range(2)] + v)
    sub = balanced_subset(clips, 3, seed=1)
    count = {k: sum((c.sensor, c.cls) == k for c in sub) for k in {(c.sensor, c.cls) for c in clips}}
    assert count == {("IR", "DRONE"): 3, ("IR", "BIRD"): 2, ("V", "DRONE"): 2}
    assert [c.name for c in sub] == sorted(c.name for c in sub)
    assert [c.name for c in balanced_subset(clips, 3, seed=1)] == [c.name for c in sub]
    assert len({tuple(c.name for c in balanced_subset(clips, 3, seed=s)) for s in range(8)}) > 1


def test_operating_point_holds_each_sensors_false_detections():
    """The rule gate: 10 false detections on the visible clip, none on the thermal one and none
    of its 5 targets. p = 0.5 on the targets and on 5 thermal non-targets: at p >= 0.5, Pd 1 at
    5 false detections in all (under the rule gate's 10) but 5 on the thermal clip (above its 0):
    not allowed; the chosen point is above 0.5."""
    from saa.eval.learn import choose_threshold

    f = np.arange(30, 60)
    v = _sensor_clip("V_DRONE_001", "V", "DRONE", np.zeros(30, bool), f < 40)
    ir = _sensor_clip("IR_DRONE_001", "IR", "DRONE", (f >= 40) & (f < 45), np.zeros(30, bool),
                      truth_frames=range(40, 45))
    p_ir = np.where((f >= 40) & (f < 50), 0.5, 0.0)
    model = TreeModel.load("")
    combine, t, g, curve = choose_threshold(model, [v, ir], ps=[np.zeros(30), p_ir], per_class=True)
    rule = next(r for r in curve if r["combine"] == "rule")
    assert (rule["pd"], rule["false"], rule["false_sensor"]) == (0.0, 10, {"IR": 0, "V": 10})
    assert set(rule["pd_class"]) == {"IR_DRONE", "V_DRONE"} and rule["pd_class"]["IR_DRONE"] == 0.0
    low = next(r for r in curve if r["combine"] == "replace" and r["threshold"] == 0.5)
    assert (low["pd"], low["false"], low["false_sensor"]) == (1.0, 5, {"IR": 5, "V": 0})
    assert t > 0.5


def test_train_sensor_option():
    from saa.cli.train import _sensors
    from saa.core.errors import InputError

    assert _sensors(None) is None and _sensors(["V,IR"]) == ["V", "IR"] and _sensors(["V", "IR"]) == ["V", "IR"]
    with pytest.raises(InputError, match="--sensor"):
        _sensors(["V,EO"])
