"""Small frozen records passed between stages (flight core).

Positions are ``xy`` (x right, y down, pixels). "Nothing detected" is N = 0,
never None. Angles are radians, rates rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _f64(a: ArrayLike, shape_tail: tuple[int, ...] = ()) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        arr = arr.reshape((0,) + shape_tail)
    return arr


@dataclass(frozen=True)
class Detections:
    """Declared detections of one frame.

    Attributes
    ----------
    xy : (N, 2) float64
        Positions in pixels (raw input frame once mapped back by the pipeline).
    score : (N,) float64
        Per-detection score (the filter's local evidence at the peak).
    statistic : float
        The frame's test statistic gamma_k (max over branches for a bank).
    branch : (N,) int64
        Filter branch that produced each detection (0 for single filters).
    amplitude : (N,) float64
        Contrast of the feature in the image at the detection (grey levels; NaN unknown).
    size_px : (N,) float64
        Apparent size (equivalent width of the half-contrast area, pixels; NaN unknown).
    """

    xy: NDArray[np.float64]
    score: NDArray[np.float64]
    statistic: float = float("nan")
    branch: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    amplitude: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    size_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "xy", _f64(self.xy, (2,)).reshape(-1, 2))
        object.__setattr__(self, "score", _f64(self.score).reshape(-1))
        n = len(self.score)
        br = np.asarray(self.branch, dtype=np.int64).reshape(-1)
        if br.size == 0 and n:
            br = np.zeros(n, np.int64)
        object.__setattr__(self, "branch", br)
        for name in ("amplitude", "size_px"):
            v = _f64(getattr(self, name)).reshape(-1)
            if v.size == 0 and n:
                v = np.full(n, np.nan)
            object.__setattr__(self, name, v)
        if not (len(self.xy) == n == len(self.branch) == len(self.amplitude) == len(self.size_px)):
            raise ValueError("Detections: xy, score, branch, amplitude and size_px must have the same length")

    def __len__(self) -> int:
        return len(self.score)

    @classmethod
    def empty(cls, statistic: float = float("nan")) -> "Detections":
        return cls(np.zeros((0, 2)), np.zeros(0), statistic)

    def with_xy(self, xy: ArrayLike) -> "Detections":
        """A copy with new positions (e.g. mapped back to raw frame coordinates)."""
        return Detections(np.asarray(xy, dtype=float), self.score, self.statistic, self.branch,
                          self.amplitude, self.size_px)

    def with_photometry(self, amplitude: ArrayLike, size_px: ArrayLike) -> "Detections":
        """A copy with measured contrast and size."""
        return Detections(self.xy, self.score, self.statistic, self.branch, amplitude, size_px)

    def select(self, keep: ArrayLike) -> "Detections":
        """The detections flagged (bool mask) or indexed by ``keep``, the statistic unchanged."""
        k = np.asarray(keep)
        return Detections(self.xy[k], self.score[k], self.statistic, self.branch[k], self.amplitude[k],
                          self.size_px[k])


@dataclass(frozen=True)
class Transform:
    """Image motion estimate: a map from raw-frame pixels to reference pixels.

    ``matrix`` is a (2, 3) affine map (``ref = M [x, y, 1]``) or a (3, 3)
    homography (``ref ~ H [x, y, 1]``, divided by the third coordinate): a
    distant scene seen by a camera that rotates by ``R`` moves by
    ``H = K R K^-1``, which no affine map matches at the corners of a wide lens.
    A failed estimate is data (``ok=False``), not an error.

    Attributes
    ----------
    matrix : (2, 3) or (3, 3) float64
        Raw -> reference (stabilised) map.
    ok : bool
        Whether the estimate is trusted.
    confidence : float
        0..1 confidence of the method that produced it.
    method : str
        'prc', 'flow', 'imu', 'none', or a combination such as 'flow+imu'.
    rebase : (2, 3) or (3, 3) float64 or None
        Set on frames where the reference frame was changed: maps old-reference
        pixels to new-reference pixels, so temporal filters can move their belief
        instead of restarting.
    reason : str
        Why this source was used (e.g. 'imu agrees', 'imu fault: sign error', 'featureless, imu
        unverified'); empty when there was no choice to make.
    """

    matrix: NDArray[np.float64] = field(default_factory=lambda: np.eye(2, 3))
    ok: bool = True
    confidence: float = 1.0
    method: str = "none"
    rebase: NDArray[np.float64] | None = None
    reason: str = ""

    @classmethod
    def identity(cls, method: str = "none") -> "Transform":
        return cls(np.eye(2, 3), True, 1.0, method)

    @property
    def homography(self) -> NDArray[np.float64]:
        """The raw -> reference map as a 3x3 matrix (an affine one gets the row [0, 0, 1])."""
        return as_homography(self.matrix)

    @property
    def inverse_matrix(self) -> NDArray[np.float64]:
        """Reference -> raw map, of the same shape as ``matrix``."""
        inv = np.linalg.inv(as_homography(self.matrix))
        return inv[:2] if np.shape(self.matrix) == (2, 3) else inv / inv[2, 2]

    def to_ref(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Raw-frame pixels ``(N, 2)`` to reference pixels."""
        return affine_points(self.matrix, xy)

    def to_raw(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Reference pixels ``(N, 2)`` to raw-frame pixels (exact inverse of :meth:`to_ref`)."""
        return affine_points(self.inverse_matrix, xy)

    @property
    def shift_xy(self) -> tuple[float, float]:
        """The translation part (dx, dy) of raw -> reference (at the pixel origin)."""
        H = self.homography
        return float(H[0, 2] / H[2, 2]), float(H[1, 2] / H[2, 2])


@dataclass(frozen=True)
class Track:
    """One live track at one frame (angles in the camera frame at this frame).

    Attributes
    ----------
    track_id : int
        Stable identifier (from 1).
    xy : (2,) float64
        Estimated position in raw-frame pixels.
    bearing, elevation : float
        Line-of-sight angles (rad), eq. 10.4.
    bearing_rate, elevation_rate : float
        Rates (rad/s) with the platform's own rotation removed when attitude is known.
    rate_std : (2,) float64
        One-sigma uncertainty of the two rates (rad/s).
    status : str
        'tentative', 'confirmed' or 'coasting'.
    hits, misses, age : int
        Frames with an associated detection, consecutive misses, frames since birth.
    score : float
        Last associated detection score (NaN when coasting).
    angle_std : (2,) float64
        One-sigma uncertainty of bearing and elevation (rad).
    amplitude, size_px : float
        Contrast (grey levels) and apparent size (px) of the last associated
        detection (:mod:`saa.detect.photometry`); NaN when coasting or unknown.
    """

    track_id: int
    xy: NDArray[np.float64]
    bearing: float
    elevation: float
    bearing_rate: float
    elevation_rate: float
    rate_std: NDArray[np.float64]
    status: str
    hits: int = 0
    misses: int = 0
    age: int = 0
    score: float = float("nan")
    angle_std: NDArray[np.float64] = field(default_factory=lambda: np.full(2, np.nan))
    amplitude: float = float("nan")
    size_px: float = float("nan")


@dataclass(frozen=True)
class Alert:
    """Collision-course assessment of one track at one frame.

    level is 'none', 'advisory' or 'warning'; ``reason`` says why in words.
    """

    track_id: int
    level: str
    reason: str
    los_rate: float = float("nan")
    los_rate_std: float = float("nan")
    looming: float = float("nan")
    ttc_s: float = float("nan")
    confidence: float = float("nan")


@dataclass(frozen=True)
class Command:
    """Avoidance command of one frame.

    ``heading_cmd_deg`` is the commanded heading change relative to the original
    course (positive right); ``active`` is False when there is no conflict.
    """

    active: bool = False
    heading_cmd_deg: float = 0.0
    climb_cmd_mps: float = 0.0
    track_id: int = -1
    gamma: float = 0.0
    waypoint_bearing_deg: float = float("nan")
    reason: str = ""


def as_homography(matrix: ArrayLike) -> NDArray[np.float64]:
    """A (2, 3) affine or (3, 3) homography as a new 3x3 matrix."""
    M = np.asarray(matrix, dtype=np.float64)
    if M.shape == (3, 3):
        return M.copy()
    if M.shape != (2, 3):
        raise ValueError(f"expected a (2, 3) affine or (3, 3) homography, got shape {M.shape}")
    return np.vstack([M, [0.0, 0.0, 1.0]])


def is_affine(matrix: ArrayLike) -> bool:
    """Whether a (2, 3) or (3, 3) map is affine (a 3x3 with last row proportional to [0, 0, 1])."""
    M = np.asarray(matrix, dtype=np.float64)
    return M.shape == (2, 3) or (M[2, 0] == 0.0 and M[2, 1] == 0.0)


def affine_points(matrix_2x3: ArrayLike, xy: ArrayLike) -> NDArray[np.float64]:
    """Points ``(N, 2)`` through a ``(2, 3)`` affine map or a ``(3, 3)`` homography.

    Affine: ``M [x, y, 1]^T``. Homography: ``q = H [x, y, 1]^T``, then ``(q_0, q_1) / q_2``.

    Examples
    --------
    >>> affine_points([[1, 0, 2], [0, 1, -1]], [[1.0, 1.0]])
    array([[3., 0.]])
    >>> affine_points([[2, 0, 0], [0, 2, 0], [0, 0, 2]], [[1.0, 1.0]])
    array([[1., 1.]])
    """
    M = np.asarray(matrix_2x3, dtype=np.float64)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    if M.shape == (3, 3):
        q = p @ M[:, :2].T + M[:, 2]
        return q[:, :2] / q[:, 2:3]
    M = M.reshape(2, 3)
    return p @ M[:, :2].T + M[:, 2]
