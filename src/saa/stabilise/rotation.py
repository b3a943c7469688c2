"""The rotation motion model: a distant scene seen by a rotating camera.

A point at infinity with unit direction ``u`` in the reference camera frame
(x right, y down, z forward) is seen, after the camera turns, along
``v = R u``; pixels and rays are related by ``p ~ K u``. So the raw frame
follows from the reference by the homography ``H_raw<-ref = K R K^-1`` and the
stage's raw -> reference map is ``H = K R^T K^-1``: three degrees of freedom,
exact for any field of view, where a rigid 2-D map (translation + roll) is
only first-order (its error grows as ``f a (r / f)^2`` for a turn ``a`` at
radius ``r`` from the principal point: 7 px at the corners of a 51 deg,
1024 px frame for a 30 px pan, see ``saa stabilisation``'s floor column).

Estimation from matched pixels (``p_ref``, ``p_raw``): rays ``u_n``, ``v_n``;
the rotation minimising ``sum w_n |v_n - R u_n|^2`` is Kabsch's (Wahba's problem)::

    S = sum w_n v_n u_n^T = U diag(s) V^T,    R = U diag(1, 1, det(U V^T)) V^T

Two rays fix ``R`` exactly (the triads ``(u1, n, u1 x n)`` with
``n = u1 x u2 / |u1 x u2|`` map onto each other), which gives the two-point
RANSAC hypotheses of :func:`robust_rotation`.

Rotation vectors ``r = theta * axis`` (:func:`rotvec`, Rodrigues) compare two
estimates: ``|rotvec(R_a R_b^T)| f`` is their disagreement in pixels at the
principal point.

References
----------
W. Kabsch, "A solution for the best rotation...", Acta Cryst. A32, 1976;
R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., sec. 8.4.2.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray


def rays(K: NDArray[np.float64], xy: ArrayLike) -> NDArray[np.float64]:
    """Unit rays ``(N, 3)`` of pixels ``(N, 2)`` through the intrinsic matrix ``K``."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    Ki = np.linalg.inv(K)
    u = p @ Ki[:, :2].T + Ki[:, 2]
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def project(K: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixels ``(N, 2)`` of rays ``(N, 3)`` (z > 0)."""
    q = u @ K.T
    return q[:, :2] / q[:, 2:3]


def kabsch(u: ArrayLike, v: ArrayLike, weights: ArrayLike | None = None) -> NDArray[np.float64]:
    """The rotation ``R`` minimising ``sum w |v - R u|^2`` over rays ``u``, ``v`` ``(N, 3)``.

    Examples
    --------
    >>> R = rotation_from_rotvec([0.01, -0.02, 0.03])
    >>> u = np.array([[0, 0, 1.0], [0.3, 0.1, 1.0], [-0.2, 0.3, 1.0]])
    >>> bool(np.allclose(kabsch(u, u @ R.T), R))
    True
    """
    U_ = np.asarray(u, dtype=np.float64).reshape(-1, 3)
    V_ = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    S = V_.T @ U_ if weights is None else (V_ * np.asarray(weights, dtype=np.float64).reshape(-1, 1)).T @ U_
    U, _, Vt = np.linalg.svd(S)
    if _det3(U @ Vt) < 0:
        U = U * [1.0, 1.0, -1.0]
    return U @ Vt


def _det3(M: NDArray[np.float64]) -> float:
    """Determinant of a 3x3 matrix by the rule of Sarrus (its sign decides Kabsch's reflection)."""
    return float(M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
                 - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
                 + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]))


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise cross product of ``(..., 3)`` arrays (the products of :func:`numpy.cross`,
    without its axis handling)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _triad(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    n = _cross(a, b)
    n /= np.maximum(np.sqrt(np.einsum("...i,...i->...", n, n))[..., None], 1e-300)
    return np.stack([a, n, _cross(a, n)], axis=-1)  # columns


@functools.lru_cache(maxsize=64)
def _pairs(n: int, n_hypotheses: int, seed: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The two-point samples of :func:`robust_rotation` (fixed by ``seed``, so cached)."""
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, n_hypotheses)
    j = (i + rng.integers(1, n, n_hypotheses)) % n
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def robust_rotation(p_ref: ArrayLike, p_raw: ArrayLike, K: NDArray[np.float64], *, inlier_px: float = 1.0,
                    n_hypotheses: int = 64, irls_iters: int = 3,
                    seed: int = 0) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_]]:
    """Camera rotation ``R`` (``v = R u``) from matched pixels, robust to outliers.

    Two-point RANSAC (fixed seed: deterministic) with an MSAC cost on the
    reprojection error in pixels, then Kabsch on the consensus and a few
    Tukey-weighted re-solves. Returns ``(R, inliers)``; ``R`` is None with fewer
    than 2 points or no consensus.
    """
    P = np.asarray(p_ref, dtype=np.float64).reshape(-1, 2)
    Q = np.asarray(p_raw, dtype=np.float64).reshape(-1, 2)
    n = len(P)
    if n < 2:
        return None, np.zeros(n, bool)
    u, v = rays(K, P), rays(K, Q)
    i, j = _pairs(n, n_hypotheses, seed)
    Rh = _triad(v[i], v[j]) @ np.swapaxes(_triad(u[i], u[j]), -1, -2)  # (H, 3, 3)
    ru = Rh @ u.T  # (H, 3, N)
    z = ru[:, 2]
    zs = np.where(z > 0, z, np.nan)
    ex = ru[:, 0] / zs * K[0, 0] + K[0, 2] - Q[None, :, 0]
    ey = ru[:, 1] / zs * K[1, 1] + K[1, 2] - Q[None, :, 1]
    r2 = np.nan_to_num(ex * ex + ey * ey, nan=np.inf)
    score = np.minimum(r2, inlier_px ** 2).sum(axis=1)
    best = int(np.argmin(score))
    inl = r2[best] < inlier_px ** 2
    if inl.sum() < 2:
        return None, inl
    R = kabsch(u[inl], v[inl])
    for _ in range(irls_iters):
        res = np.linalg.norm(project(K, u @ R.T) - Q, axis=1)
        t = res / (2.0 * inlier_px)
        w = np.where(t < 1.0, (1.0 - t * t) ** 2, 0.0)
        if np.count_nonzero(w) < 2:
            break
        R = kabsch(u, v, w)
    res = np.linalg.norm(project(K, u @ R.T) - Q, axis=1)
    return R, res < inlier_px


def rotvec(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``theta * axis`` (3,) of a rotation matrix (Rodrigues)."""
    r, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return r.ravel()


def rotation_from_rotvec(r: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    R, _ = cv2.Rodrigues(np.asarray(r, dtype=np.float64).reshape(3, 1))
    return R


def raw_to_ref(K: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The stage's raw -> reference homography ``K R^T K^-1`` (normalised, ``H[2, 2] = 1``)."""
    H = K @ R.T @ np.linalg.inv(K)
    return H / H[2, 2]


def rotation_from_rigid(tx: float, ty: float, theta: float, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """The camera rotation that rolls the image by ``theta`` about the principal point and
    then moves the principal point by ``(tx, ty)`` pixels (a rigid estimate as a rotation).

    ``R = A Rz(theta)``, with ``A`` the smallest rotation taking the optical axis to
    the ray of ``c + t``.
    """
    c, s = math.cos(theta), math.sin(theta)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    # ray of c + t (zero skew): v ~ (tx / fx, ty / fy, 1); axis z x v, angle atan2(|z x v|, v_z)
    vx, vy = tx / K[0, 0], ty / K[1, 1]
    sn = math.hypot(vx, vy)
    if sn < 1e-15:
        return Rz
    ang = math.atan2(sn, 1.0)
    kx, ky = -vy / sn, vx / sn  # unit axis (kx, ky, 0)
    ca, sa = math.cos(ang), math.sin(ang)
    C = 1.0 - ca
    A = np.array([[ca + kx * kx * C, kx * ky * C, ky * sa],
                  [kx * ky * C, ca + ky * ky * C, -kx * sa],
                  [-ky * sa, kx * sa, ca]])
    return A @ Rz


def rigid_of_rotation(R: NDArray[np.float64], K: NDArray[np.float64]) -> tuple[float, float, float]:
    """(tx, ty, theta): motion of the principal point (px) and roll (rad) of a camera rotation,
    the inverse of :func:`rotation_from_rigid`."""
    v = R[:, 2]
    tx = K[0, 0] * v[0] / v[2]
    ty = K[1, 1] * v[1] / v[2]
    A = rotation_from_rigid(tx, ty, 0.0, K)
    Rz = A.T @ R
    return float(tx), float(ty), math.atan2(Rz[1, 0], Rz[0, 0])
