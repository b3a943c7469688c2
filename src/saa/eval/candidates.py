"""Training data for the candidate classifier: every classified candidate of a clip, labelled.

:func:`extract_clip` runs a Halmstad clip through the compressed-video profile with the
rule gate's declarations (so the filter sees what it sees in use) and records, on every
declared frame, the first ``n_candidates`` peaks: their features
(:func:`saa.detect.candfeatures.features`) and patch stacks, the rule gate's verdict and which of them
it declared. A candidate is *positive* when it matches a labelled object of its frame under
the dataset's match rule (:func:`saa.eval.dataset.match_boxes`: inside the box enlarged by
8 px, or within 15 px of its centre); every other candidate is a *hard negative*: the peaks
the filter actually offers on scene structures, clouds and codec residue, from frames with
and without targets. The cache is one ``.npz`` per clip (:func:`save_clip`), resumable.

**Splits, by clip** (:func:`split_of`): ``h = int(sha256(name)[:8], 16) mod 10``;
``h < 3``: *held-out* (no decision looks at it: only the final tables), ``h = 3``:
*validation* (the decision threshold), otherwise *training*. Frames of one clip never
fall on two sides.

:func:`score_frames` declares, frame by frame, what the rule gate or the classifier at a
threshold would declare among the recorded candidates (:func:`saa.detect.classifier.select_declared`),
and counts Pd and false detections as :func:`saa.eval.dataset.score_clip` does (after the
1 s warm-up). It replays the recorded candidates: the filter's feedback (structures
removed from its input) and the 2-of-3 persistence rule are not replayed; ``saa dataset
--set classifier.enabled=true`` measures the whole pipeline.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np
from numpy.typing import NDArray

from ..detect.candfeatures import FEATURES, LAGS, PATCH, VERSION, features
from ..detect.classifier import CandidateClassifier, ClassifierConfig, TreeModel, select_declared
from .dataset import _boxes, _clip_frames, _clip_truth, _resized_size, match_boxes

if TYPE_CHECKING:  # pragma: no cover
    from ..io.halmstad import Clip
    from ..pipeline.config import PipelineConfig

SPLITS = ("train", "val", "test")


def split_of(name: str) -> str:
    """``"test"`` (held out), ``"val"`` or ``"train"`` for clip ``name`` (module docstring).

    >>> split_of("V_DRONE_041") in SPLITS
    True
    """
    h = int(hashlib.sha256(name.encode("utf-8")).hexdigest()[:8], 16) % 10
    return "test" if h < 3 else "val" if h == 3 else "train"


@dataclass
class ClipCandidates:
    """The recorded candidates of one clip and its truth (raw-frame pixels)."""

    name: str
    sensor: str
    cls: str
    fps: float
    n_frames: int
    frame: NDArray[np.int64]        # (N,) frame of each candidate
    xy: NDArray[np.float64]         # (N, 2) raw-frame position
    score: NDArray[np.float64]      # (N,) filter score (best first within a frame)
    X: NDArray[np.float32]          # (N, F) features
    rule_ok: NDArray[np.bool_]      # (N,) passes the rule gate
    rule_declared: NDArray[np.bool_]  # (N,) declared by the rule gate
    label: NDArray[np.bool_]        # (N,) matches a labelled object
    truth_frame: NDArray[np.int64]  # (M,) labelled objects
    truth_box: NDArray[np.float64]  # (M, 4) cx, cy, w, h
    stack: NDArray[np.uint8]        # (N, 1 + lags, P, P) patch stacks
    statistic: NDArray[np.float64]  # (N,) the filter's statistic on the candidate's frame

    @property
    def split(self) -> str:
        return split_of(self.name)


def extract_clip(clip: "Clip", cfg: "PipelineConfig", *, max_frames: int | None = None, scale: float = 1.0,
                 n_candidates: int = 5) -> ClipCandidates:
    """Run ``clip`` (resized by ``scale``) through ``cfg`` with a recording classifier stage."""
    from ..io.source import open_source
    from ..pipeline.pipeline import Pipeline

    cfg = cfg.replace(track_enabled=False, avoid_enabled=False, candidates_k=0)
    src = open_source(clip.video)
    w, h = _resized_size(*src.frame_size(), scale)
    pipe = Pipeline(cfg, cfg.camera_for(None, w, h))
    stage = CandidateClassifier(cfg.declare, ClassifierConfig(enabled=True, n_candidates=n_candidates),
                                model=TreeModel.constant())
    stage.recorder = []
    pipe.gate = stage
    truth = _clip_truth(clip, scale, src.frame_size())
    boxes = _boxes(truth)
    rows: list[tuple] = []
    n = 0
    for frame in _clip_frames(src, scale):
        if max_frames is not None and n >= max_frames:
            break
        k = len(stage.recorder)
        r = pipe.step(frame)
        n += 1
        for f, xy, score, stat, stack, ok, dec in stage.recorder[k:]:
            raw = r.transform.to_raw(xy)
            lab = match_boxes(raw, boxes[truth.frame == r.index]).any(axis=0)
            rows.append((np.full(len(score), r.index), raw, score, features(stack, score, stat), ok, dec, lab,
                         stack, np.full(len(score), stat)))
        del stage.recorder[k:]
    keep = truth.frame < n
    cat = (lambda i, shape, dt: np.concatenate([r[i] for r in rows]).astype(dt) if rows
           else np.zeros(shape, dt))
    return ClipCandidates(clip.sequence, clip.sensor, clip.cls, clip.fps, n,
                          cat(0, (0,), np.int64), cat(1, (0, 2), np.float64), cat(2, (0,), np.float64),
                          cat(3, (0, len(FEATURES)), np.float32), cat(4, (0,), bool), cat(5, (0,), bool),
                          cat(6, (0,), bool), truth.frame[keep].astype(np.int64), boxes[keep],
                          cat(7, (0, 1 + len(LAGS), PATCH, PATCH), np.uint8), cat(8, (0,), np.float64))


def save_clip(c: ClipCandidates, path: str | Path) -> None:
    """Write ``c`` to ``path`` (``.npz``; written whole, then renamed)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez_compressed(tmp, name=c.name, sensor=c.sensor, cls=c.cls, fps=c.fps, n_frames=c.n_frames,
                        frame=c.frame, xy=c.xy, score=c.score, X=c.X, rule_ok=c.rule_ok,
                        rule_declared=c.rule_declared, label=c.label, truth_frame=c.truth_frame,
                        truth_box=c.truth_box, stack=c.stack, statistic=c.statistic, features=np.array(FEATURES),
                        version=VERSION)
    tmp.replace(p)


