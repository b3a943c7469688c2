"""Frames and rotations shared by every stage.

Frames
------
- NED: local level frame, x north, y east, z down (metres).
- body: x forward (nose), y right (starboard wing), z down.
- cam: OpenCV camera frame, X right, Y down, Z along the optical axis.

Attitude is the aerospace Z-Y-X Euler sequence (yaw psi, pitch theta, roll phi):
``R_ned_from_body = Rz(psi) @ Ry(theta) @ Rx(phi)`` so that
``v_ned = R_ned_from_body @ v_body``.

The camera looks along the body x axis unless mounted otherwise:
``v_body = R_BODY_FROM_CAM @ v_cam`` with cam X -> body y, cam Y -> body z,
cam Z -> body x.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Fixed rotation taking camera-frame vectors to body-frame vectors (forward-looking camera).
R_BODY_FROM_CAM: NDArray[np.float64] = np.array(
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)


def rot_x(a: float) -> NDArray[np.float64]:
    """Rotation about x by ``a`` radians (right-handed, active)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> NDArray[np.float64]:
    """Rotation about y by ``a`` radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> NDArray[np.float64]:
    """Rotation about z by ``a`` radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ned_from_body(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """``R_ned_from_body`` for Z-Y-X Euler angles in radians.

    Examples
    --------
    >>> import numpy as np
    >>> R = ned_from_body(0.0, 0.0, np.pi / 2)   # heading east
    >>> np.round(R @ [1.0, 0.0, 0.0], 12)        # the nose points east
    array([0., 1., 0.])
    """
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def euler_from_matrix(R: ArrayLike) -> tuple[float, float, float]:
    """Inverse of :func:`ned_from_body`: (roll, pitch, yaw) in radians.

    Examples
    --------
    >>> [round(v, 6) for v in euler_from_matrix(ned_from_body(0.1, -0.2, 0.3))]
    [0.1, -0.2, 0.3]
    """
    R = np.asarray(R, dtype=float)
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def wrap_pi(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(a, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def body_from_cam(yaw_rad: float = 0.0, pitch_rad: float = 0.0) -> NDArray[np.float64]:
    """``R_body_from_cam`` of a camera mounted turned ``yaw_rad`` (positive right) and pitched
    up ``pitch_rad`` from the nose: ``Rz(yaw) @ Ry(pitch) @ R_BODY_FROM_CAM``.

    A line of sight at bearing ``b`` in that camera lies at bearing ``b + yaw`` in the body
    frame when the camera is not pitched (a yaw mount keeps the horizontal plane).

    Examples
    --------
    >>> import numpy as np
    >>> np.round(body_from_cam(np.pi / 2) @ [0.0, 0.0, 1.0], 12)   # optical axis: the right wing
    array([0., 1., 0.])
    """
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ R_BODY_FROM_CAM
