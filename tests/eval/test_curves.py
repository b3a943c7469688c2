"""Threshold sweeps: the ROC of a random detector is the diagonal; sweeps agree with
the frame metrics and the declaration rule at every threshold."""

from __future__ import annotations

import numpy as np
import pytest

from saa.eval.curves import SweepCounts, frame_statistic, presence_roc, sweep, thresholds_from_scores
from saa.eval.match import match_flight
from saa.eval.metrics import declarations, frame_metrics
from saa.io.flight import Truth

from _eval_helpers import straight_truth

FPS = 10.0


def test_random_statistic_roc_is_diagonal(rng):
    n = 20000
    present = rng.random(n) < 0.5
    stat = rng.random(n)  # independent of presence
    th = np.linspace(0, 1, 21)
    pd, pfa = presence_roc(stat, present, th)
    assert np.max(np.abs(pd - pfa)) < 0.03
    assert pd[0] == 1.0 and pfa[0] == 1.0


def test_informative_statistic_roc_is_above_diagonal(rng):
    n = 4000
    present = rng.random(n) < 0.5
    stat = rng.normal(0, 1, n) + 1.5 * present
    pd, pfa = presence_roc(stat, present, np.linspace(-3, 5, 40))
    inner = (pfa > 0.05) & (pfa < 0.95)
    assert np.all(pd[inner] > pfa[inner])


def test_random_location_detector_on_diagonal(rng):
    # One candidate per frame with a score independent of everything; in target frames
    # it lands on the target, in target-free frames elsewhere: Pd(h) equals the share of
    # target-free frames with a false alarm at h.
    n = 4000
    t = straight_truth(n // 2)
    f = np.arange(n)
    xy = np.vstack([np.column_stack([t.x, t.y]), np.full((n // 2, 2), 500.0)])
    score = rng.random(n)
    th = np.linspace(0, 1, 11)
    s = sweep(f, xy, score, t, th, n_frames=n, fps=FPS)
    pfa_frames = s.false_alarms / (n // 2)
    assert np.max(np.abs(s.pd - pfa_frames)) < 0.05


def test_sweep_matches_frame_metrics_and_declarations(rng):
    t = straight_truth(80, r0=3000, r1=500)
    n = 80
    f = np.concatenate([t.frame, rng.integers(0, n, 150)])
    xy = np.vstack([np.column_stack([t.x + rng.normal(0, 1, n), t.y]), rng.uniform(0, 300, (150, 2))])
    score = np.concatenate([np.linspace(0.2, 1.0, n) + rng.normal(0, 0.1, n), rng.random(150) * 0.9])
    th = thresholds_from_scores(score, 25)
    s = sweep(f, xy, score, t, th, n_frames=n, fps=FPS)
    for i, h in enumerate(th):
        keep = score >= h
        m = frame_metrics(f[keep], xy[keep], t, n_frames=n, fps=FPS)
        assert s.hits[i] == m.n_hits
        assert s.false_alarms[i] == m.n_false_alarms
        hit = match_flight(f[keep], xy[keep], t).truth_point >= 0
        d = declarations(hit, t)[0]
        assert s.decl_range_m[0, i] == pytest.approx(d["range_m"] if d["declared"] else 0.0)
    assert s.false_alarms[-1] == 0 and s.hits[-1] == 0  # the top threshold is above every score
    assert np.all(np.diff(s.false_alarms) <= 0) and np.all(np.diff(s.hits) <= 0)


def test_pool_and_operating_point():
    th = np.array([0.0, 0.5, 1.0])
    a = SweepCounts(th, 10, np.array([10, 6, 0]), np.array([8, 2, 0]), 100, 0.01, np.zeros((1, 3)))
    b = SweepCounts(th, 10, np.array([10, 4, 0]), np.array([4, 0, 0]), 100, 0.01, np.ones((1, 3)))
    p = SweepCounts.pool([a, b])
    assert p.n_truth == 20 and p.hits.tolist() == [20, 10, 0] and p.false_alarms.tolist() == [12, 2, 0]
    assert p.fa_per_hour.tolist() == pytest.approx([600.0, 100.0, 0.0])
    with pytest.raises(ValueError):
        SweepCounts.pool([a, SweepCounts(th[:2], 1, np.zeros(2), np.zeros(2), 1, 1.0, np.zeros((0, 2)))])


def test_frame_statistic():
    s = frame_statistic(np.array([0, 0, 2]), np.array([1.0, 3.0, 2.0]), 4)
    assert s.tolist() == [3.0, -np.inf, 2.0, -np.inf]


def test_sweep_target_free(rng):
    t = Truth.empty()
    s = sweep(np.arange(10), rng.random((10, 2)), np.linspace(0, 1, 10), t, np.array([0.0, 0.5, 2.0]),
              n_frames=10, fps=FPS)
    assert s.n_truth == 0 and np.isnan(s.pd).all() and s.false_alarms.tolist() == [10, 5, 0]


def test_sweep_is_size_aware_like_the_frame_metrics(rng):
    """A growing resolved target (truth ``size_px`` 4 -> 44 px): reports on its silhouette
    are hits, not false alarms, in the sweep as in :func:`frame_metrics` (same gate rule)."""
    n = 60
    size = np.linspace(4.0, 44.0, n)
    t = straight_truth(n, extra={"size_px": size})
    f = np.concatenate([t.frame, t.frame])
    off = 0.4 * size                                    # on the wing: beyond 5 px once size > 12
    xy = np.vstack([np.column_stack([t.x + off, t.y]), rng.uniform(200, 400, (n, 2))])
    score = np.concatenate([np.linspace(0.5, 1.0, n), rng.random(n) * 0.9])
    th = thresholds_from_scores(score, 15)
    s = sweep(f, xy, score, t, th, n_frames=n, fps=FPS)
    plain = sweep(f, xy, score, t, th, n_frames=n, fps=FPS, size_aware=False)
    for i, h in enumerate(th):
        keep = score >= h
        m = frame_metrics(f[keep], xy[keep], t, n_frames=n, fps=FPS)
        assert s.hits[i] == m.n_hits and s.false_alarms[i] == m.n_false_alarms
    assert s.hits[0] == n and plain.hits[0] < n // 2     # the point gate misses the wing reports
    assert plain.false_alarms[0] > s.false_alarms[0]