def load_clip(path: str | Path) -> ClipCandidates:
    """A clip written by :func:`save_clip`; its features are computed again from the
    stored patch stacks when they were extracted with other features."""
    with np.load(path, allow_pickle=False) as z:
        c = ClipCandidates(str(z["name"]), str(z["sensor"]), str(z["cls"]), float(z["fps"]), int(z["n_frames"]),
                           z["frame"], z["xy"], z["score"], z["X"], z["rule_ok"], z["rule_declared"],
                           z["label"], z["truth_frame"], z["truth_box"], z["stack"], z["statistic"])
        same = tuple(str(s) for s in z["features"]) == FEATURES and int(z["version"]) == VERSION
    return c if same else recompute(c)


def recompute(c: ClipCandidates) -> ClipCandidates:
    """``c`` with its features computed from its patch stacks, frame by frame (as in use)."""
    X = np.zeros((len(c.frame), len(FEATURES)), np.float32)
    starts = np.flatnonzero(np.r_[True, np.diff(c.frame) != 0]) if len(c.frame) else np.zeros(0, int)
    for a, b in zip(starts, np.r_[starts[1:], len(c.frame)]):
        X[a:b] = features(c.stack[a:b], c.score[a:b], float(c.statistic[a]))
    c.X = X
    return c


def load_cache(folder: str | Path) -> list[ClipCandidates]:
    """Every clip of a cache folder, by name."""
    return [load_clip(p) for p in sorted(Path(folder).glob("*.npz")) if not p.name.endswith(".tmp.npz")]


@dataclass(frozen=True)
class FrameScore:
    """Counts over clips: labelled (frame, object) pairs, those detected, false detections."""

    objects: int
    detected: int
    false: int
    frames: int
    fps: float

    @property
    def pd(self) -> float:
        return self.detected / self.objects if self.objects else float("nan")

    @property
    def fd_per_10min(self) -> float:
        return 600.0 * self.false * self.fps / self.frames if self.frames else float("nan")

    @property
    def fd_per_hour(self) -> float:
        return 6.0 * self.fd_per_10min

    @property
    def fd_per_frame(self) -> float:
        return self.false / self.frames if self.frames else float("nan")


