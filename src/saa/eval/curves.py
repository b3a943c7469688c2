"""Operating curves: sweep the detection threshold over the candidates a run saved.

``candidates.csv`` holds the top-K peaks of every frame whatever their score, so any
threshold ``h`` can be replayed afterwards: at ``h`` the detections of a frame are the
candidates with ``score >= h`` (or another column, e.g. the frame's ``statistic``).

Curves (one per filter):

- ROC: detection probability against false alarms per hour;
- declaration range against false alarms per hour (undeclared targets count as 0 m,
  so that a threshold that loses a target is penalised);
- the chapter's frame-level ROC (:func:`presence_roc`): the test statistic against
  target presence, :math:`P_d` against :math:`P_{fa}` over frames.

Counts are kept (:class:`SweepCounts`) so curves can be pooled over flights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..io.flight import Truth
from .match import DEFAULT_GATE_PX, nearest_truth_distance, target_gates, visible_mask
from .metrics import declaration_index


@dataclass(frozen=True)
class SweepCounts:
    """Counts at each threshold of a sweep, for one flight or pooled.

    Attributes
    ----------
    thresholds : (T,) float64
        Increasing thresholds.
    n_truth : int
        Visible target-frames (opportunities).
    hits : (T,) int64
        Target-frames detected at each threshold.
    false_alarms : (T,) int64
        Candidates at or above the threshold that match no visible target.
    n_frames : int
    hours : float
    decl_range_m : (G, T) float64
        Declaration range of each target (row) at each threshold; 0 when not declared.
    """

    thresholds: NDArray[np.float64]
    n_truth: int
    hits: NDArray[np.int64]
    false_alarms: NDArray[np.int64]
    n_frames: int
    hours: float
    decl_range_m: NDArray[np.float64]

    @property
    def pd(self) -> NDArray[np.float64]:
        return self.hits / self.n_truth if self.n_truth else np.full(len(self.thresholds), np.nan)

    @property
    def fa_per_hour(self) -> NDArray[np.float64]:
        return self.false_alarms / self.hours if self.hours else np.full(len(self.thresholds), np.nan)

    @property
    def fa_per_frame(self) -> NDArray[np.float64]:
        return self.false_alarms / self.n_frames if self.n_frames else np.full(len(self.thresholds), np.nan)

    @property
    def mean_decl_range_m(self) -> NDArray[np.float64]:
        if self.decl_range_m.shape[0] == 0:
            return np.full(len(self.thresholds), np.nan)
        return self.decl_range_m.mean(axis=0)

    @classmethod
    def pool(cls, items: list["SweepCounts"]) -> "SweepCounts":
        if not items:
            raise ValueError("pool: nothing to pool")
        th = items[0].thresholds
        if any(not np.array_equal(i.thresholds, th) for i in items):
            raise ValueError("pool: sweeps must share their thresholds")
        return cls(th, sum(i.n_truth for i in items), np.sum([i.hits for i in items], axis=0),
                   np.sum([i.false_alarms for i in items], axis=0), sum(i.n_frames for i in items),
                   sum(i.hours for i in items), np.vstack([i.decl_range_m for i in items]))

def thresholds_from_scores(scores: NDArray[np.float64], n: int = 60) -> NDArray[np.float64]:
    """A threshold grid over the observed scores: quantiles plus one above the maximum
    (so that the curve reaches zero false alarms)."""
    s = np.asarray(scores, dtype=float)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return np.array([0.0, 1.0])
    q = np.unique(np.quantile(s, np.linspace(0.0, 1.0, n)))
    top = s.max() + max(1e-9, 1e-6 * abs(s.max()))
    return np.append(q, top)


def sweep(
    frame: NDArray[np.int64],
    xy: NDArray[np.float64],
    score: NDArray[np.float64],
    truth: Truth,
    thresholds: NDArray[np.float64],
    *,
    n_frames: int,
    fps: float,
    gate_px: float = DEFAULT_GATE_PX,
    hold_fraction: float = 0.9,
    size_aware: bool = True,
) -> SweepCounts:
    """Counts of one flight's candidates at every threshold.

    Parameters
    ----------
    frame, xy, score : arrays of the candidates (one row each).
    truth : Truth
    thresholds : (T,) float64, increasing
    n_frames, fps : the flight's length and frame rate.
    gate_px : match gate.
    hold_fraction : the declaration rule of :class:`saa.eval.metrics.DeclarationConfig`.
    size_aware : widen each target's gate to its silhouette where truth has ``size_px``
        (:func:`saa.eval.match.target_gates`, as :func:`saa.eval.match.match_flight`).

    Notes
    -----
    A target-frame is detected at ``h`` when some candidate inside the gate has
    ``score >= h``; a candidate is a false alarm at ``h`` when ``score >= h`` and no
    visible target is inside its gate. The one-to-one step of the match rule is relaxed
    (exact when targets are more than two gates apart) so every threshold costs one
    comparison instead of one assignment.
    """
    th = np.asarray(thresholds, dtype=float)
    score = np.asarray(score, dtype=float).reshape(-1)
    size = truth.extra.get("size_px") if size_aware else None
    if size is None:
        dist, row = nearest_truth_distance(frame, xy, truth)
        near = dist <= gate_px
    else:
        excess, row = nearest_truth_distance(frame, xy, truth, gates=target_gates(gate_px, size))
        near = excess <= 0.0
    vis = visible_mask(truth)
    best = np.full(len(truth), -np.inf)
    if near.any():
        np.maximum.at(best, row[near], score[near])
    fa_scores = np.sort(score[~near])
    false_alarms = len(fa_scores) - np.searchsorted(fa_scores, th, "left")
    vis_best = np.sort(best[vis])
    hits = len(vis_best) - np.searchsorted(vis_best, th, "left")
    decl = []
    for tid in np.unique(truth.target_id[vis]):
        rows = np.flatnonzero(vis & (truth.target_id == tid))
        rows = rows[np.argsort(truth.frame[rows], kind="stable")]
        b = best[rows]
        rr = []
        for h in th:
            k = declaration_index(b >= h, hold_fraction=hold_fraction)
            rr.append(float(truth.range_m[rows[k]]) if k >= 0 else 0.0)
        decl.append(rr)
    return SweepCounts(th, int(vis.sum()), hits.astype(np.int64), false_alarms.astype(np.int64),
                       int(n_frames), n_frames / fps / 3600.0,
                       np.asarray(decl, dtype=float).reshape(-1, len(th)))


def presence_roc(
    statistic: NDArray[np.float64], present: NDArray[np.bool_], thresholds: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The chapter's frame-level ROC: declare "target present" when ``statistic >= h``.

    Parameters
    ----------
    statistic : (F,) float64
        The frame's test statistic (gamma_k).
    present : (F,) bool
        Whether a target is visible in the frame.
    thresholds : (T,) float64

    Returns
    -------
    (pd, pfa) : (T,) float64 each
        :math:`P_d(h) = P(\\gamma \\ge h \\mid \\text{present})`,
        :math:`P_{fa}(h) = P(\\gamma \\ge h \\mid \\text{absent})` (the chapter's false-alarm
        event: the statistic crosses the threshold without a target).
        A statistic independent of presence gives :math:`P_d = P_{fa}`: the diagonal.
    """
    s = np.asarray(statistic, dtype=float).reshape(-1)
    p = np.asarray(present, dtype=bool).reshape(-1)
    th = np.asarray(thresholds, dtype=float)
    sp, sa = np.sort(s[p]), np.sort(s[~p])
    pd = (len(sp) - np.searchsorted(sp, th, "left")) / max(len(sp), 1)
    pfa = (len(sa) - np.searchsorted(sa, th, "left")) / max(len(sa), 1)
    if not len(sp):
        pd = np.full(len(th), np.nan)
    if not len(sa):
        pfa = np.full(len(th), np.nan)
    return pd, pfa


def frame_statistic(frame: NDArray[np.int64], statistic: NDArray[np.float64], n_frames: int) -> NDArray[np.float64]:
    """Per-frame statistic from candidate rows (max over a frame's rows; -inf for a frame
    with no candidate)."""
    out = np.full(int(n_frames), -np.inf)
    f = np.asarray(frame, dtype=np.int64).reshape(-1)
    s = np.asarray(statistic, dtype=float).reshape(-1)
    ok = (f >= 0) & (f < n_frames) & np.isfinite(s)
    np.maximum.at(out, f[ok], s[ok])
    return out
