"""Optical flow: eq. 10.3 least squares written out vs the fast path, robustness, image motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.frame import Frame
from saa.stabilise.base import rigid_ref_to_raw
from saa.stabilise.flow import FlowEstimator, robust_rigid, solve_rigid

from _stab_helpers import render


def moved(P: np.ndarray, tx: float, ty: float, th: float, c) -> np.ndarray:
    A = rigid_ref_to_raw(tx, ty, th, c)
    return P @ A[:, :2].T + A[:, 2]


def eq_10_3_lstsq(P, Q, c, w=None):
    """Eq. 10.3 as a design matrix: rows [1, 0, -(y - y0)] -> dx and [0, 1, (x - x0)] -> dy,
    unknowns (vdot, udot, omega), solved by numpy's least squares (weighted)."""
    rows, rhs, ws = [], [], []
    w = np.ones(len(P)) if w is None else w
    for (x, y), (xq, yq), wi in zip(P, Q, w):
        rows.append([1.0, 0.0, -(y - c[1])])
        rhs.append(xq - x)
        rows.append([0.0, 1.0, (x - c[0])])
        rhs.append(yq - y)
        ws += [wi, wi]
    s = np.sqrt(np.array(ws))
    sol, *_ = np.linalg.lstsq(np.array(rows) * s[:, None], np.array(rhs) * s, rcond=None)
    return sol


def test_linear_closed_form_equals_written_out_lstsq(rng):
    c = (160.0, 120.0)
    P = rng.uniform(0, 320, (40, 2))
    Q = moved(P, 2.0, -1.5, 0.004, c) + rng.normal(0, 0.3, P.shape)
    w = rng.uniform(0.1, 2.0, 40)
    for weights in (None, w):
        tx, ty, th = solve_rigid(P, Q, c, weights, linear=True)
        ref = eq_10_3_lstsq(P, Q, c, weights)
        np.testing.assert_allclose([tx, ty, th], ref, rtol=1e-9, atol=1e-10)


def test_exact_fit_recovers_large_rotation_and_agrees_to_first_order(rng):
    c = (160.0, 120.0)
    P = rng.uniform(0, 320, (30, 2))
    big = moved(P, 5.0, -3.0, math.radians(20.0), c)
    np.testing.assert_allclose(solve_rigid(P, big, c), [5.0, -3.0, math.radians(20.0)], atol=1e-9)
    small = moved(P, 1.0, 0.5, 1e-4, c)
    lin = solve_rigid(P, small, c, linear=True)
    ex = solve_rigid(P, small, c)
    np.testing.assert_allclose(lin, ex, atol=1e-6)


def test_too_few_points_give_nan():
    assert all(math.isnan(v) for v in solve_rigid(np.zeros((1, 2)), np.zeros((1, 2)), (0.0, 0.0)))


@pytest.mark.parametrize("outlier_frac", [0.0, 0.2, 0.4])
def test_robust_fit_ignores_moving_targets_and_drifting_cloud(rng, outlier_frac):
    c = (512.0, 384.0)
    n = 150
    P = rng.uniform(0, 1024, (n, 2))
    truth = (1.7, -2.3, math.radians(0.2))
    Q = moved(P, *truth, c) + rng.normal(0, 0.1, P.shape)
    k = int(outlier_frac * n)
    Q[:k] += np.array([6.0, 1.0]) + rng.normal(0, 0.2, (k, 2))      # a cloud bank drifting together
    if k:
        Q[k:k + 5] += rng.uniform(-20, 20, (5, 2))                 # a few moving targets
    (tx, ty, th), inl = robust_rigid(P, Q, c, inlier_px=1.0)
    assert abs(tx - truth[0]) < 0.05 and abs(ty - truth[1]) < 0.05
    assert abs(th - truth[2]) < math.radians(0.01)
    assert not inl[:k].any()
    # plain least squares on the same vectors is pulled away by the outliers
    if k:
        plain = solve_rigid(P, Q, c)
        assert abs(plain[0] - truth[0]) > 0.5


def test_robust_fit_is_deterministic(rng):
    P = rng.uniform(0, 100, (50, 2))
    Q = P + 1.0
    Q[:10] += 5.0
    a = robust_rigid(P, Q, (50.0, 50.0))
    b = robust_rigid(P, Q, (50.0, 50.0))
    assert a[0] == b[0] and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("motion", [(0.0, 0.0, 0.0), (1.3, -0.7, 0.0), (-3.6, 2.2, math.radians(0.5))])
def test_flow_estimator_recovers_image_motion(texture, motion):
    est = FlowEstimator((159.5, 119.5), level=1, max_features=150)
    est.set_reference(Frame(0, 0.0, render(texture, 0, 0, 0, seed=1)))
    m = est.measure(Frame(1, 0.1, render(texture, *motion, seed=2)))
    assert m.ok and m.confidence > 0.5
    assert abs(m.tx - motion[0]) < 0.1 and abs(m.ty - motion[1]) < 0.1
    assert abs(m.theta - motion[2]) < math.radians(0.05)


def test_flow_started_from_the_previous_motion_agrees_with_a_fresh_search(texture):
    """Each frame tracked from the previous frame's fitted motion (two pyramid levels) gives the
    motion a full-pyramid search from the reference gives; a misleading start falls back to it."""
    motions = [(0.0, 0.0, 0.0), (1.4, -0.6, 0.0), (3.1, -1.7, math.radians(0.2)), (5.3, -2.2, math.radians(0.4)),
               (-4.0, 6.5, math.radians(-0.3))]  # the last a jump of over 9 px
    ref = Frame(0, 0.0, render(texture, 0, 0, 0, seed=1))
    chained = FlowEstimator((159.5, 119.5), level=1)
    chained.set_reference(ref)
    for k, motion in enumerate(motions):
        frame = Frame(k + 1, 0.1 * (k + 1), render(texture, *motion, seed=k + 2))
        fresh = FlowEstimator((159.5, 119.5), level=1)
        fresh.set_reference(ref)
        a, b = chained.measure(frame), fresh.measure(frame)
        assert a.ok and b.ok
        assert abs(a.tx - b.tx) < 0.02 and abs(a.ty - b.ty) < 0.02 and abs(a.theta - b.theta) < 1e-4
        assert abs(a.tx - motion[0]) < 0.1 and abs(a.ty - motion[1]) < 0.1
    chained._pred = chained._pred + np.float32(40.0)  # a start far from the truth
    m = chained.measure(frame)
    assert m.ok and abs(m.tx - motions[-1][0]) < 0.1 and abs(m.ty - motions[-1][1]) < 0.1
