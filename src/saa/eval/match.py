"""The match rule between reported points (detections, candidates, tracks) and truth.

The rule (used by every metric in :mod:`saa.eval`):

1. Only *visible* truth rows take part: finite ``x, y`` and, when truth has a
   ``visible`` column, ``visible > 0.5``.
2. A point and a truth target *may match* when their Euclidean pixel distance is at
   most the target's gate ``g = max(gate_px, size_px / 2 + SILHOUETTE_MARGIN_PX)``
   (``gate_px`` default 5 px, margin 2 px): a report anywhere on a resolved
   silhouette (truth column ``size_px``, the wingspan in pixels, as the simulator
   writes it) is on the target. Point and small targets (``size_px <= 2 (gate_px -
   margin)``, 6 px by default) and truth without the column keep ``g = gate_px``.
3. In each frame the matching is one-to-one: the assignment that maximises the number
   of matched pairs and, among those, minimises the summed distance (Hungarian
   algorithm on the gated distance matrix). One detection matches at most one target
   and one target at most one detection.
4. A point farther than its gate from every visible truth target is a *false alarm*.
   A second point inside the gate of an already-matched target is neither a hit nor a
   false alarm: it is counted as a *duplicate* (as the AOT challenge does not count a
   report overlapping an object as a false positive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from ..io.flight import Truth
from ..core.validate import check_range

DEFAULT_GATE_PX = 5.0
SILHOUETTE_MARGIN_PX = 2.0


def target_gates(gate_px: float, size_px: ArrayLike | None) -> NDArray[np.float64]:
    """Per-target gates ``max(gate_px, size_px / 2 + SILHOUETTE_MARGIN_PX)`` (rule 2).

    NaN or missing sizes give ``gate_px``.

    Examples
    --------
    >>> target_gates(5.0, [1.5, 6.0, 43.0, np.nan]).tolist()
    [5.0, 5.0, 23.5, 5.0]
    """
    s = np.asarray(size_px if size_px is not None else [], dtype=float).reshape(-1)
    half = np.nan_to_num(s / 2 + SILHOUETTE_MARGIN_PX, nan=0.0)
    return np.maximum(gate_px, half)


def visible_mask(truth: Truth) -> NDArray[np.bool_]:
    """Rows of ``truth`` that are visible (rule 1 of the module docstring)."""
    m = np.isfinite(truth.x) & np.isfinite(truth.y)
    if "visible" in truth.extra:
        m &= np.nan_to_num(truth.extra["visible"], nan=0.0) > 0.5
    return m


def match_frame(
    points_xy: NDArray[np.float64], truth_xy: NDArray[np.float64], *, gate_px: float = DEFAULT_GATE_PX,
    truth_size_px: ArrayLike | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Match the points of one frame to the visible truth targets of that frame.

    Parameters
    ----------
    points_xy : (N, 2) float64
        Reported positions (pixels).
    truth_xy : (M, 2) float64
        Visible truth positions (pixels).
    gate_px : float
        Match gate (pixels, > 0).
    truth_size_px : (M,) float, optional
        Apparent size of each target (pixels; NaN unknown): widens its gate to
        the silhouette (:func:`target_gates`). None: ``gate_px`` for all.

    Returns
    -------
    assigned : (N,) int64
        Index of the truth target each point is matched to, or -1.
    false_alarm : (N,) bool
        True where the point is farther than its gate from every truth target.

    Examples
    --------
    >>> a, fa = match_frame(np.array([[0., 0.], [3., 0.], [20., 0.]]), np.array([[1., 0.]]))
    >>> a.tolist(), fa.tolist()
    ([0, -1, -1], [False, False, True])
    >>> a, fa = match_frame(np.array([[0., 0.], [3., 0.], [20., 0.]]), np.array([[1., 0.]]),
    ...                     truth_size_px=[43.0])           # 20 px out on a 43 px wing
    >>> a.tolist(), fa.tolist()
    ([0, -1, -1], [False, False, False])
    """
    check_range("gate_px", gate_px, 0, None, lo_open=True)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    t = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    assigned = np.full(len(p), -1, np.int64)
    if len(p) == 0 or len(t) == 0:
        return assigned, np.ones(len(p), bool)
    d = np.hypot(p[:, None, 0] - t[None, :, 0], p[:, None, 1] - t[None, :, 1])
    if truth_size_px is None:
        gates = np.full(len(t), float(gate_px))
    else:
        gates = target_gates(gate_px, truth_size_px)
        if len(gates) != len(t):
            raise ValueError(f"truth_size_px: {len(gates)} sizes for {len(t)} targets")
    inside = d <= gates[None, :]
    false_alarm = ~inside.any(axis=1)
    if inside.any():
        # Maximise the number of pairs first (big constant per feasible pair), then distance.
        big = 1e6 * (1.0 + float(gates.max()))
        cost = np.where(inside, d - big, 0.0)
        r, c = linear_sum_assignment(cost)
        ok = inside[r, c]
        assigned[r[ok]] = c[ok]
    return assigned, false_alarm


