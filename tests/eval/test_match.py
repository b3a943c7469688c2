"""The match rule: gate, one-to-one assignment, visibility, false alarms."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from saa.core.errors import ConfigError
from saa.eval.match import (match_flight, match_frame, nearest_truth_distance, target_gates,
                            visible_mask)
from saa.io.flight import Truth

from _eval_helpers import straight_truth


def test_gate_boundary_is_inclusive():
    t = np.array([[10.0, 10.0]])
    a, fa = match_frame(np.array([[15.0, 10.0], [10.0, 15.01]]), t, gate_px=5.0)
    assert a.tolist() == [0, -1]
    assert fa.tolist() == [False, True]


def test_one_detection_matches_at_most_one_target():
    # one detection between two targets, inside both gates: one target stays unmatched
    a, fa = match_frame(np.array([[5.0, 0.0]]), np.array([[2.0, 0.0], [8.0, 0.0]]), gate_px=5.0)
    assert a.tolist() in ([0], [1])
    assert fa.tolist() == [False]


def test_duplicate_is_neither_hit_nor_false_alarm():
    a, fa = match_frame(np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[0.5, 0.5]]), gate_px=5.0)
    assert sorted(a.tolist()) == [-1, 0]
    assert not fa.any()


def test_assignment_maximises_pairs_not_greedy():
    # A is nearest to T0 but also inside T1's gate; B only reaches T0. Greedy nearest
    # matching would pair A-T0 and leave B and T1 unmatched; the rule matches both.
    truth = np.array([[0.0, 0.0], [6.0, 0.0]])
    dets = np.array([[2.0, 0.0], [-4.0, 0.0]])
    a, fa = match_frame(dets, truth, gate_px=5.0)
    assert a.tolist() == [1, 0]
    assert not fa.any()


def test_no_truth_means_all_false_alarms_and_empty_input():
    a, fa = match_frame(np.array([[1.0, 2.0]]), np.zeros((0, 2)))
    assert a.tolist() == [-1] and fa.tolist() == [True]
    a, fa = match_frame(np.zeros((0, 2)), np.array([[1.0, 2.0]]))
    assert a.shape == (0,) and fa.shape == (0,)


def test_bad_gate_raises():
    with pytest.raises(ConfigError, match="gate_px"):
        match_frame(np.zeros((1, 2)), np.zeros((1, 2)), gate_px=0.0)


def test_invisible_truth_does_not_count():
    t = straight_truth(4, extra={"visible": np.array([1.0, 0.0, 1.0, 1.0])})
    t = Truth(t.frame, t.time_s, t.target_id, np.array([t.x[0], t.x[1], np.nan, t.x[3]]), t.y,
              t.range_m, t.extra)
    assert visible_mask(t).tolist() == [True, False, False, True]
    m = match_flight(t.frame, np.column_stack([np.nan_to_num(t.x, nan=21.0), t.y]), t)
    assert m.point_false_alarm.tolist() == [False, True, True, False]
    assert m.truth_point.tolist() == [0, -1, -1, 3]


def _brute_frame(p, t, gate):
    """Reference: try every injective assignment, keep most pairs then least distance."""
    best = (-1, np.inf, None)
    n, m = len(p), len(t)
    for k in range(min(n, m), -1, -1):
        for pi in itertools.permutations(range(n), k):
            for ti in itertools.permutations(range(m), k):
                d = [np.hypot(*(p[i] - t[j])) for i, j in zip(pi, ti)]
                g = np.broadcast_to(np.asarray(gate, float), (m,))
                if all(x <= g[j] for x, j in zip(d, ti)):
                    s = sum(d)
                    if k > best[0] or (k == best[0] and s < best[1] - 1e-12):
                        best = (k, s, dict(zip(pi, ti)))
        if best[0] == k:
            break
    return best


def test_match_flight_agrees_with_brute_force(rng):
    n_frames = 30
    rows = []
    for f in range(n_frames):
        for tid in range(rng.integers(0, 3)):
            rows.append((f, tid, rng.uniform(0, 10), rng.uniform(0, 10)))
    t = Truth(np.array([r[0] for r in rows], np.int64), np.array([r[0] / 10 for r in rows]),
              np.array([r[1] for r in rows], np.int64), np.array([r[2] for r in rows]),
              np.array([r[3] for r in rows]), np.full(len(rows), 500.0))
    pf = rng.integers(0, n_frames, 60)
    pxy = rng.uniform(0, 10, (60, 2))
    m = match_flight(pf, pxy, t, gate_px=4.0)
    total_pairs = 0
    for f in range(n_frames):
        pi = np.flatnonzero(pf == f)
        ti = np.flatnonzero(t.frame == f)
        k, s, _ = _brute_frame(pxy[pi], np.column_stack([t.x[ti], t.y[ti]]), 4.0)
        got = [(i, m.point_truth_row[i]) for i in pi if m.point_truth_row[i] >= 0]
        assert len(got) == k
        if k:
            assert sum(np.hypot(pxy[i, 0] - t.x[r], pxy[i, 1] - t.y[r]) for i, r in got) == pytest.approx(s)
        total_pairs += k
        for i in pi:  # false alarm iff outside every gate
            d = np.hypot(pxy[i, 0] - t.x[ti], pxy[i, 1] - t.y[ti])
            assert m.point_false_alarm[i] == (not np.any(d <= 4.0))
    assert total_pairs > 5  # the random case exercised real matches


def test_nearest_truth_distance_agrees_with_loop(rng):
    t = Truth(np.array([0, 0, 1, 3], np.int64), np.zeros(4), np.array([1, 2, 1, 1], np.int64),
              np.array([0.0, 10.0, 5.0, np.nan]), np.array([0.0, 0.0, 5.0, 1.0]), np.full(4, 1.0))
    pf = rng.integers(0, 4, 40)
    pxy = rng.uniform(-2, 12, (40, 2))
    d, r = nearest_truth_distance(pf, pxy, t)
    for i in range(40):
        rows = [j for j in range(4) if t.frame[j] == pf[i] and np.isfinite(t.x[j])]
        if not rows:
            assert d[i] == np.inf and r[i] == -1
        else:
            dd = [np.hypot(pxy[i, 0] - t.x[j], pxy[i, 1] - t.y[j]) for j in rows]
            assert d[i] == pytest.approx(min(dd))
            assert r[i] == rows[int(np.argmin(dd))]


# ---------------------------------------------------------------- size-aware gates (rule 2)
def test_reports_on_a_resolved_silhouette_are_hits_or_duplicates():
    t = np.array([[100.0, 50.0]])
    p = np.array([[110.0, 52.0], [121.0, 50.0], [100.0, 73.0], [124.0, 50.0]])
    a, fa = match_frame(p, t, gate_px=5.0, truth_size_px=[43.0])   # gate 21.5 + 2 = 23.5
    assert a.tolist() == [0, -1, -1, -1]
    assert fa.tolist() == [False, False, False, True]
    a, fa = match_frame(p, t, gate_px=5.0)                          # the old point rule
    assert fa.tolist() == [True, True, True, True]


def test_point_and_unknown_sizes_keep_the_point_gate():
    t = np.array([[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]])
    p = np.array([[5.0, 0.0], [5.01, 0.0], [55.0, 0.0], [55.01, 0.0], [105.0, 0.0], [105.01, 0.0]])
    sizes = [1.5, 6.0, np.nan]                                      # point, small, unknown
    for ti in range(3):
        pi = [2 * ti, 2 * ti + 1]
        new = match_frame(p[pi], t[ti:ti + 1], gate_px=5.0, truth_size_px=sizes[ti:ti + 1])
        old = match_frame(p[pi], t[ti:ti + 1], gate_px=5.0)
        assert new[0].tolist() == old[0].tolist() == [0, -1]
        assert new[1].tolist() == old[1].tolist() == [False, True]
    assert target_gates(5.0, sizes).tolist() == [5.0, 5.0, 5.0]
    assert target_gates(5.0, [8.0]).tolist() == [6.0]                # grows continuously past 6 px
    with pytest.raises(ValueError):
        match_frame(p, t, truth_size_px=[1.0])


def test_size_aware_match_flight_agrees_with_brute_force(rng):
    n_frames = 25
    rows = []
    for f in range(n_frames):
        for tid in range(rng.integers(0, 3)):
            rows.append((f, tid, rng.uniform(0, 60), rng.uniform(0, 60), rng.choice([1.0, 12.0, 40.0])))
    col = lambda k, dt=float: np.array([r[k] for r in rows], dt)
    t = Truth(col(0, np.int64), col(0) / 10, col(1, np.int64), col(2), col(3), np.full(len(rows), 500.0),
              {"size_px": col(4)})
    pf = rng.integers(0, n_frames, 80)
    pxy = rng.uniform(0, 60, (80, 2))
    m = match_flight(pf, pxy, t, gate_px=4.0)
    m_old = match_flight(pf, pxy, t, gate_px=4.0, size_aware=False)
    assert m.point_false_alarm.sum() < m_old.point_false_alarm.sum()   # wider gates exercised
    for f in range(n_frames):
        pi = np.flatnonzero(pf == f)
        ti = np.flatnonzero(t.frame == f)
        g = np.maximum(4.0, t.extra["size_px"][ti] / 2 + 2.0)
        k, s, _ = _brute_frame(pxy[pi], np.column_stack([t.x[ti], t.y[ti]]), g)
        got = [(i, m.point_truth_row[i]) for i in pi if m.point_truth_row[i] >= 0]
        assert len(got) == max(k, 0)
        if k > 0:
            assert sum(np.hypot(pxy[i, 0] - t.x[r], pxy[i, 1] - t.y[r]) for i, r in got) == pytest.approx(s)
        for i in pi:
            d = np.hypot(pxy[i, 0] - t.x[ti], pxy[i, 1] - t.y[ti])
            assert m.point_false_alarm[i] == (not np.any(d <= g))
