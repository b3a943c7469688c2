"""Inertial stabilisation, chapter section 10.4.2.3.

The IMU attitude (roll xi, pitch phi, yaw psi) of each frame, relative to the
attitude of the reference frame, gives the image motion directly: it works on
featureless blue sky, where the image methods cannot.

Chapter form (small rotations of a forward camera, focal length ``f`` in pixels)::

    rho_i,k = f tan(phi_k - phi_0)        vertical shift   (pitch up: scene moves down)
    rho_j,k = f tan(psi_k - psi_0)        horizontal shift (yaw right: scene moves left)
    image rotation by (xi_k - xi_0)       roll, about the principal point

Exact form used here. A distant point with direction ``d`` (NED) is seen at
``p ~ K R_cn(a) d`` with ``R_cn(a) = R_BODY_FROM_CAM^T R_ned_from_body(a)^T``
(:mod:`saa.core.geometry`), so the raw frame at attitude ``a_k`` maps to the
reference at attitude ``a_0`` by the homography::

    H_ref<-raw = K R_cn(a_0) R_cn(a_k)^T K^-1

The chapter's shifts are its first-order terms at the principal point. The
stage's :class:`~saa.core.types.Transform` is affine, so the homography is replaced
by the rigid motion (rotation + translation) that fits it in the least-squares
sense on a grid over the frame (the same solver as the optical-flow method).

Rotation model (:mod:`saa.stabilise.rotation`): the camera rotation reference
-> raw is ``R = R_cn(a_k) R_cn(a_0)^T`` itself; with a calibrated mount
(``mount``, 3x3 orthogonal, camera axes, from ``saa calibrate-imu``) and gyro
bias ``b`` (rad/s, camera axes) its rotation vector is corrected to
``r = mount rotvec(R) - b (t_k - t_0)``. ``mount`` may be improper (det -1): an
IMU axis whose sign is reversed.

Time alignment: the attitude is taken at ``t + offset_s`` (a configurable
IMU-to-camera offset) by linear interpolation of a log (``StateLog.at_time``),
or, when only per-frame attitudes are known, of the last frames (with
extrapolation for the newest frame).
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Attitude, Frame
from ..core.geometry import R_BODY_FROM_CAM, ned_from_body
from .base import Estimator, Motion, grid_points
from .rotation import rotation_from_rotvec, rotvec


class AttitudeLog(Protocol):
    """Anything with ``at_time(t) -> Attitude`` (e.g. :class:`saa.io.source.StateLog`)."""

    def at_time(self, t: float) -> Attitude: ...


def cam_from_ned(att: Attitude) -> NDArray[np.float64]:
    """``R_cn``: NED vectors to camera-frame vectors at attitude ``att``."""
    return R_BODY_FROM_CAM.T @ ned_from_body(att.roll, att.pitch, att.yaw).T


def homography_between(camera: Camera, att_from: Attitude, att_to: Attitude) -> NDArray[np.float64]:
    """3x3 homography taking pixels of a frame at ``att_from`` to pixels at ``att_to``.

    ``H = K R_cn(att_to) R_cn(att_from)^T K^-1`` (scene at infinity, pure rotation,
    undistorted pixels).
    """
    K = camera.K
    return K @ cam_from_ned(att_to) @ cam_from_ned(att_from).T @ np.linalg.inv(K)


def apply_homography(H: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Map ``(N, 2)`` pixels through a 3x3 homography."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    q = p @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def attitude_motion(camera: Camera, att: Attitude, ref_att: Attitude, *,
                    n_grid: int = 6) -> tuple[float, float, float]:
    """Rigid image motion (tx, ty, theta) reference -> raw for attitude ``att`` vs ``ref_att``.

    The least-squares rigid fit of ``H_raw<-ref`` on an ``n_grid`` x ``n_grid``
    grid; see the module docstring. Pure pitch by ``dphi`` gives
    ``ty = f tan(dphi)`` exactly, as in the chapter.
    """
    from .flow import solve_rigid  # one solver for both methods

    H = homography_between(camera, ref_att, att)
    g = grid_points(camera.width, camera.height, n_grid, 0.0)
    q = apply_homography(H, g)
    return solve_rigid(g, q, (camera.cx, camera.cy))


_GRID: dict[tuple[object, ...], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}


def rigid_fit(camera: Camera, R: NDArray[np.float64], *, n_grid: int = 6) -> tuple[float, float, float]:
    """Least-squares rigid motion (tx, ty, theta) reference -> raw of the camera rotation ``R``
    (``H_raw<-ref = K R K^-1`` on an ``n_grid`` x ``n_grid`` grid): the rigid model's input."""
    from .flow import solve_rigid  # one solver for both methods

    K = camera.K
    key = (camera.width, camera.height, n_grid, K.tobytes())
    if key not in _GRID:  # the grid and K^-1 of this camera, once
        if len(_GRID) > 16:
            _GRID.clear()
        _GRID[key] = (grid_points(camera.width, camera.height, n_grid, 0.0), np.linalg.inv(K))
    g, Kinv = _GRID[key]
    H = K @ R @ Kinv
    return solve_rigid(g, apply_homography(H, g), (camera.cx, camera.cy))


