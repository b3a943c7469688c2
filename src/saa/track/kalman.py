"""Batched constant-velocity extended Kalman filter in angles (lean numpy path).

State per target ``x = [a, a_dot, e, e_dot]`` (rad, rad/s): Stone Soup's order
for ``CombinedLinearGaussianTransitionModel([ConstantVelocity(q)] * 2)``.

Notes
-----
Prediction (white-noise acceleration, per axis; Bar-Shalom, Li, Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, sec. 6.2.2)::

    F = [[1, dt], [0, 1]],    Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
    x- = F x,                 P- = F P F^T + Q

Extended update with the pixel measurement ``z = h(x) + v``, ``v ~ N(0, R)``::

    H = dh/dx (x-)     (forward differences, the same step rule as Stone Soup's
                        ``stonesoup.functions.jacobian``: 1e8 ulp, at least 1e-8)
    S = H P- H^T + R,  K = P- H^T S^-1
    x+ = x- + K (z - h(x-)),  P+ = P- - K S K^T      (Stone Soup's KalmanUpdater form)

Every function here works on stacks of ``n`` targets at once.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def cv_matrices(dt: float, q: float) -> tuple[F64, F64]:
    """Transition ``F`` (4, 4) and process noise ``Q`` (4, 4) for two CV axes."""
    f = np.array([[1.0, dt], [0.0, 1.0]])
    qq = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
    F = np.zeros((4, 4))
    Q = np.zeros((4, 4))
    F[:2, :2] = F[2:, 2:] = f
    Q[:2, :2] = Q[2:, 2:] = qq
    return F, Q


def predict(x: F64, P: F64, dt: float, q: float | F64) -> tuple[F64, F64]:
    """Predict states ``(n, 4)`` and covariances ``(n, 4, 4)`` by ``dt`` seconds.

    ``q`` is one spectral density for all, or one per target ``(n,)``.
    """
    F, Q = cv_matrices(dt, 1.0)
    Qn = np.asarray(q, dtype=float).reshape(-1, 1, 1) * Q
    return x @ F.T, F @ P @ F.T + Qn


def jacobian(fun: Callable[[F64], F64], x: F64) -> F64:
    """Forward-difference Jacobians ``(n, m, 4)`` of ``fun: (k, 4) -> (k, m)`` at ``x (n, 4)``."""
    n, d = x.shape
    delta = 1e8 * np.spacing(x)  # as Stone Soup (negative entries fall back to 1e-8)
    delta[delta < 1e-8] = 1e-8
    xs = np.repeat(x[:, None, :], d + 1, axis=1)  # (n, d+1, d)
    idx = np.arange(d)
    xs[:, idx, idx] += delta
    f = fun(xs.reshape(-1, d)).reshape(n, d + 1, -1)
    return np.transpose((f[:, :d, :] - f[:, d:, :]) / delta[:, :, None], (0, 2, 1))


def innovation_stats(x: F64, P: F64, R: F64, h: Callable[[F64], F64]) -> tuple[F64, F64, F64]:
    """Predicted measurement ``(n, 2)``, its Jacobian ``(n, 2, 4)`` and covariance ``S (n, 2, 2)``."""
    zhat = h(x)
    H = jacobian(h, x)
    S = H @ P @ np.transpose(H, (0, 2, 1)) + R
    return zhat, H, S


def mahalanobis(zhat: F64, S: F64, z: F64) -> F64:
    """Distances ``(n, m)`` ``sqrt(nu^T S^-1 nu)`` between predictions ``(n, 2)`` and measurements ``(m, 2)``."""
    if len(zhat) == 0 or len(z) == 0:
        return np.zeros((len(zhat), len(z)))
    with np.errstate(invalid="ignore"):
        Sinv = np.linalg.inv(S)
        nu = z[None, :, :] - zhat[:, None, :]  # (n, m, 2)
        d2 = np.einsum("nmi,nij,nmj->nm", nu, Sinv, nu)
    d = np.sqrt(np.maximum(d2, 0.0))
    d[~np.isfinite(d)] = np.inf
    return d


def update(x: F64, P: F64, z: F64, zhat: F64, H: F64, S: F64) -> tuple[F64, F64]:
    """EKF update of ``n`` targets with their measurements ``z (n, 2)``."""
    Ht = np.transpose(H, (0, 2, 1))
    K = P @ Ht @ np.linalg.inv(S)  # (n, 4, 2)
    xp = x + np.einsum("nij,nj->ni", K, z - zhat)
    Pp = P - K @ S @ np.transpose(K, (0, 2, 1))
    return xp, Pp