def declared_mask(c: ClipCandidates, p: NDArray[np.float64] | None, threshold: float, *, combine: str = "replace",
                  relative_contrast: float = 0.25, relative_score: float = 0.5, max_targets: int = 3,
                  filter_threshold: float | None = None) -> NDArray[np.bool_]:
    """Per candidate: declared by the rule gate (``p`` None) or by ``p >= threshold``
    (``combine="and"``: and the rule gate's tests); with ``filter_threshold``, only on the
    frames whose filter statistic exceeds it (the candidates a detector with that threshold
    offers, when the clip was extracted at a threshold no higher)."""
    live = np.ones(len(c.frame), bool) if filter_threshold is None else c.statistic > filter_threshold
    if p is None:
        return c.rule_declared & live
    if len(c.frame) == 0:
        return np.zeros(0, bool)
    A = np.nan_to_num(np.expm1(c.X[:, FEATURES.index("logA")].astype(np.float64)), nan=0.0)
    ok = live & (p >= threshold)
    if combine == "and":
        ok &= c.rule_ok
    return _select_by_frame(c.frame, ok, A, c.score, relative_contrast, relative_score, max_targets)


def _select_by_frame(frame: NDArray[np.int64], ok: NDArray[np.bool_], A: NDArray[np.float64],
                     score: NDArray[np.float64], relative_contrast: float, relative_score: float,
                     max_targets: int) -> NDArray[np.bool_]:
    """:func:`saa.detect.classifier.select_declared` on every frame's candidates (consecutive,
    best first) at once, as grouped reductions: per frame, the passing candidates with
    ``A >= f_c max A`` over them (when two or more pass), then ``score >= relative_score`` times
    the first one's, at most ``max_targets`` of those, in order."""
    n = len(frame)
    starts = np.flatnonzero(np.r_[True, np.diff(frame) != 0])
    group = np.cumsum(np.r_[False, np.diff(frame) != 0])
    if relative_contrast > 0:
        count = np.add.reduceat(ok.astype(np.int64), starts)[group]
        amax = np.maximum.reduceat(np.where(ok, A, -np.inf), starts)[group]
        ok = ok & ((count < 2) | (A >= relative_contrast * amax))
    pos = np.arange(n)
    first = np.minimum.reduceat(np.where(ok, pos, n), starts)[group]
    best = score[np.minimum(first, n - 1)]
    sel = ok & (score >= relative_score * best)
    rank = np.cumsum(sel)
    before = (rank - sel)[starts][group]                     # selected in the frames before
    return sel & (rank - before <= max_targets)


def score_frames(clips: Iterable[ClipCandidates], declared: Iterable[NDArray[np.bool_]], *,
                 warmup_s: float = 1.0, margin_px: float = 8.0, gate_px: float = 15.0) -> FrameScore:
    """Pd and false detections of the ``declared`` candidates of each clip (module docstring)."""
    obj = det = false = frames = 0
    fps = 30.0
    for c, d in zip(clips, declared):
        warm = int(round(warmup_s * c.fps))
        fps = c.fps
        frames += max(c.n_frames - warm, 0)
        live = d & (c.frame >= warm)
        false += int((live & ~c.label).sum())
        obj += int((c.truth_frame >= warm).sum())
        cand, obj_idx = _truth_pairs(c, margin_px, gate_px)
        det += len(np.unique(obj_idx[live[cand]]))       # a live candidate shares its object's frame
    return FrameScore(obj, det, false, frames, fps)


def _truth_pairs(c: ClipCandidates, margin_px: float, gate_px: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every (candidate, labelled object) pair of the same frame that matches (the dataset's
    rule), computed once per clip and match rule (kept on the clip): the replay then counts a
    labelled object as detected when any of its candidates is declared."""
    key = (float(margin_px), float(gate_px), len(c.frame), len(c.truth_frame))
    got = c.__dict__.get("_pairs")
    if got is not None and got[0] == key:
        return got[1], got[2]
    cand: list[NDArray[np.intp]] = [np.zeros(0, np.intp)]
    obj: list[NDArray[np.intp]] = [np.zeros(0, np.intp)]
    for t, (f, box) in enumerate(zip(c.truth_frame, c.truth_box)):
        idx = np.flatnonzero(c.frame == f)
        if len(idx):
            m = match_boxes(c.xy[idx], box[None], margin_px=margin_px, gate_px=gate_px)[0]
            cand.append(idx[m])
            obj.append(np.full(int(m.sum()), t, np.intp))
    pairs = (np.concatenate(cand), np.concatenate(obj))
    c.__dict__["_pairs"] = (key, *pairs)
    return pairs
