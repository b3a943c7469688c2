"""Line-of-sight parameterisations used by the tracker (flight core).

Two tracking frames, chosen per flight:

- ``level`` (attitude known): the angles are the azimuth ``a`` and elevation
  ``e`` of the line-of-sight unit vector in the local level NED frame, so the
  platform's own rotation is removed::

      u_ned = [cos e cos a, cos e sin a, -sin e]          (a from north towards east, e up)
      u_cam = R_cam_from_ned @ u_ned,   R_cam_from_ned = (ned_from_body(roll, pitch, yaw) @ R_BODY_FROM_CAM)^T

- ``camera`` (no attitude): the angles are the camera bearing and elevation of
  eq. 10.4 themselves, ``u_cam ~ [tan a, -tan e, 1]``.

In both cases the measurement is the raw-frame pixel of the target, predicted
through the one camera model (:class:`saa.core.camera.Camera`, distortion included)::

      h(a, e) = distort(u_cam,x / u_cam,z, u_cam,y / u_cam,z)

which is the nonlinear measurement function of the extended Kalman filter.
The reported camera angles follow eq. 10.4 on the estimated line of sight,
``bearing = atan(u_x / u_z)``, ``elevation = atan(-u_y / u_z)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Attitude
from ..core.geometry import R_BODY_FROM_CAM, ned_from_body, wrap_pi


def ned_from_cam(attitude: Attitude | None) -> NDArray[np.float64] | None:
    """``R_ned_from_cam`` for an attitude (None when there is no attitude)."""
    if attitude is None:
        return None
    return ned_from_body(attitude.roll, attitude.pitch, attitude.yaw) @ R_BODY_FROM_CAM


def angles_to_cam(a: NDArray[np.float64], e: NDArray[np.float64],
                  r_ned_from_cam: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Tracking-frame angles ``(...,)`` to camera-frame direction vectors ``(..., 3)``.

    In the ``camera`` frame (``r_ned_from_cam`` None) the vector is ``[tan a, -tan e, 1]``
    (not unit length); in the ``level`` frame it is a unit vector.
    """
    a = np.asarray(a, dtype=float)
    e = np.asarray(e, dtype=float)
    if r_ned_from_cam is None:
        return np.stack([np.tan(a), -np.tan(e), np.ones_like(a)], axis=-1)
    ce = np.cos(e)
    u_ned = np.stack([ce * np.cos(a), ce * np.sin(a), -np.sin(e)], axis=-1)
    return u_ned @ r_ned_from_cam  # (R^T u) row-wise == u @ R


def cam_to_pixels(camera: Camera, u_cam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Camera-frame directions ``(N, 3)`` to raw pixels ``(N, 2)``; NaN behind the camera."""
    u = np.asarray(u_cam, dtype=float).reshape(-1, 3)
    out = np.full((len(u), 2), np.nan)
    front = u[:, 2] > 1e-9
    if np.any(front):
        x, y = camera.distort_points(u[front, 0] / u[front, 2], u[front, 1] / u[front, 2])
        out[front, 0] = x
        out[front, 1] = y
    return out


def cam_to_los(u_cam: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera-frame directions ``(N, 3)`` to (bearing, elevation) of eq. 10.4 (NaN behind)."""
    u = np.asarray(u_cam, dtype=float).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        front = u[:, 2] > 1e-9
        lam = np.where(front, np.arctan(u[:, 0] / u[:, 2]), np.nan)
        dl = np.where(front, np.arctan(-u[:, 1] / u[:, 2]), np.nan)
    return lam, dl


def pixels_to_angles(camera: Camera, xy: NDArray[np.float64],
                     r_ned_from_cam: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Raw pixels ``(N, 2)`` to tracking-frame angles ``(N, 2)`` (inverse of :func:`cam_to_pixels`)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return np.zeros((0, 2))
    if r_ned_from_cam is None:
        lam, dl = camera.pixel_to_los(xy[:, 0], xy[:, 1])
        return np.stack([lam, dl], axis=-1)
    u_ned = camera.los_vector(xy[:, 0], xy[:, 1]) @ r_ned_from_cam.T
    a = np.arctan2(u_ned[:, 1], u_ned[:, 0])
    e = np.arctan2(-u_ned[:, 2], np.hypot(u_ned[:, 0], u_ned[:, 1]))
    return np.stack([a, e], axis=-1)


def boresight_azimuth(r_ned_from_cam: NDArray[np.float64] | None) -> float:
    """Azimuth of the optical axis in the level frame (0 in the camera frame)."""
    if r_ned_from_cam is None:
        return 0.0
    z = r_ned_from_cam[:, 2]
    return float(np.arctan2(z[1], z[0]))


def wrap_near(a: NDArray[np.float64], ref: float) -> NDArray[np.float64]:
    """Angles ``a`` shifted by multiples of 2 pi to lie within pi of ``ref``."""
    return ref + wrap_pi(np.asarray(a, dtype=float) - ref)
