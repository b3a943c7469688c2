"""Candidate classifier: a learned p(aircraft-like) for each candidate peak of a declared frame.

The temporal filter says *where* the evidence is; the classifier says whether the image
there looks like an airborne object. :class:`CandidateClassifier` takes the place of the
rule gate (:class:`saa.detect.declare.DeclarationGate`, whose memory of rejected
structures it keeps): on a frame the detector declares, each of the first ``n_candidates``
peaks gets a feature vector (:func:`candidate_features`) and a probability ``p`` from a
boosted-tree model (:class:`TreeModel`); the peaks with ``p >= threshold`` are declared
under the gate's selection rules (:func:`select_declared`). A target is declared when the
filter's statistic crosses its threshold *and* the classifier agrees.

**Features** (per candidate at ``(x, y)``, all in the stabilised frame):

* the rule gate's figures in its 41 px window (``A``, ``sigma``, ``E``, extent, ``n``,
  ``G``, ``L``; :meth:`DeclarationGate.figures`) as ``log(1 + A)``, ``A / sigma``,
  ``E / A``, extent, ``log(1 + n)``, ``G / A``, ``L / A`` and the rule's verdict;
* the filter's evidence: ``log`` score, score over the frame's best, rank, ``log(1 + gamma)``;
* a 32 x 32 patch ``r = I - median(I)``, polarity ``s`` of its 5 x 5 centre and contrast
  ``c = s r``: the mean of ``c / A`` on rings of radius 0-1.5-3-5-8-12-16 px, the fractions
  of the patch with ``c >= A / 2`` and ``c <= -A / 2`` (a structure of either sign), the
  second-moment elongation of ``{c >= A / 2}``, ``s``, and the patch's mean and MAD / 255;
* motion over the last frames (the same reference, so a static structure stays in place):
  for lags 1 and 3, the centre contrast there over ``A``, the largest ``|c - c_lag|`` of the
  9 x 9 centre over ``A``, and the displacement and correlation of the best match of the
  9 x 9 centre within +-6 px (``cv2.matchTemplate``, normalised cross-correlation).
  Missing history (the first frames, after a re-basing) gives the value -1.

The model is trained by ``saa train`` (:mod:`saa.eval.candidates`, :mod:`saa.eval.learn`)
and shipped as ``saa/data/candidate_classifier.npz`` (``docs/classifier.md``: data,
splits, metrics). Inference is NumPy only: ``depth`` vectorised steps down all trees.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import ConfigError, InputError
from ..core.types import Detections, Transform
from ..core.validate import check_range
from ..tbd.base import TBDOutput
from .declare import DeclarationGate, DeclareConfig

__all__ = ["CandidateClassifier", "ClassifierConfig", "FEATURES", "TreeModel", "candidate_features",
           "select_declared", "DEFAULT_MODEL"]

#: The shipped model (package data).
DEFAULT_MODEL = "candidate_classifier.npz"

RINGS = (0.0, 1.5, 3.0, 5.0, 8.0, 12.0, 16.5)
LAGS = (1, 3)
PATCH = 32
FEATURES = (
    ("logA", "snr", "ring_excess", "extent", "log_area", "steepness", "line", "rule_ok",
     "log_score", "score_rel", "rank", "log_stat")
    + tuple(f"ring{i}" for i in range(len(RINGS) - 1))
    + ("frac_pos", "frac_neg", "elongation", "polarity", "sky_level", "sky_mad")
    + tuple(f"{k}_lag{l}" for l in LAGS for k in ("centre", "diff", "shift", "ncc"))
)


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
    """

    enabled: bool = False
    model: str = ""
    threshold: float = 0.5
    n_candidates: int = 5

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"enabled: must be true or false, got {self.enabled!r}")
        if not isinstance(self.model, str):
            raise ConfigError(f"model: must be a path string, got {self.model!r}")
        check_range("threshold", self.threshold, 0, 1)
        check_range("n_candidates", self.n_candidates, 1, 100, integer=True)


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
        self._feat, self._thr, self._val = self.feature.ravel(), self.threshold.ravel(), self.value.ravel()
        self._left, self._right = (self.left + base).ravel(), (self.right + base).ravel()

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
        for _ in range(self.depth):
            go_left = xf[xoff + self._feat.take(node)].astype(np.float64) <= self._thr.take(node)
            node = np.where(go_left, self._left.take(node), self._right.take(node))
        return self.bias + self._val.take(node).sum(axis=1)

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """``p`` of each row of ``X``."""
        return 1.0 / (1.0 + np.exp(-self.margin(X)))

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, feature=self.feature.astype(np.int16), threshold=self.threshold,
                            left=self.left.astype(np.int16), right=self.right.astype(np.int16),
                            value=self.value, bias=np.float64(self.bias), names=np.array(self.names),
                            meta=np.array(json.dumps(self.meta)))

    @classmethod
    def load(cls, path: str | Path = "") -> "TreeModel":
        """A saved model; ``""``: the shipped one."""
        src = resources.files("saa") / "data" / DEFAULT_MODEL if not path else Path(path)
        try:
            with src.open("rb") as fh, np.load(fh, allow_pickle=False) as z:
                names = tuple(str(n) for n in z["names"])
                if names != FEATURES:
                    raise InputError(f"{path or DEFAULT_MODEL}: model features differ from this version's")
                return cls(z["feature"], z["threshold"], z["left"], z["right"], z["value"], float(z["bias"]),
                           names, json.loads(str(z["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"{path or DEFAULT_MODEL}: not a candidate classifier model ({exc})") from None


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


def _ring_masks() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(W, yy, xx)``: ring-membership weights ``(R, P*P)`` (each row sums to 1) and the
    pixel offsets of a ``PATCH`` x ``PATCH`` patch from its centre pixel."""
    yy, xx = np.mgrid[0:PATCH, 0:PATCH].astype(np.float64) - PATCH // 2
    r = np.hypot(xx, yy).ravel()
    W = np.stack([(r >= a) & (r < b) for a, b in zip(RINGS[:-1], RINGS[1:])]).astype(np.float64)
    return W / W.sum(axis=1, keepdims=True), yy.ravel(), xx.ravel()


_RING_W, _YY, _XX = _ring_masks()


def _patches(image: NDArray, xy: NDArray[np.float64], half: int) -> NDArray[np.float32]:
    """``(N, 2 half, 2 half)`` float32 patches centred on the rounded ``xy`` (edge-replicated)."""
    img = np.asarray(image)
    pad = cv2.copyMakeBorder(img, half, half, half, half, cv2.BORDER_REPLICATE)
    c = np.rint(xy).astype(np.intp)
    c[:, 0] = np.clip(c[:, 0], 0, img.shape[1] - 1)
    c[:, 1] = np.clip(c[:, 1], 0, img.shape[0] - 1)
    out = np.empty((len(c), 2 * half, 2 * half), np.float32)
    for i, (x, y) in enumerate(c):          # pad coords: x + half is the centre pixel
        out[i] = pad[y:y + 2 * half, x:x + 2 * half]
    return out


def candidate_features(image: NDArray, xy: ArrayLike, score: ArrayLike, statistic: float,
                       figures: dict[str, NDArray[np.float64]], rule_ok: ArrayLike,
                       history: dict[int, NDArray] | None = None) -> NDArray[np.float32]:
    """The ``(N, len(FEATURES))`` feature matrix of the candidates at ``xy`` (module docstring).

    ``figures`` and ``rule_ok`` are :meth:`DeclarationGate.figures` of the same peaks (with
    ``all_lines``); ``history`` maps a lag in frames to the stabilised frame that long ago
    in the same reference (missing lags give -1)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    N = len(xy)
    score = np.asarray(score, np.float64).reshape(N)
    F = np.full((N, len(FEATURES)), -1.0, np.float64)
    if N == 0:
        return F.astype(np.float32)
    A = np.nan_to_num(figures["A"], nan=0.0)
    Ap = np.maximum(A, 1.0)
    sig = np.nan_to_num(figures["sigma"], nan=np.inf)
    F[:, 0] = np.log1p(np.maximum(A, 0.0))
    F[:, 1] = np.minimum(Ap / np.maximum(sig, 0.25), 200.0)
    F[:, 2] = np.minimum(np.nan_to_num(figures["E"], nan=1e3) / Ap, 20.0)
    F[:, 3] = figures["ext"]
    F[:, 4] = np.log1p(np.nan_to_num(figures["n"], nan=0.0))
    F[:, 5] = np.minimum(np.nan_to_num(figures["G"], nan=0.0) / Ap, 10.0)
    F[:, 6] = np.minimum(np.nan_to_num(figures["L"], nan=0.0) / Ap, 10.0)
    F[:, 7] = np.asarray(rule_ok, np.float64)
    best = max(float(score.max()), 1e-300)
    F[:, 8] = np.log(np.maximum(score, 1e-300))
    F[:, 9] = score / best
    F[:, 10] = np.arange(N)
    F[:, 11] = np.log1p(max(float(statistic), 0.0))

    half = PATCH // 2
    P = _patches(image, xy, half).reshape(N, -1).astype(np.float64)
    med = np.median(P, axis=1, keepdims=True)
    R = P - med
    centre = (np.abs(_YY) <= 2) & (np.abs(_XX) <= 2)
    s = np.where(R[:, centre].mean(axis=1) >= 0.0, 1.0, -1.0)
    C = R * s[:, None]
    Ac = np.maximum(C[:, centre].max(axis=1), 1.0)
    j = 12
    F[:, j:j + len(RINGS) - 1] = (C @ _RING_W.T) / Ac[:, None]
    j += len(RINGS) - 1
    pos = C >= 0.5 * Ac[:, None]
    F[:, j] = pos.mean(axis=1)
    F[:, j + 1] = (C <= -0.5 * Ac[:, None]).mean(axis=1)
    w = pos.astype(np.float64)
    m = np.maximum(w.sum(axis=1), 1.0)
    mx, my = (w @ _XX) / m, (w @ _YY) / m
    sxx = (w @ (_XX ** 2)) / m - mx ** 2
    syy = (w @ (_YY ** 2)) / m - my ** 2
    sxy = (w @ (_XX * _YY)) / m - mx * my
    tr, det = sxx + syy, sxx * syy - sxy ** 2
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    F[:, j + 2] = np.sqrt((tr / 2 + disc + 0.25) / (np.maximum(tr / 2 - disc, 0.0) + 0.25))
    F[:, j + 3] = s
    F[:, j + 4] = med[:, 0] / 255.0
    F[:, j + 5] = np.median(np.abs(R), axis=1) / 255.0
    j += 6
    for lag in LAGS:
        old = None if history is None else history.get(lag)
        if old is not None:
            F[:, j:j + 4] = _motion(C, s, Ac, _patches(old, xy, half))
        j += 4
    return F.astype(np.float32)


def _motion(C: NDArray[np.float64], s: NDArray[np.float64], Ac: NDArray[np.float64],
            old: NDArray[np.float32]) -> NDArray[np.float64]:
    """Per candidate: centre contrast in ``old`` over ``A``, the largest ``|c - c_old|`` of
    the 9 x 9 centre over ``A``, and the shift and NCC of the centre's best match in ``old``."""
    N = len(C)
    half = PATCH // 2
    out = np.empty((N, 4))
    Ro = old.reshape(N, -1).astype(np.float64)
    Co = (Ro - np.median(Ro, axis=1, keepdims=True)) * s[:, None]
    c5 = (np.abs(_YY) <= 2) & (np.abs(_XX) <= 2)
    c9 = (np.abs(_YY) <= 4) & (np.abs(_XX) <= 4)
    out[:, 0] = Co[:, c5].max(axis=1) / Ac
    out[:, 1] = np.abs(C[:, c9] - Co[:, c9]).max(axis=1) / Ac
    Cp = C.reshape(N, PATCH, PATCH).astype(np.float32)
    Op = Co.reshape(N, PATCH, PATCH).astype(np.float32)
    for i in range(N):
        tpl = Cp[i, half - 4:half + 5, half - 4:half + 5]
        area = Op[i, half - 10:half + 11, half - 10:half + 11]
        if float(tpl.std()) < 1e-6 or float(area.std()) < 1e-6:
            out[i, 2:] = (0.0, 0.0)
            continue
        res = cv2.matchTemplate(area, tpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(res)
        out[i, 2] = float(np.hypot(bx - 6, by - 6))
        out[i, 3] = float(best)
    return out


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

    def _history(self) -> dict[int, NDArray]:
        return {lag: self._hist[-lag] for lag in LAGS if lag <= len(self._hist)}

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
            rule_ok, structure, fig = self.figures(image, xy, all_lines=True)
            X = candidate_features(image, xy, score, float(out.statistic), fig, rule_ok, self._history())
            p = self.model.predict(X)
            ok = p >= self.ccfg.threshold
            sel = dict(relative_contrast=self.cfg.relative_contrast, relative_score=dcfg.relative_score,
                       max_targets=dcfg.max_targets)
            if self.recorder is not None:       # record, and declare the rule gate's verdict
                r_ok, structure, A = self._measure_at(image, xy, raw, transform)
                idx = select_declared(r_ok, A, score, **sel)
                flag = np.zeros(len(score), bool)
                flag[idx] = True
                self.recorder.append((self._frame - 1, xy, score, X, r_ok, flag, p))
                ok = r_ok
            else:
                structure = structure & ~ok
                idx = select_declared(ok, fig["A"], score, **sel)
            self._remember(xy[structure], xy[ok])
            if len(idx) == 0:
                return Detections.empty(declared.statistic)
            return Detections(xy[idx], score[idx], declared.statistic, np.full(len(idx), out.branch, np.int64))
        finally:
            self._push(image)
