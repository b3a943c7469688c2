"""Candidate classifier: a learned p(aircraft-like) for each candidate peak of a declared frame.

The temporal filter says *where* the evidence is; the classifier says whether the image
there looks like an airborne object. :class:`CandidateClassifier` takes the place of the
rule gate (:class:`saa.detect.declare.DeclarationGate`, whose memory of rejected
structures it keeps): on a frame the detector declares, each of the first ``n_candidates``
peaks gets a feature vector (:func:`saa.detect.candfeatures.features`) and a probability ``p`` from a
boosted-tree model (:class:`TreeModel`); the peaks with ``p >= threshold`` are declared
under the gate's selection rules (:func:`select_declared`). A target is declared when the
filter's statistic crosses its threshold *and* the classifier agrees.

**Features**: a 40 x 40 patch stack from the stabilised frames (now, 1 and 3 frames ago,
both polarities by the centre's sign) and the filter's evidence (score, rank, statistic),
turned into :data:`saa.detect.candfeatures.FEATURES` (the rule gate's measurements among
them, computed for all candidates at once; :mod:`saa.detect.candfeatures`).

**Structures.** A candidate the classifier rejects but that is bright (``A >= a_min`` and
``A >= k sigma``, the rule gate's thresholds) counts as a structure sighting; three in place
remove it from the filter's input for a while, as the rule gate does (``combine = "and"``:
the rule gate's structures).

The model is trained by ``saa train`` (:mod:`saa.eval.candidates`, :mod:`saa.eval.learn`)
and shipped as ``saa/data/candidate_classifier.npz`` with its operating point (``p``
threshold, ``combine``, the temporal filter's threshold: the pipeline lowers
``detect.threshold`` to it) and the features version it was fitted on (a model of other
features is refused). Inference is NumPy only: ``depth`` vectorised steps down all trees.
Off by default (``classifier.enabled``); the held-out figures against the rule gate, and why
it stays off: ``docs/classifier.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import ConfigError, InputError
from ..core.types import Detections, Transform
from ..core.validate import check_choice, check_range, note_allowed
from ..tbd.base import TBDOutput
from .candfeatures import FEATURES, LAGS, features, patch_stack
from .candfeatures import VERSION as FEATURE_VERSION
from .declare import DeclarationGate, DeclareConfig

__all__ = ["CandidateClassifier", "ClassifierConfig", "FEATURES", "TreeModel", "classifier_filter_threshold",
           "select_declared", "DEFAULT_MODEL"]

#: The shipped model (package data).
DEFAULT_MODEL = "candidate_classifier.npz"

COMBINE = ("replace", "and")


@dataclass(frozen=True)
class ClassifierConfig:
    """Settings of the candidate classifier (off by default).

    Attributes
    ----------
    enabled : bool
        Declare through the classifier instead of the rule gate (with ``declare.enabled``).
    model : str
        Path of a model ``.npz`` written by ``saa train fit``; ``""``: the shipped one.
    threshold : float
        Least ``p`` for a declaration.
    n_candidates : int
        Candidate peaks classified per declared frame (best first).
    combine : str
        ``"replace"``: a candidate is declared when ``p >= threshold``; ``"and"``: when it
        also passes the rule gate (:meth:`DeclarationGate.step`'s tests, both frames).
    threshold_from_model : bool
        Use the operating point recorded with the model (``saa train fit``: threshold, combine,
        filter threshold) instead of ``threshold``, ``combine`` and ``filter_threshold``.
    filter_threshold : float or None
        The temporal filter's threshold while the classifier declares (the pipeline sets
        ``detect.threshold`` to it when that is not set); None: the detector's own.
    """

    enabled: bool = False
    model: str = ""
    threshold: float = 0.5
    n_candidates: int = 5
    combine: str = "replace"
    threshold_from_model: bool = True
    filter_threshold: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"enabled: must be true or false, got {self.enabled!r}")
        note_allowed("model", "a path to a model .npz; empty: the shipped model")
        if not isinstance(self.model, str):
            raise ConfigError(f"model: must be a path string, got {self.model!r}")
        check_range("threshold", self.threshold, 0, 1)
        check_range("n_candidates", self.n_candidates, 1, 100, integer=True)
        check_choice("combine", self.combine, COMBINE)
        if not isinstance(self.threshold_from_model, bool):
            raise ConfigError(f"threshold_from_model: must be true or false, got {self.threshold_from_model!r}")
        if self.filter_threshold is not None:
            check_range("filter_threshold", self.filter_threshold, -1e9, 1e9)
        else:
            note_allowed("filter_threshold", "not set, or in [-1e+09, 1e+09]")


class TreeModel:
    """Gradient-boosted regression trees on the log-odds: ``p = 1 / (1 + exp(-m))``,
    ``m = b + sum_t v_t(leaf_t(x))``; a node sends ``x`` left when ``x[f] <= thr`` (float32
    ``x``, as scikit-learn's trees). Arrays are ``(T, M)``, leaves point to themselves."""

    def __init__(self, feature: NDArray, threshold: NDArray, left: NDArray, right: NDArray, value: NDArray,
                 bias: float = 0.0, names: tuple[str, ...] = FEATURES, meta: dict | None = None) -> None:
        self.feature = np.asarray(feature, np.intp)
        self.threshold = np.asarray(threshold, np.float64)
        self.left = np.asarray(left, np.intp)
        self.right = np.asarray(right, np.intp)
        self.value = np.asarray(value, np.float64)
        self.bias = float(bias)
        self.names = tuple(names)
        self.meta = dict(meta or {})
        T, M = self.feature.shape
        self.depth = _depth(self.left, self.right)
        base = np.arange(T)[:, None] * M                      # flat arrays of all trees
        self._base = base.T
        self._feat, self._val = self.feature.ravel(), self.value.ravel()
        thr = self.threshold.ravel()
        with np.errstate(over="ignore"):           # the largest float32 <= thr: the same test for float32 x
            t32 = thr.astype(np.float32)
        self._thr = np.where(t32.astype(np.float64) > thr, np.nextafter(t32, np.float32(-np.inf)), t32)
        self._child = np.stack([(self.left + base).ravel(), (self.right + base).ravel()], axis=1).ravel()

    @classmethod
    def constant(cls, p: float = 0.5) -> "TreeModel":
        """One single-leaf tree: ``p`` for every input (recording before any model exists)."""
        z = np.zeros((1, 1), np.intp)
        return cls(z, np.full((1, 1), np.inf), z, z, np.zeros((1, 1)), float(np.log(p / (1.0 - p))))

    def margin(self, X: ArrayLike) -> NDArray[np.float64]:
        """The log-odds ``m`` of each row of ``X`` (N, F)."""
        x = np.asarray(X, np.float32)
        if x.ndim != 2 or x.shape[1] != len(self.names):
            raise ValueError(f"TreeModel: X must be (N, {len(self.names)}), got {x.shape}")
        node = np.broadcast_to(self._base, (len(x), self._base.shape[1])).copy()   # flat (tree, node) index
        xoff = (np.arange(len(x)) * x.shape[1])[:, None]
        xf = x.ravel()
        for _ in range(self.depth):                   # children at 2 node (left) and 2 node + 1 (right)
            right = ~(xf[xoff + self._feat.take(node)] <= self._thr.take(node))
            node = self._child.take(2 * node + right)
        return self.bias + self._val.take(node).sum(axis=1)

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """``p`` of each row of ``X``."""
        return 1.0 / (1.0 + np.exp(-self.margin(X)))

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, feature=self.feature.astype(np.int16), threshold=self.threshold,
                            left=self.left.astype(np.int16), right=self.right.astype(np.int16),
                            value=self.value, bias=np.float64(self.bias), names=np.array(self.names),
                            meta=np.array(json.dumps(self.meta)), feature_version=np.int64(FEATURE_VERSION))

    @classmethod
    def load(cls, path: str | Path = "") -> "TreeModel":
        """A saved model; ``""``: the shipped one."""
        src = resources.files("saa") / "data" / DEFAULT_MODEL if not path else Path(path)
        try:
            with src.open("rb") as fh, np.load(fh, allow_pickle=False) as z:
                names = tuple(str(n) for n in z["names"])
                fv = int(z["feature_version"]) if "feature_version" in z.files else None
                if names != FEATURES or fv != FEATURE_VERSION:
                    raise InputError(f"{path or DEFAULT_MODEL}: model features differ from this version's (fitted on "
                                     f"features version {fv}, this is {FEATURE_VERSION}; refit: saa train fit)")
                return cls(z["feature"], z["threshold"], z["left"], z["right"], z["value"], float(z["bias"]),
                           names, json.loads(str(z["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"{path or DEFAULT_MODEL}: not a candidate classifier model ({exc})") from None


def classifier_filter_threshold(cfg: ClassifierConfig) -> float | None:
    """The temporal filter's threshold the classifier declares with: the model's recorded
    one (``threshold_from_model``), else ``cfg.filter_threshold``; None: the detector's own."""
    if cfg.threshold_from_model:
        g = TreeModel.load(cfg.model).meta.get("filter_threshold")
        return None if g is None else float(g)
    return cfg.filter_threshold


def _depth(left: NDArray, right: NDArray) -> int:
    """Steps from the roots until every path has reached a leaf (a node pointing to itself)."""
    frontier = np.zeros(left.shape[0], np.intp)[:, None]
    rows = np.arange(left.shape[0])[:, None]
    for d in range(65):
        nxt = np.concatenate([left[rows, frontier], right[rows, frontier]], axis=1)
        if np.array_equal(nxt, np.concatenate([frontier, frontier], axis=1)):
            return d
        frontier = nxt
    raise ValueError("TreeModel: trees deeper than 64 (or a cycle)")


def select_declared(ok: NDArray[np.bool_], A: NDArray[np.float64], score: NDArray[np.float64], *,
                    relative_contrast: float, relative_score: float, max_targets: int) -> NDArray[np.intp]:
    """Indices of the declared candidates (``score`` best first): the passing ones (``ok``)
    with ``A >= f_c max A`` over the passing ones, ``score >= relative_score * best``, at most
    ``max_targets`` (the rule gate's selection, :meth:`DeclarationGate.step`)."""
    ok = np.asarray(ok, bool)
    if relative_contrast > 0 and ok.sum() >= 2:
        a = np.nan_to_num(A, nan=0.0)
        ok = ok & (a >= relative_contrast * a[ok].max())
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return idx
    return idx[score[idx] >= relative_score * score[idx[0]]][:max_targets]


class CandidateClassifier(DeclarationGate):
    """Declare the candidate peaks the classifier calls aircraft-like; remember the
    structures (rule structures it also rejects) as the rule gate does.

    Parameters
    ----------
    declare : DeclareConfig
        The rule gate's settings (its window, selection rules and structure memory).
    cfg : ClassifierConfig
        Settings.
    model : TreeModel, optional
        The model (default: ``cfg.model`` or the shipped one).
    """

    def __init__(self, declare: DeclareConfig | None = None, cfg: ClassifierConfig | None = None,
                 model: TreeModel | None = None) -> None:
        super().__init__(declare)
        self.ccfg = cfg or ClassifierConfig()
        self.model = model if model is not None else TreeModel.load(self.ccfg.model)
        c = self.ccfg
        self.p_min = float(self.model.meta.get("threshold", c.threshold)) if c.threshold_from_model else c.threshold
        self.combine = str(self.model.meta.get("combine", c.combine)) if c.threshold_from_model else c.combine
        self._hist: list[NDArray] = []        # stabilised frames, newest last, this reference
        #: with a list here, every classified frame appends ``(frame, xy, score, X, rule_ok,
        #: rule_declared, p)`` (``saa train extract``); the rule gate's verdict is then declared
        self.recorder: list[tuple] | None = None

    def reset(self) -> None:
        super().reset()
        self._hist.clear()

    def rebase(self, matrix_2x3: NDArray) -> None:
        super().rebase(matrix_2x3)
        self._hist.clear()                    # earlier frames are in the old reference

    def _push(self, image: NDArray) -> None:
        keep = max(LAGS)
        if len(self._hist) >= keep:
            buf = self._hist.pop(0)
            if buf.shape == image.shape and buf.dtype == image.dtype:
                np.copyto(buf, image)
                self._hist.append(buf)
                return
        self._hist.append(np.array(image, copy=True))

    def step(self, out: TBDOutput, image: NDArray, detector: object, declared: Detections, *,
             raw: NDArray | None = None, transform: Transform | None = None) -> Detections:
        """The declared detections of one frame (filter image coordinates): as
        :meth:`DeclarationGate.step`, with the classifier's ``p >= threshold`` as the test."""
        try:
            if getattr(out, "tile_statistic", None) is not None:   # tile-local filter: the rule gate
                return super().step(out, image, detector, declared, raw=raw, transform=transform)
            self._frame += 1
            if len(declared) == 0:
                return declared
            dcfg = detector.cfg  # type: ignore[attr-defined]
            xy, score = detector.candidates(out, max(self.ccfg.n_candidates, dcfg.max_targets))  # type: ignore[attr-defined]
            if len(score) == 0:
                return declared
            stack = patch_stack([image] + [self._hist[-lag] if lag <= len(self._hist) else None for lag in LAGS], xy)
            X = features(stack, score, float(out.statistic))
            p = self.model.predict(X)
            ok = p >= self.p_min
            sel = dict(relative_contrast=self.cfg.relative_contrast, relative_score=dcfg.relative_score,
                       max_targets=dcfg.max_targets)
            A = np.expm1(X[:, 0].astype(np.float64))
            if self.recorder is not None:       # record, and declare the rule gate's verdict
                r_ok, structure, A = self._measure_at(image, xy, raw, transform)
                idx = select_declared(r_ok, A, score, **sel)
                flag = np.zeros(len(score), bool)
                flag[idx] = True
                self.recorder.append((self._frame - 1, xy, score, float(out.statistic), stack, r_ok, flag))
                ok = r_ok
            else:
                c = self.cfg                    # bright but rejected: a structure (as the rule gate's)
                structure = ~ok & (A >= c.min_contrast_grey) & (X[:, 1] >= c.min_snr)
                if self.combine == "and":
                    r_ok, r_structure, _ = self._measure_at(image, xy, raw, transform)
                    ok &= r_ok
                    structure = r_structure & ~ok
                idx = select_declared(ok, A, score, **sel)
            self._remember(xy[structure], xy[ok])
            if len(idx) == 0:
                return Detections.empty(declared.statistic)
            return Detections(xy[idx], score[idx], declared.statistic, np.full(len(idx), out.branch, np.int64))
        finally:
            self._push(image)