@dataclass(frozen=True)
class FlightMatch:
    """Matching of one flight's points against its truth.

    Attributes
    ----------
    point_truth_row : (N,) int64
        For each point, the matched truth row (index into ``truth``), or -1.
    point_false_alarm : (N,) bool
        False alarm flags (rule 4).
    truth_point : (R,) int64
        For each truth row, the matched point (index), or -1 (also for invisible rows).
    truth_visible : (R,) bool
        Visible truth rows.
    """

    point_truth_row: NDArray[np.int64]
    point_false_alarm: NDArray[np.bool_]
    truth_point: NDArray[np.int64]
    truth_visible: NDArray[np.bool_]

    @property
    def n_duplicates(self) -> int:
        return int(np.sum((self.point_truth_row < 0) & ~self.point_false_alarm))


def match_flight(
    frame: NDArray[np.int64], xy: NDArray[np.float64], truth: Truth, *, gate_px: float = DEFAULT_GATE_PX,
    size_aware: bool = True,
) -> FlightMatch:
    """Apply :func:`match_frame` frame by frame over a whole flight.

    Parameters
    ----------
    frame : (N,) int64
        Frame index of each point.
    xy : (N, 2) float64
        Point positions.
    truth : Truth
        The flight's truth (all rows; invisible ones are ignored).
    size_aware : bool
        Widen each target's gate to its silhouette where truth has a ``size_px``
        column (rule 2); False: ``gate_px`` for every target.
    """
    frame = np.asarray(frame, dtype=np.int64).reshape(-1)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    vis = visible_mask(truth)
    size = truth.extra.get("size_px") if size_aware else None
    p_row = np.full(len(frame), -1, np.int64)
    p_fa = np.ones(len(frame), bool)
    t_pt = np.full(len(truth), -1, np.int64)
    vis_rows = np.flatnonzero(vis)
    t_frames = truth.frame[vis_rows]
    # Group both by frame with sorted searches (no per-pixel loop; one small loop per frame).
    order_p = np.argsort(frame, kind="stable")
    order_t = np.argsort(t_frames, kind="stable")
    fp = frame[order_p]
    ft = t_frames[order_t]
    for f in np.intersect1d(fp, ft):
        pi = order_p[np.searchsorted(fp, f, "left"):np.searchsorted(fp, f, "right")]
        ti = vis_rows[order_t[np.searchsorted(ft, f, "left"):np.searchsorted(ft, f, "right")]]
        a, fa = match_frame(xy[pi], np.column_stack([truth.x[ti], truth.y[ti]]), gate_px=gate_px,
                            truth_size_px=None if size is None else size[ti])
        p_fa[pi] = fa
        ok = a >= 0
        p_row[pi[ok]] = ti[a[ok]]
        t_pt[ti[a[ok]]] = pi[ok]
    return FlightMatch(p_row, p_fa, t_pt, vis)


def nearest_truth_distance(
    frame: NDArray[np.int64], xy: NDArray[np.float64], truth: Truth,
    gates: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """For each point, the distance to the nearest visible truth target of its frame and its row.

    ``inf`` and -1 where the frame has no visible target. Used by threshold sweeps, where
    the gate test is ``distance <= gate_px`` (the one-to-one step of the rule is relaxed
    there: exact whenever targets are more than two gates apart). With ``gates`` (one per
    truth row, e.g. :func:`target_gates`) the distance is the excess over the target's gate,
    ``d - g``, and the nearest target is the one with the smallest excess (the test is then
    ``excess <= 0``).
    """
    frame = np.asarray(frame, dtype=np.int64).reshape(-1)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    dist = np.full(len(frame), np.inf)
    row = np.full(len(frame), -1, np.int64)
    g = None if gates is None else np.asarray(gates, dtype=float).reshape(-1)
    if g is not None and len(g) != len(truth):
        raise ValueError(f"gates: {len(g)} values for {len(truth)} truth rows")
    vis_rows = np.flatnonzero(visible_mask(truth))
    if len(vis_rows) == 0 or len(frame) == 0:
        return dist, row
    t_frames = truth.frame[vis_rows]
    order_t = np.argsort(t_frames, kind="stable")
    ft = t_frames[order_t]
    n_max = int(np.max(np.bincount(ft - ft.min()))) if len(ft) else 0
    lo = np.searchsorted(ft, frame, "left")
    hi = np.searchsorted(ft, frame, "right")
    for k in range(n_max):  # loop over "k-th target of the frame", vectorised over points
        has = lo + k < hi
        if not has.any():
            continue
        r = vis_rows[order_t[np.minimum(lo + k, len(ft) - 1)]]
        d = np.hypot(xy[:, 0] - truth.x[r], xy[:, 1] - truth.y[r])
        if g is not None:
            d = d - g[r]
        better = has & (d < dist)
        dist[better] = d[better]
        row[better] = r[better]
    return dist, row
