"""Camera-to-IMU calibration from textured frames (``saa calibrate-imu``).

The image gives the camera rotation between a reference frame ``j`` and frame
``k`` (optical flow, :func:`~saa.stabilise.rotation.robust_rotation`), as a
rotation vector ``b_k``; the IMU gives ``a_k(delta) = rotvec(R_cn(t_k + delta)
R_cn(t_j + delta)^T)`` with the attitude interpolated at the shifted times.
The model::

    b_k = A a_k(delta) + c (t_k - t_j)        (camera axes, A orthogonal)

is fitted for each ``delta`` (least squares for ``c``, then orthogonal
Procrustes for ``A``, twice) on a grid (``offset_range_s``,
``offset_step_s``), refined by a parabola through the best three; the
residual is weighted as the IMU check weighs it (:mod:`.monitor`: pixels at
the principal point, roll at the RMS radius). ``A`` (``U V^T`` of the SVD
of ``sum (b - c dt) a^T``, det -1 allowed: a reversed axis) is the mount
correction ``imu_mount``; it factors into a signed axis permutation and a
small boresight rotation (its angle is reported). ``imu_bias_rad_s = -c``
and ``imu_offset_s = delta``: the values :class:`~saa.stabilise.StabiliseConfig`
applies (``r = mount rotvec(R_imu) - bias (t_k - t_j)``, attitude at ``t + offset``).

References are re-based every ``lag`` frames so that each pair spans a few
frames of motion; pairs the flow cannot match (featureless sky) are skipped.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Frame
from ..core.geometry import R_BODY_FROM_CAM, ned_from_body
from .flow import FlowEstimator
from .monitor import name_axes
from .rotation import rotvec


@dataclass
class Calibration:
    """Result of :func:`calibrate` (angles in radians, camera axes)."""

    mount: NDArray[np.float64]
    offset_s: float
    bias_rad_s: NDArray[np.float64]
    rms_before_px: float
    rms_after_px: float
    n_pairs: int
    boresight_deg: float
    permutation: NDArray[np.float64]
    description: str
    curve: list[tuple[float, float]] = field(default_factory=list)

    def toml(self) -> str:
        """The ``[stabilise]`` config fragment the pipeline applies."""
        m = ", ".join(f"{v:.6f}" for v in self.mount.ravel())
        b = ", ".join(f"{v:.6g}" for v in self.bias_rad_s)
        return ("# saa calibrate-imu: camera-from-IMU mount, time offset and gyro bias\n"
                f"# residual {self.rms_before_px:.3f} px before, {self.rms_after_px:.3f} px after, "
                f"{self.n_pairs} frame pairs; {self.description}\n"
                "[stabilise]\n"
                f"imu_mount = [{m}]\n"
                f"imu_offset_s = {self.offset_s:.4f}\n"
                f"imu_bias_rad_s = [{b}]\n")


def _cam_from_ned(att: NDArray[np.float64]) -> NDArray[np.float64]:
    return R_BODY_FROM_CAM.T @ ned_from_body(*att).T


def image_pairs(frames: Iterable[Frame], camera: Camera, *, lag: int = 4, max_frames: int | None = None
                ) -> tuple[list[tuple[int, int, NDArray[np.float64]]], NDArray[np.float64], NDArray[np.float64]]:
    """Image rotations ``(j, k, b_k)`` of frame ``k`` against its reference ``j``, plus the
    times ``(N,)`` and IMU attitudes ``(N, 3)`` (NaN where missing) of every frame."""
    flow = FlowEstimator((camera.cx, camera.cy), K=camera.K)
    pairs: list[tuple[int, int, NDArray[np.float64]]] = []
    ts, atts = [], []
    ref = -1
    for i, f in enumerate(frames):
        if max_frames is not None and i >= max_frames:
            break
        ts.append(f.time_s)
        a = f.attitude
        atts.append([np.nan] * 3 if a is None else [a.roll, a.pitch, a.yaw])
        if ref < 0 or i - ref >= lag:
            flow.set_reference(f)
            ref = i
            continue
        m = flow.measure(f)
        if m.ok and m.R is not None:
            pairs.append((ref, i, rotvec(m.R)))
    return pairs, np.array(ts, float), np.array(atts, float).reshape(-1, 3)


def _fit(pairs: list[tuple[int, int, NDArray[np.float64]]], t: NDArray[np.float64], att: NDArray[np.float64],
         delta: float, W: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64], float]:
    ok = np.isfinite(att).all(axis=1)
    a_ = att[ok].copy()
    a_[:, 2] = np.unwrap(a_[:, 2])
    tt = t[ok]
    interp = np.stack([np.interp(t + delta, tt, a_[:, i]) for i in range(3)], axis=1)
    C = [_cam_from_ned(x) for x in interp]
    A_rows, B_rows = [], []
    for j, k, b in pairs:
        a = rotvec(C[k] @ C[j].T)
        A_rows.append(np.concatenate([a, [t[k] - t[j]]]))
        B_rows.append(b)
    X, Y = np.array(A_rows), np.array(B_rows)
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)  # Y = X coef: coef (4, 3), A free
    c = coef[3]
    dt = X[:, 3:]
    a = X[:, :3]
    for _ in range(2):  # orthogonal A (Procrustes, det -1 allowed), then c again
        U, _, Vt = np.linalg.svd((Y - dt * c).T @ a)
        A = U @ Vt
        c = (dt * (Y - a @ A.T)).sum(axis=0) / max(float(np.sum(dt ** 2)), 1e-300)
    res = (Y - a @ A.T - dt * c) * W
    base = (Y - a) * W
    return float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))), A, c, float(np.sqrt(np.mean(np.sum(base ** 2, axis=1))))


def calibrate(frames: Iterable[Frame], camera: Camera, *, lag: int = 4, offset_range_s: float = 0.25,
              offset_step_s: float = 0.01, max_frames: int | None = None) -> Calibration:
    """Estimate the mount, time offset and gyro bias (see the module docstring).

    Raises
    ------
    ValueError
        Fewer than 12 matched frame pairs with an attitude (too little texture or no IMU record).
    """
    pairs, t, att = image_pairs(frames, camera, lag=lag, max_frames=max_frames)
    have = np.isfinite(att).all(axis=1)
    pairs = [p for p in pairs if have[p[0]] and have[p[1]]]
    if len(pairs) < 12 or have.sum() < 4:
        raise ValueError(f"only {len(pairs)} textured frame pairs with an attitude (need 12)")
    rho = math.sqrt((camera.width ** 2 + camera.height ** 2) / 12.0)
    W = np.array([camera.fx, camera.fx, rho])
    grid = np.arange(-offset_range_s, offset_range_s + 1e-9, offset_step_s)
    curve = [(float(d), _fit(pairs, t, att, float(d), W)[0]) for d in grid]
    r = np.array([c[1] for c in curve])
    i = int(np.argmin(r))
    delta = float(grid[i])
    if 0 < i < len(grid) - 1:
        den = r[i - 1] - 2 * r[i] + r[i + 1]
        if den > 0:
            delta += float(np.clip(0.5 * (r[i - 1] - r[i + 1]) / den, -1, 1)) * offset_step_s
    rms, A, c, _ = _fit(pairs, t, att, delta, W)
    _, _, _, before = _fit(pairs, t, att, 0.0, W)
    U, _, Vt = np.linalg.svd(A)
    O = U @ Vt
    P = np.round(O)
    if not (np.all(np.abs(P).sum(axis=0) == 1) and np.all(np.abs(P).sum(axis=1) == 1)):
        P = np.eye(3)
    Bs = O @ P.T
    bore = math.degrees(math.acos(float(np.clip((np.trace(Bs) * np.linalg.det(Bs) - 1) / 2, -1, 1))))
    desc = name_axes(O) if not np.allclose(O, np.eye(3), atol=1e-3) else "mount as nominal"
    return Calibration(O, delta, -c, before, rms, len(pairs), bore, P, desc, curve)