class IMUEstimator(Estimator):
    """Image motion from the platform attitude relative to the reference attitude.

    Parameters
    ----------
    camera : Camera
        The project's camera model (focal length, principal point).
    log : AttitudeLog or None
        Attitude log to interpolate at ``frame.time_s + offset_s``; without it the
        per-frame ``Frame.attitude`` is used.
    offset_s : float
        IMU time minus camera time of the same instant (s).
    mount : (3, 3) float64, optional
        Camera-from-IMU correction of rotation vectors (camera axes; identity by default).
    bias_rad_s : (3,) float64, optional
        Gyro bias (rad/s, camera axes) removed from the relative rotation.
    """

    name = "imu"

    def __init__(self, camera: Camera, *, log: AttitudeLog | None = None, offset_s: float = 0.0,
                 mount: NDArray[np.float64] | None = None, bias_rad_s: NDArray[np.float64] | None = None) -> None:
        self.camera = camera
        self.log = log
        self.offset_s = offset_s
        self.mount = np.eye(3) if mount is None else np.asarray(mount, dtype=np.float64).reshape(3, 3)
        self.bias = np.zeros(3) if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64).reshape(3)
        self._plain = bool(np.array_equal(self.mount, np.eye(3)) and not self.bias.any())
        self.reset()

    def reset(self) -> None:
        self._ref: Attitude | None = None
        self._ref_t = 0.0
        self._ref_C: NDArray[np.float64] | None = None
        self._hist: deque[tuple[float, Attitude]] = deque(maxlen=3)
        self._last_t: float | None = None

    @property
    def has_reference(self) -> bool:
        return self._ref is not None

    def attitude(self, frame: Frame) -> Attitude | None:
        """The attitude at the frame's exposure, time-aligned (None when unknown)."""
        t = frame.time_s + self.offset_s
        if self.log is not None:
            return self.log.at_time(t)
        if frame.attitude is None:
            return None
        if self._last_t != frame.time_s:
            self._hist.append((frame.time_s, frame.attitude))
            self._last_t = frame.time_s
        if self.offset_s == 0.0 or len(self._hist) < 2:
            return frame.attitude
        ts = np.array([h[0] for h in self._hist])
        ang = np.array([[h[1].roll, h[1].pitch, h[1].yaw] for h in self._hist])
        ang[:, 2] = np.unwrap(ang[:, 2])
        # linear through the two samples nearest t (extrapolates past the newest)
        j = int(np.clip(np.searchsorted(ts, frame.time_s + self.offset_s), 1, len(ts) - 1))
        a = (frame.time_s + self.offset_s - ts[j - 1]) / (ts[j] - ts[j - 1])
        v = ang[j - 1] + a * (ang[j] - ang[j - 1])
        return Attitude(float(v[0]), float(v[1]), float(v[2]))

    def set_reference(self, frame: Frame) -> bool:
        att = self.attitude(frame)
        if att is not None and not np.isfinite([att.roll, att.pitch, att.yaw]).all():
            att = None
        self._ref = att
        self._ref_t = frame.time_s
        self._ref_C = None if att is None else cam_from_ned(att)
        return att is not None

    def rotation(self, frame: Frame) -> NDArray[np.float64] | None:
        """Camera rotation reference -> raw (mount and bias corrected); None when unknown."""
        att = self.attitude(frame)
        if att is None or self._ref_C is None or not np.isfinite([att.roll, att.pitch, att.yaw]).all():
            return None
        R = cam_from_ned(att) @ self._ref_C.T
        if self._plain:
            return R
        r = self.mount @ rotvec(R)
        r = r - self.bias * (frame.time_s - self._ref_t)
        return rotation_from_rotvec(r)

    def measure(self, frame: Frame) -> Motion:
        R = self.rotation(frame)
        if R is None or self._ref is None:
            return Motion()
        tx, ty, th = rigid_fit(self.camera, R)
        return Motion(tx, ty, th, 1.0, True, R=R)
