"""Optical-flow stabilisation, chapter section 10.4.2.1 (eqs. 10.2 and 10.3).

Local motion vectors: corners of the (reduced) reference (:func:`cv2.goodFeaturesToTrack`)
tracked into each frame by pyramidal Lucas-Kanade (:func:`cv2.calcOpticalFlowPyrLK`), always
from the reference (errors do not accumulate); detected again when the reference changes.

Global motion (eqs. 10.2, 10.3, written with x = j right, y = i down). A point
``(x, y)`` at radius ``r`` and angle ``theta`` from the rotation centre
``(x0, y0)`` (``x - x0 = r cos theta``, ``y - y0 = r sin theta``), rotating at
rate ``omega``, moves perpendicular to its radius with speed ``omega r``::

    (10.2)  xdot_rot = -omega r sin(theta) = -omega (y - y0)
            ydot_rot =  omega r cos(theta) =  omega (x - x0)

Adding the translation ``(vdot, udot)`` of the centre (horizontal, vertical)::

    (10.3)  xdot = vdot - omega (y - y0)
            ydot = udot + omega (x - x0)

Over one frame interval the velocities become displacements
``d = p_raw - p_ref`` and ``omega`` the angle ``theta`` (small). Least squares
over N vectors with weights ``w_n``, ``X = x - x0``, ``Y = y - y0`` and
weighted means ``<.>``, centred values ``Xc = X - <X>`` etc., gives in closed
form::

    omega = sum w (Xc dyc - Yc dxc) / sum w (Xc^2 + Yc^2)
    vdot  = <dx> + omega <Y>,      udot = <dy> - omega <X>

The fast path (:func:`solve_rigid`) uses the exact rigid (Procrustes) solution,
whose angle ``atan2(sum w (Xc Qy - Yc Qx), sum w (Xc Qx + Yc Qy))`` (``Q`` the
centred raw positions) equals the linear ``omega`` to first order and stays
exact for larger rotations; ``linear=True`` gives eq. 10.3's solution itself.

Robustness: moving targets and drifting clouds give vectors that disagree
with the platform motion. A two-point RANSAC (fixed seed: deterministic) finds
the largest consistent set, then the closed form is re-solved on it and
refined by iteratively re-weighted least squares with Tukey's biweight.

References: Lucas and Kanade, IJCAI 1981; Bouguet, Intel 2000 (pyramidal LK); Fischler
and Bolles, CACM 24(6), 1981 (RANSAC).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.frame import Frame
from .base import Estimator, Motion, texture_confidence, texture_snr
from .rotation import project, rays, rigid_of_rotation, robust_rotation


def solve_rigid(p_ref: ArrayLike, p_raw: ArrayLike, centre: tuple[float, float],
                weights: ArrayLike | None = None, *, linear: bool = False) -> tuple[float, float, float]:
    """Least-squares rotation about ``centre`` and translation, eq. 10.3.

    Parameters
    ----------
    p_ref, p_raw : (N, 2) float
        Matched positions (x, y) in the reference and in the raw frame (N >= 2).
    centre : (float, float)
        Rotation centre ``(x0, y0)`` in pixels.
    weights : (N,) float, optional
        Non-negative weights.
    linear : bool
        Solve eq. 10.3 as written (small angle) instead of the exact rigid fit.

    Returns
    -------
    tx, ty, theta : float
        ``p_raw = R(theta) (p_ref - c) + c + t`` (pixels, radians).

    Examples
    --------
    >>> ref = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    >>> tx, ty, th = solve_rigid(ref, ref + [1.5, -2.0], (5.0, 5.0))
    >>> round(tx, 12), round(ty, 12), round(th, 12)
    (1.5, -2.0, 0.0)
    """
    P = np.asarray(p_ref, dtype=float).reshape(-1, 2)
    Q = np.asarray(p_raw, dtype=float).reshape(-1, 2)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=float).ravel()
    sw = w.sum()
    if len(P) < 2 or sw <= 0:
        return float("nan"), float("nan"), float("nan")
    c = np.asarray(centre, dtype=float)
    X = P - c
    mX = (w @ X) / sw
    mQ = (w @ (Q - c)) / sw
    Xc = X - mX
    Qc = (Q - c) - mQ
    if linear:
        D = Qc - Xc  # centred displacements
        den = float(w @ (Xc[:, 0] ** 2 + Xc[:, 1] ** 2))
        if den <= 0:
            return float("nan"), float("nan"), float("nan")
        th = float(w @ (Xc[:, 0] * D[:, 1] - Xc[:, 1] * D[:, 0])) / den
        d_mean = mQ - mX
        tx = d_mean[0] + th * mX[1]
        ty = d_mean[1] - th * mX[0]
        return float(tx), float(ty), th
    s = float(w @ (Xc[:, 0] * Qc[:, 1] - Xc[:, 1] * Qc[:, 0]))
    cc = float(w @ (Xc[:, 0] * Qc[:, 0] + Xc[:, 1] * Qc[:, 1]))
    th = math.atan2(s, cc)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    t = mQ - R @ mX
    return float(t[0]), float(t[1]), th


def _apply(P: NDArray[np.float64], tx: float, ty: float, th: float, c: NDArray[np.float64]) -> NDArray[np.float64]:
    cs, sn = math.cos(th), math.sin(th)
    X = P - c
    return np.stack([cs * X[:, 0] - sn * X[:, 1], sn * X[:, 0] + cs * X[:, 1]], axis=-1) + c + [tx, ty]


def robust_rigid(p_ref: ArrayLike, p_raw: ArrayLike, centre: tuple[float, float], *,
                 inlier_px: float = 1.0, n_hypotheses: int = 64, irls_iters: int = 3,
                 seed: int = 0) -> tuple[tuple[float, float, float], NDArray[np.bool_]]:
    """Rigid motion robust to outliers: 2-point RANSAC, then Tukey IRLS on the consensus.

    Returns
    -------
    (tx, ty, theta), inliers : tuple, (N,) bool
        The motion as in :func:`solve_rigid` (NaN when fewer than 2 points) and the
        vectors within ``inlier_px`` of it.
    """
    P = np.asarray(p_ref, dtype=float).reshape(-1, 2)
    Q = np.asarray(p_raw, dtype=float).reshape(-1, 2)
    n = len(P)
    if n < 2:
        return (float("nan"),) * 3, np.zeros(n, bool)  # type: ignore[return-value]
    c = np.asarray(centre, dtype=float)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, n_hypotheses)
    j = (i + rng.integers(1, n, n_hypotheses)) % n
    # hypotheses: angle from the pair's direction change, translation from their midpoint
    a = P[j] - P[i]
    b = Q[j] - Q[i]
    th = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    cs, sn = np.cos(th), np.sin(th)
    pm = 0.5 * (P[i] + P[j]) - c
    qm = 0.5 * (Q[i] + Q[j]) - c
    tx = qm[:, 0] - (cs * pm[:, 0] - sn * pm[:, 1])
    ty = qm[:, 1] - (sn * pm[:, 0] + cs * pm[:, 1])
    X = P - c  # (n, 2)
    px = cs[:, None] * X[None, :, 0] - sn[:, None] * X[None, :, 1] + tx[:, None]
    py = sn[:, None] * X[None, :, 0] + cs[:, None] * X[None, :, 1] + ty[:, None]
    r2 = (px - (Q[None, :, 0] - c[0])) ** 2 + (py - (Q[None, :, 1] - c[1])) ** 2
    score = np.minimum(r2, inlier_px ** 2).sum(axis=1)  # MSAC cost
    best = int(np.argmin(score))
    inl = r2[best] < inlier_px ** 2
    if inl.sum() < 2:
        return (float("nan"),) * 3, inl  # type: ignore[return-value]
    est = solve_rigid(P[inl], Q[inl], centre)
    for _ in range(irls_iters):
        res = np.linalg.norm(_apply(P, *est, c) - Q, axis=1)
        u = res / (2.0 * inlier_px)
        w = np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
        if np.count_nonzero(w) < 2:
            break
        est = solve_rigid(P, Q, centre, w)
    res = np.linalg.norm(_apply(P, *est, c) - Q, axis=1)
    return est, res < inlier_px


#: Pyramid levels above the tracking level that Lucas-Kanade searches when it starts from the
#: previous frame's motion (0: the tracking level only): up to about ``win / 2 * (2^(L+1) - 1)``
#: px of change between frames at the tracking level.
PREDICTED_LEVELS = 1


class FlowEstimator(Estimator):
    """Sparse optical flow from the reference plus the robust eq. 10.3 fit.

    Parameters
    ----------
    centre : (float, float)
        Rotation centre (principal point), full-resolution pixels.
    level : int
        Pyramid level the features are tracked on (0 full size, 1 half, ...).
    max_features : int
        Features detected on the reference.
    inlier_px : float
        Consensus threshold (full-resolution pixels).
    min_inliers : int
        Fewer consistent vectors than this is a failed estimate.
    min_texture_snr : float
        Reference structure at or below which the sky is featureless.
    K : (3, 3) float64, optional
        Camera intrinsics: with them the vectors are fitted by a camera rotation
        (:func:`~saa.stabilise.rotation.robust_rotation`, ``Motion.R`` set); without,
        by the rigid eq. 10.3 motion.
    """

    name = "flow"

    def __init__(self, centre: tuple[float, float], *, level: int = 1, max_features: int = 150,
                 win_px: int = 15, inlier_px: float = 1.0, min_inliers: int = 12,
                 min_texture_snr: float = 2.0, K: NDArray[np.float64] | None = None) -> None:
        self.centre = centre
        self.K = None if K is None else np.asarray(K, dtype=np.float64)
        self.level = level
        self.max_features = max_features
        self.win_px = win_px
        self.inlier_px = inlier_px
        self.min_inliers = min_inliers
        self.min_texture_snr = min_texture_snr
        self.reset()

    def reset(self) -> None:
        self._pyr: list[NDArray[np.uint8]] | tuple[NDArray[np.uint8], ...] | None = None
        self._pts: NDArray[np.float32] | None = None
        self._P: NDArray[np.float64] = np.zeros((0, 2))   # the features, full-resolution pixels
        self._u: NDArray[np.float64] | None = None
        self._pred: NDArray[np.float32] | None = None
        self.texture = 0.0
        self.n_inliers = 0

    @property
    def has_reference(self) -> bool:
        return self._pts is not None

    def _small(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        out = image
        for _ in range(self.level):
            out = cv2.pyrDown(out)
        return out

    def set_reference(self, frame: Frame) -> bool:
        self.texture = texture_snr(frame.image)
        small = self._small(frame.image)
        h, w = small.shape
        mask = np.zeros_like(small)
        b = self.win_px
        mask[b:h - b, b:w - b] = 255
        pts = cv2.goodFeaturesToTrack(small, self.max_features, 0.02, max(4.0, min(h, w) / 25.0),
                                      mask=mask, blockSize=7)
        if pts is None or len(pts) < self.min_inliers:
            self._pts = np.zeros((0, 1, 2), np.float32)
        else:
            self._pts = pts.astype(np.float32)
        # cv2.pyrDown keeps the even pixels: small pixel x is full-resolution pixel 2^level x
        self._P = self._pts.reshape(-1, 2).astype(np.float64) * float(2 ** self.level)
        self._u = rays(self.K, self._P) if self.K is not None else None   # their rays, for the prediction
        _, pyr = cv2.buildOpticalFlowPyramid(small, (self.win_px, self.win_px), 3)
        self._pyr = pyr
        self._pred = None
        return True

    def _track(self, small: NDArray[np.uint8]) -> tuple[NDArray[np.float32] | None, NDArray[np.uint8]]:
        """Lucas-Kanade from the reference: started at the previous frame's fitted motion
        (two pyramid levels suffice for a frame's change of motion) when there is one, else
        from the reference positions through the whole pyramid."""
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.01)
        win = (self.win_px, self.win_px)
        assert self._pyr is not None and self._pts is not None
        if self._pred is not None:
            return cv2.calcOpticalFlowPyrLK(self._pyr[0], small, self._pts, self._pred.copy(), winSize=win,
                                            maxLevel=PREDICTED_LEVELS, criteria=crit,
                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)[:2]
        return cv2.calcOpticalFlowPyrLK(self._pyr[0], small, self._pts, None, winSize=win, maxLevel=3,
                                        criteria=crit)[:2]

    def measure(self, frame: Frame) -> Motion:
        if self._pts is None or self._pyr is None:
            return Motion()
        if len(self._pts) < self.min_inliers:
            self.n_inliers = 0
            return Motion(confidence=0.0, ok=False)
        small = self._small(frame.image)
        m = self._fit(*self._track(small))
        if not m.ok and self._pred is not None:  # the prediction misled: from the reference again
            self._pred = None
            m = self._fit(*self._track(small))
        self._pred = self._predict(m) if m.ok else None
        return m

    def _predict(self, m: Motion) -> NDArray[np.float32]:
        """The reference features moved by the fitted motion ``m`` (reduced-frame pixels)."""
        if m.R is not None and self._u is not None and self.K is not None:
            Q = project(self.K, self._u @ m.R.T)
        else:
            Q = _apply(self._P, m.tx, m.ty, m.theta, np.asarray(self.centre, dtype=np.float64))
        return (Q / float(2 ** self.level)).astype(np.float32).reshape(-1, 1, 2)

    def _fit(self, nxt: NDArray[np.float32] | None, st: NDArray[np.uint8]) -> Motion:
        """The robust rotation (or rigid) fit of the tracked features, and its confidence."""
        assert self._pts is not None
        if nxt is None:
            return Motion(confidence=0.0, ok=False)
        good = st.ravel() == 1
        P = self._P[good]
        Q = nxt.reshape(-1, 2)[good].astype(np.float64) * float(2 ** self.level)
        R = None
        if self.K is not None:
            R, inl = robust_rotation(P, Q, self.K, inlier_px=self.inlier_px)
            tx, ty, th = rigid_of_rotation(R, self.K) if R is not None else (float("nan"),) * 3
        else:
            (tx, ty, th), inl = robust_rigid(P, Q, self.centre, inlier_px=self.inlier_px)
        self.n_inliers = int(inl.sum())
        if not np.isfinite(tx) or self.n_inliers < self.min_inliers:
            return Motion(confidence=0.0, ok=False)
        frac = self.n_inliers / len(self._pts)
        tex_conf = texture_confidence(self.texture, self.min_texture_snr)
        count_conf = min(1.0, self.n_inliers / (3.0 * self.min_inliers))
        conf = count_conf * min(1.0, frac / 0.3) * tex_conf
        return Motion(tx, ty, th, conf, ok=bool(conf > 0.0), R=R)
