"""The one camera model of the project (chapter section 10.3.2 and eq. 10.4).

Pixels: x to the right, y down, (0, 0) the centre of the top-left pixel, so the
image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.

Projection (pinhole, eq. 10.1 with the principal point and OpenCV distortion)::

    u = fx * X / Z + cx,    v = fy * Y / Z + cy        (camera frame X right, Y down, Z forward)

Line of sight (eq. 10.4 with the principal point, undistorted coordinates)::

    bearing    lambda = atan((u - cx) / fx)     positive to the right
    elevation  delta  = atan(-(v - cy) / fy)    positive up

so ``lambda`` is the angle of the projection of the line of sight onto the X-Z
plane with the optical axis, and ``delta`` that of its projection onto the Y-Z
plane, as the chapter defines them. A camera built from the horizontal field of
view has ``fx = fy = (W / 2) / tan(hfov / 2)`` and the principal point at the
image centre ``((W - 1) / 2, (H - 1) / 2)``: the left and right image edges are
at bearings of exactly ``-hfov/2`` and ``+hfov/2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError
from .validate import check_choice, check_range, note_allowed

#: The chapter's two lenses: (hfov_deg, vfov_deg) nominal.
LENSES: dict[str, tuple[float, float]] = {"wide51": (51.0, 40.0), "narrow17": (17.0, 13.0)}


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with optional OpenCV distortion.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel-centre convention).
    dist : tuple of float
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3...]); empty for none.

    Examples
    --------
    >>> cam = Camera.from_hfov(51.0, 1024, 768)
    >>> lam, dl = cam.pixel_to_los([cam.cx], [cam.cy])
    >>> abs(float(lam[0])), abs(float(dl[0]))
    (0.0, 0.0)
    >>> round(math.degrees(cam.pixel_to_los([-0.5], [cam.cy])[0][0]), 9)
    -25.5
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        check_range("camera.width", self.width, 1, None, integer=True)
        check_range("camera.height", self.height, 1, None, integer=True)
        check_range("camera.fx", self.fx, 0, None, lo_open=True)
        check_range("camera.fy", self.fy, 0, None, lo_open=True)
        dist = tuple(float(d) for d in self.dist)
        for name, v in (("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)) + tuple(
                (f"dist[{i}]", d) for i, d in enumerate(dist)):
            if not math.isfinite(v):
                raise ConfigError(f"camera.{name}: must be a finite number, got {v}")
        object.__setattr__(self, "dist", dist)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_hfov(cls, hfov_deg: float, width: int, height: int) -> "Camera":
        """Square pixels, centred principal point, focal length from the horizontal FOV."""
        check_range("hfov_deg", hfov_deg, 0, 180, lo_open=True, hi_open=True)
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> NDArray[np.float64]:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view (edge to edge, undistorted)."""
        return math.degrees(math.atan((self.cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - self.cx) / self.fx))

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view (edge to edge, undistorted)."""
        return math.degrees(math.atan((self.cy + 0.5) / self.fy) + math.atan((self.height - 0.5 - self.cy) / self.fy))

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width), numpy order."""
        return (self.height, self.width)

    # ------------------------------------------------------------------ mappings
    def undistort_points(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixel coordinates to normalised undistorted image coordinates (X/Z, Y/Z)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if not self.dist or not any(self.dist):
            return (x - self.cx) / self.fx, (y - self.cy) / self.fy
        pts = np.stack([x.ravel(), y.ravel()], axis=-1).reshape(-1, 1, 2)
        und = cv2.undistortPoints(
            pts, self.K, np.asarray(self.dist), R=None, P=None, criteria=
            (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
        ).reshape(-1, 2)
        return und[:, 0].reshape(x.shape), und[:, 1].reshape(y.shape)

    def distort_points(self, xn: ArrayLike, yn: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Normalised undistorted coordinates (X/Z, Y/Z) to pixel coordinates."""
        xn = np.asarray(xn, dtype=float)
        yn = np.asarray(yn, dtype=float)
        if not self.dist or not any(self.dist):
            return self.fx * xn + self.cx, self.fy * yn + self.cy
        obj = np.stack([xn.ravel(), yn.ravel(), np.ones(xn.size)], axis=-1).reshape(-1, 1, 3)
        img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, np.asarray(self.dist))
        img = img.reshape(-1, 2)
        return img[:, 0].reshape(xn.shape), img[:, 1].reshape(yn.shape)

    def pixel_to_los(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixel to (bearing, elevation) in radians, eq. 10.4."""
        xn, yn = self.undistort_points(x, y)
        return np.arctan(xn), np.arctan(-yn)

    def los_to_pixel(self, bearing: ArrayLike, elevation: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(bearing, elevation) in radians to pixel coordinates: inverse of eq. 10.4."""
        xn = np.tan(np.asarray(bearing, dtype=float))
        yn = -np.tan(np.asarray(elevation, dtype=float))
        return self.distort_points(xn, yn)

    def project(self, points_cam: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Project ``(N, 3)`` camera-frame points (metres) to pixels.

        Returns
        -------
        x, y : (N,) float64
            Pixel coordinates (NaN behind the camera).
        visible : (N,) bool
            In front of the camera and inside the image.
        """
        p = np.atleast_2d(np.asarray(points_cam, dtype=float))
        z = p[:, 2]
        front = z > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.where(front, p[:, 0] / z, np.nan)
            yn = np.where(front, p[:, 1] / z, np.nan)
        x, y = self.distort_points(xn, yn)
        visible = front & self.contains(x, y)
        return x, y, visible

    def los_vector(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Unit line-of-sight vectors ``(N, 3)`` in the camera frame for pixels."""
        xn, yn = self.undistort_points(x, y)
        v = np.stack([np.ravel(xn), np.ravel(yn), np.ones(np.size(xn))], axis=-1)
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    def contains(self, x: ArrayLike, y: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """True where pixel coordinates lie inside the image (less a margin)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        with np.errstate(invalid="ignore"):
            return (
                (x >= -0.5 + margin_px) & (x <= self.width - 0.5 - margin_px)
                & (y >= -0.5 + margin_px) & (y <= self.height - 0.5 - margin_px)
            )

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly description (for meta.json and run.json)."""
        return {
            "width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
            "cx": self.cx, "cy": self.cy, "dist": list(self.dist), "hfov_deg": self.hfov_deg,
        }

    @classmethod
    def from_meta(cls, meta: dict[str, object], width: int, height: int, hfov_deg: float | None = None) -> "Camera":
        """From a flight's ``meta.json``: full intrinsics when given, else ``hfov_deg``.

        ``hfov_deg`` (the command-line override) wins over the file.
        """
        cam = meta.get("camera") if isinstance(meta.get("camera"), dict) else None
        if hfov_deg is None and cam and "fx" in cam:
            return cls(width, height, float(cam["fx"]), float(cam["fy"]), float(cam["cx"]),  # type: ignore[arg-type]
                       float(cam["cy"]), tuple(cam.get("dist", ())))  # type: ignore[arg-type]
        h = hfov_deg if hfov_deg is not None else meta.get("hfov_deg", 51.0)
        return cls.from_hfov(float(h), width, height)  # type: ignore[arg-type]


@dataclass(frozen=True)
class CameraConfig:
    """Which camera model to build.

    Attributes
    ----------
    lens : str
        ``""`` (use the source's meta.json, else 51 deg), ``"wide51"`` or ``"narrow17"``.
    hfov_deg : float
        Horizontal field of view; 0 = from ``lens`` / meta.json. Wins over ``lens``.
    """

    lens: str = ""
    hfov_deg: float = 0.0

    def __post_init__(self) -> None:
        check_choice("lens", self.lens, ("",) + tuple(LENSES))
        if self.hfov_deg != 0.0:
            check_range("hfov_deg", self.hfov_deg, 0, 180, lo_open=True, hi_open=True)
        else:
            note_allowed("hfov_deg", "0, or in (0, 180)")

    def resolve_hfov(self) -> float | None:
        """The field of view this config forces, or None to defer to the source."""
        if self.hfov_deg:
            return float(self.hfov_deg)
        if self.lens:
            return LENSES[self.lens][0]
        return None
