"""Candidate classifier: the tree evaluator against a node-by-node walk, the features against
their definitions, the selection against the rule gate's, the shipped model against its
recorded scores, and the stage in the pipeline."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest
from _candfeatures_ref import reference

from saa.core.errors import ConfigError, InputError
from saa.detect.candfeatures import FEATURES, LAGS, PATCH, features, patch_stack
from saa.detect.classifier import CandidateClassifier, ClassifierConfig, TreeModel, select_declared
from saa.detect.declare import DeclarationGate

FIXTURE = Path(__file__).parent / "data" / "classifier_fixture.npz"


def _random_trees(rng: np.random.Generator, T: int, depth: int, F: int) -> TreeModel:
    """Complete binary trees in breadth-first order; leaves point to themselves."""
    M = 2 ** (depth + 1) - 1
    feat = rng.integers(0, F, (T, M))
    thr = rng.normal(0, 1, (T, M))
    left = np.tile(np.arange(M), (T, 1))
    right = left.copy()
    inner = np.arange(2 ** depth - 1)
    left[:, inner], right[:, inner] = 2 * inner + 1, 2 * inner + 2
    thr[:, 2 ** depth - 1:] = np.inf
    return TreeModel(feat, thr, left, right, rng.normal(0, 1, (T, M)), 0.3, tuple(f"f{i}" for i in range(F)))


def _walk(m: TreeModel, x: np.ndarray) -> float:
    """The slow, obvious evaluation: follow each tree from its root to a leaf."""
    total = m.bias
    for t in range(m.feature.shape[0]):
        n = 0
        while m.left[t, n] != n:
            n = m.left[t, n] if np.float32(x[m.feature[t, n]]) <= m.threshold[t, n] else m.right[t, n]
        total += m.value[t, n]
    return total


def test_trees_agree_with_a_node_by_node_walk():
    rng = np.random.default_rng(1)
    m = _random_trees(rng, T=7, depth=4, F=5)
    assert m.depth == 4
    X = rng.normal(0, 1, (50, 5)).astype(np.float32)
    ref = np.array([_walk(m, x) for x in X])
    assert np.allclose(m.margin(X), ref, rtol=0, atol=1e-12)
    assert np.allclose(m.predict(X), 1 / (1 + np.exp(-ref)))
    with pytest.raises(ValueError, match="must be"):
        m.margin(np.zeros((3, 4)))


def test_trees_compare_float32_inputs_with_float64_thresholds_exactly():
    """A float32 ``x`` on either side of a float64 threshold a hair from it goes where
    ``x <= thr`` in float64 sends it."""
    x0 = np.float32(0.3)
    for thr in (float(x0), np.nextafter(float(x0), 1.0), np.nextafter(float(x0), 0.0), 1e39, -1e39):
        feat = np.zeros((1, 3), np.intp)
        m = TreeModel(feat, np.array([[thr, np.inf, np.inf]]), np.array([[1, 1, 2]]), np.array([[2, 1, 2]]),
                      np.array([[0.0, -1.0, 1.0]]), 0.0, ("f0",))
        for x in (x0, np.nextafter(x0, np.float32(1)), np.nextafter(x0, np.float32(0))):
            want = -1.0 if float(x) <= thr else 1.0
            assert m.margin(np.array([[x]], np.float32))[0] == want, (thr, x)


def test_model_save_and_load(tmp_path):
    rng = np.random.default_rng(2)
    m = _random_trees(rng, T=3, depth=2, F=len(FEATURES))
    m.names = FEATURES
    m.meta = {"threshold": 0.4}
    m.save(tmp_path / "m.npz")
    back = TreeModel.load(str(tmp_path / "m.npz"))
    X = rng.normal(0, 1, (20, len(FEATURES)))
    assert np.array_equal(back.margin(X), m.margin(X))
    assert back.meta == {"threshold": 0.4}
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(InputError, match="bad.npz: not a candidate classifier model"):
        TreeModel.load(str(tmp_path / "bad.npz"))


def test_shipped_model_reproduces_its_recorded_scores():
    """The package's weights load and give the scores recorded when they were fitted
    (``saa train fit --fixture``) on held-out candidates."""
    m = TreeModel.load()
    assert m.names == FEATURES and 0 < m.meta["threshold"] < 1
    size = (resources.files("saa") / "data" / "candidate_classifier.npz").stat().st_size  # type: ignore[attr-defined]
    assert size <= 5 * 2 ** 20
    with np.load(FIXTURE) as z:
        assert np.allclose(m.predict(z["X"]), z["p"], rtol=0, atol=1e-9)
        assert 0.02 < (z["p"] >= m.meta["threshold"]).mean() < 0.98     # the fixture tests both sides


def test_config_checks():
    with pytest.raises(ConfigError, match="threshold"):
        ClassifierConfig(threshold=1.5)
    with pytest.raises(ConfigError, match="enabled"):
        ClassifierConfig(enabled=1)  # type: ignore[arg-type]


def test_selection_is_the_rule_gates():
    score = np.array([1.0, 0.8, 0.6, 0.3, 0.1])
    A = np.array([40.0, 5.0, 30.0, 50.0, 60.0])
    ok = np.array([False, True, True, True, True])
    # f_c: 5 < 0.25 * 60 is dropped; relative score >= 0.5 * 0.6 keeps 0.6 and 0.3; max 3
    idx = select_declared(ok, A, score, relative_contrast=0.25, relative_score=0.5, max_targets=3)
    assert idx.tolist() == [2, 3]
    assert select_declared(ok, A, score, relative_contrast=0.0, relative_score=0.0, max_targets=2).tolist() == [1, 2]
    assert select_declared(np.zeros(5, bool), A, score, relative_contrast=0.25, relative_score=0.5,
                           max_targets=3).tolist() == []


def _sky_with(xy: list[tuple[int, int]], amp: float = -40.0, shape=(120, 160), seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = 150.0 + rng.normal(0, 2.0, shape) + 0.1 * np.arange(shape[1])[None, :]
    for x, y in xy:
        img[y - 1:y + 2, x - 1:x + 2] += amp
    return np.clip(img, 0, 255).astype(np.uint8)


def test_features_follow_their_definitions():
    img = _sky_with([(60, 50), (110, 70)])
    cv2.line(img, (110, 72), (110, 110), 120, 1)                    # a mast under the second dot
    xy = np.array([[60.0, 50.0], [110.0, 70.0]])
    stack = patch_stack([img, None, None], xy)
    X = features(stack, np.array([2.0, 0.5]), 4.0)
    assert X.shape == (2, len(FEATURES))
    assert np.allclose(X, reference(stack, np.array([2.0, 0.5]), 4.0), rtol=1e-4, atol=1e-4)
    col = {n: i for i, n in enumerate(FEATURES)}
    assert (X[:, col["polarity"]] == -1.0).all()
    assert X[1, col["line"]] > 5 * X[0, col["line"]]               # the mast is a line
    assert X[1, col["score_rel"]] == pytest.approx(0.25) and X[1, col["rank"]] == 1
    assert (X[:, col["centre_lag1"]:] == -1).all()                 # no history: -1


def test_batched_features_agree_with_the_candidate_by_candidate_reference():
    """Moving and static dots, bright and dark, a mast, a cloud edge, bare sky, candidates
    at the image border, and one whose history is missing."""
    rng = np.random.default_rng(5)
    frames = []
    for k in range(4):
        img = _sky_with([(60 + 2 * k, 50), (110, 70), (3, 60)], seed=k, shape=(120, 200)).astype(float)
        img[20:24, 150 + k:154 + k] += 45.0                            # a bright moving blob
        img[80:, 170:] -= 25.0 * (1 + 0.1 * k)                          # a cloud edge
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    cv2.line(frames[3], (110, 72), (110, 110), 120, 1)
    xy = np.array([[66.0, 50.0], [110.0, 70.0], [3.0, 60.0], [156.0, 22.0], [170.0, 80.0], [30.0, 100.0],
                   [197.0, 118.0]])
    score = np.sort(rng.uniform(0.1, 3.0, len(xy)))[::-1]
    stack = patch_stack([frames[3], frames[2], frames[0]], xy)
    stack[5, 2] = 0                                                    # one candidate without the lag-3 frame
    X = features(stack, score, 6.5)
    R = reference(stack, score, 6.5)
    for j, name in enumerate(FEATURES):
        assert np.allclose(X[:, j], R[:, j], rtol=1e-4, atol=2e-4), name
    assert (X[5, FEATURES.index("centre_lag3"):] == -1).all() and X[5, FEATURES.index("centre_lag1")] != -1


def test_patch_stack_replicates_the_border():
    img = (np.arange(60 * 80) % 251).reshape(60, 80).astype(np.uint8)
    st = patch_stack([img], [[2.0, 30.0], [40.0, 30.0]])
    h = PATCH // 2
    assert np.array_equal(st[1, 0], img[30 - h:30 + h, 40 - h:40 + h])
    ref = img[np.ix_(np.clip(np.arange(30 - h, 30 + h), 0, 59), np.clip(np.arange(2 - h, 2 + h), 0, 79))]
    assert np.array_equal(st[0, 0], ref)


def test_motion_features_tell_a_static_peak_from_a_moving_one():
    still = [_sky_with([(60, 50), (100 + 2 * k, 60)], seed=k) for k in range(4)]
    xy = np.array([[60.0, 50.0], [106.0, 60.0]])                   # both where they are now
    X = features(patch_stack([still[3], still[2], still[0]], xy), np.array([1.0, 1.0]), 1.0)
    col = {n: i for i, n in enumerate(FEATURES)}
    assert X[0, col["centre_lag3"]] > 0.8 and X[0, col["shift_lag3"]] == 0 and X[0, col["ncc_lag3"]] > 0.9
    assert X[1, col["centre_lag3"]] < 0.5                           # it was 6 px away 3 frames ago
    assert X[1, col["shift_lag3"]] == pytest.approx(6.0) and X[1, col["diff_lag1"]] > 0.5
    assert LAGS == (1, 3)


class _Const:
    """A detector stand-in: fixed candidates; ``cfg`` carries the selection settings."""

    class cfg:  # noqa: N801 - mimics DetectorConfig's attributes
        max_targets = 3
        relative_score = 0.0

    def __init__(self, xy: np.ndarray) -> None:
        self.xy = xy

    def candidates(self, out, k):
        return self.xy[:k], np.linspace(1.0, 0.5, len(self.xy))[:k]


def test_stage_declares_what_the_model_accepts_and_records_the_rule_verdict():
    from saa.core.types import Detections
    from saa.tbd.base import TBDOutput

    img = _sky_with([(60, 50), (110, 70)])
    xy = np.array([[60.0, 50.0], [110.0, 70.0], [30.0, 90.0]])     # two dots and bare sky
    det = _Const(xy)
    out = TBDOutput(5.0, np.zeros((1, 1), np.float32), (0.0, 0.0))
    declared = Detections(xy[:1], np.ones(1), 5.0)
    yes = CandidateClassifier(cfg=ClassifierConfig(enabled=True), model=TreeModel.constant(0.9))
    got = yes.step(out, img, det, declared)
    assert len(got) == 2                        # f_c drops the bare sky (A under a quarter)
    no = CandidateClassifier(cfg=ClassifierConfig(enabled=True), model=TreeModel.constant(0.1))
    assert len(no.step(out, img, det, declared)) == 0
    rec = CandidateClassifier(cfg=ClassifierConfig(enabled=True), model=TreeModel.constant(0.1))
    rec.recorder = []
    gate_says = DeclarationGate().step(out, img, det, declared)
    got = rec.step(out, img, det, declared)
    assert np.array_equal(got.xy, gate_says.xy)               # recording declares the rule verdict
    frame, rxy, score, stat, stack, r_ok, r_dec = rec.recorder[0]
    assert frame == 0 and stat == 5.0 and stack.shape == (3, 1 + len(LAGS), PATCH, PATCH)
    assert r_dec.sum() == len(gate_says)
    assert len(yes.step(out, img, det, Detections.empty(0.0))) == 0    # nothing declared: nothing


def test_pipeline_switch():
    from saa.core.camera import Camera
    from saa.core.frame import Frame
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline

    cfg = PipelineConfig().for_compressed_video().with_stage("classifier", enabled=True)
    p = Pipeline(cfg, Camera.from_hfov(51.0, 160, 120))
    assert isinstance(p.gate, CandidateClassifier)
    for k in range(5):
        p.step(Frame(k, k / 30, _sky_with([(60 + k, 50)], seed=k)))
    assert type(Pipeline(PipelineConfig().for_compressed_video(), Camera.from_hfov(51.0, 160, 120)).gate) is DeclarationGate


def test_pipeline_takes_the_operating_points_filter_threshold():
    """With the classifier on, the temporal filter runs at the threshold recorded with the
    model, unless ``detect.threshold`` is set; the rule gate keeps the calibrated one."""
    from saa.core.camera import Camera
    from saa.detect.detector import default_threshold
    from saa.pipeline.config import PipelineConfig
    from saa.pipeline.pipeline import Pipeline

    cam = Camera.from_hfov(51.0, 160, 120)
    video = PipelineConfig().for_compressed_video()
    g = TreeModel.load().meta["filter_threshold"]
    assert Pipeline(video.with_stage("classifier", enabled=True), cam).detector.threshold == g
    assert Pipeline(video, cam).detector.threshold == default_threshold("bank")
    own = video.with_stage("classifier", enabled=True).with_stage("detect", threshold=5.5)
    assert Pipeline(own, cam).detector.threshold == 5.5
    fixed = video.with_stage("classifier", enabled=True, threshold_from_model=False, filter_threshold=3.7)
    assert Pipeline(fixed, cam).detector.threshold == 3.7
