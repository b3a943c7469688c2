"""The batched Kalman functions against closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from saa.track import kalman
from saa.track.associate import gate_distance, gnn_assign


def _linear_h(scale: float):
    def h(x):
        return scale * x[:, [0, 2]]
    return h


def _run(z, t, q, h, x0, P0):
    x, P = x0[None].copy(), P0[None].copy()
    R = np.eye(2)[None] * 0.25
    last = t[0]
    for zk, tk in zip(z, t):
        x, P = kalman.predict(x, P, tk - last, q)
        last = tk
        zhat, H, S = kalman.innovation_stats(x, P, R, h)
        x, P = kalman.update(x, P, zk[None], zhat, H, S)
    return x[0], P[0]


def test_cv_matrices_by_hand():
    F, Q = kalman.cv_matrices(0.5, 2.0)
    assert np.allclose(F[:2, :2], [[1, 0.5], [0, 1]])
    assert np.allclose(Q[:2, :2], 2.0 * np.array([[0.125 / 3, 0.125], [0.125, 0.5]]))
    assert np.allclose(F[2:, 2:], F[:2, :2]) and np.all(F[:2, 2:] == 0)


def test_constant_velocity_truth_is_the_least_squares_line(rng):
    """q -> 0 and a diffuse prior: the Kalman filter is the least-squares line fit."""
    t = np.arange(40) / 15.0
    truth = np.stack([0.01 + 0.003 * t, -0.02 + 0.001 * t], axis=-1)
    z = 1000.0 * truth + rng.normal(0, 0.5, truth.shape)
    x, P = _run(z, t, 1e-14, _linear_h(1000.0), np.zeros(4), np.eye(4) * 1e4)
    for axis, col in ((0, 0), (1, 2)):
        slope, icpt = np.polyfit(t, z[:, axis] / 1000.0, 1)
        assert x[col + 1] == pytest.approx(slope, rel=1e-5, abs=1e-9)
        assert x[col] == pytest.approx(icpt + slope * t[-1], rel=1e-6, abs=1e-9)
    # and it recovers the truth within its own uncertainty
    assert abs(x[1] - 0.003) < 4 * np.sqrt(P[1, 1])


def test_stationary_target_converges_to_the_mean(rng):
    """Zero-velocity prior held at zero (tiny prior rate variance, q -> 0): the sample mean."""
    z = np.array([3.0, -2.0]) + rng.normal(0, 0.5, (200, 2))
    P0 = np.diag([1e6, 1e-20, 1e6, 1e-20])
    x, P = _run(z, np.arange(200) / 10.0, 1e-20, _linear_h(1.0), np.zeros(4), P0)
    assert x[[0, 2]] == pytest.approx(z.mean(axis=0), abs=1e-6)
    assert P[0, 0] == pytest.approx(0.25 / 200, rel=1e-3)


def test_steady_state_covariance_solves_the_riccati_equation():
    F, Q = kalman.cv_matrices(1 / 15, 1e-4)
    H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    R = np.eye(2) * 1e-6
    Pinf = solve_discrete_are(F.T, H.T, Q, R)  # predicted (a priori) covariance
    x, P = np.zeros((1, 4)), np.eye(4)[None]
    for _ in range(2000):
        x, P = kalman.predict(x, P, 1 / 15, 1e-4)
        Ppred = P[0].copy()
        zhat, Hj, S = kalman.innovation_stats(x, P, R[None], lambda s: s[:, [0, 2]])
        x, P = kalman.update(x, P, zhat, zhat, Hj, S)
    assert np.allclose(Ppred, Pinf, rtol=1e-6, atol=1e-14)


def test_jacobian_matches_analytic():
    x = np.array([[0.1, 0.2, -0.3, 0.4], [1.0, 0.0, 0.5, 0.0]])

    def f(s):
        return np.stack([np.sin(s[:, 0]) * s[:, 1], s[:, 2] ** 2], axis=-1)

    J = kalman.jacobian(f, x)
    exact = np.zeros((2, 2, 4))
    exact[:, 0, 0] = np.cos(x[:, 0]) * x[:, 1]
    exact[:, 0, 1] = np.sin(x[:, 0])
    exact[:, 1, 2] = 2 * x[:, 2]
    assert np.allclose(J, exact, atol=1e-6)


def test_mahalanobis_by_hand():
    d = kalman.mahalanobis(np.array([[0.0, 0.0]]), np.diag([4.0, 1.0])[None], np.array([[2.0, 0.0], [0.0, 3.0]]))
    assert np.allclose(d, [[1.0, 3.0]])


def test_gate_closed_form():
    assert gate_distance(0.99) ** 2 == pytest.approx(9.2103, abs=1e-3)  # chi2(2).ppf(0.99)


def _gnn_brute(dist, gate):
    """All assignments enumerated (slow reference)."""
    import itertools
    n, m = dist.shape
    best, best_a = np.inf, None
    options = [-1] + list(range(m))
    for a in itertools.product(options, repeat=n):
        used = [j for j in a if j >= 0]
        if len(used) != len(set(used)):
            continue
        if any(j >= 0 and dist[i, j] >= gate for i, j in enumerate(a)):
            continue
        c = sum(dist[i, j] if j >= 0 else gate for i, j in enumerate(a))
        if c < best - 1e-12:
            best, best_a = c, a
    return np.array(best_a)


def test_gnn_matches_brute_force(rng):
    for _ in range(30):
        dist = rng.uniform(0, 5, (3, 4))
        a = gnn_assign(dist, 3.0)
        ref = _gnn_brute(dist, 3.0)
        cost = lambda asg: sum(dist[i, j] if j >= 0 else 3.0 for i, j in enumerate(asg))  # noqa: E731
        assert cost(a) == pytest.approx(cost(ref))
        assert all(j < 0 or dist[i, j] < 3.0 for i, j in enumerate(a))


def test_gnn_empty():
    assert gnn_assign(np.zeros((0, 3)), 3.0).shape == (0,)
    assert np.all(gnn_assign(np.zeros((2, 0)), 3.0) == -1)
