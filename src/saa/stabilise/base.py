"""The stabilise stage's role (:class:`StabiliserProtocol`), the interface of its motion
estimators (:class:`Estimator`) and the small geometry every method shares.

Motion model
------------
Every method estimates a *rigid* image motion between the reference frame and
the raw frame: a rotation ``theta`` about the centre ``c = (cx, cy)`` (the
principal point) and a translation ``t = (tx, ty)``, pixels, ``x`` right and
``y`` down::

    p_raw = R(theta) (p_ref - c) + c + t,      R(theta) = [[cos, -sin], [sin, cos]]

so a positive ``theta`` turns the scene clockwise on the screen (y is down).
The stage reports the inverse, raw -> reference, as the 2x3 matrix of
:class:`saa.core.types.Transform`::

    p_ref = R(-theta) (p_raw - c - t) + c

An :class:`Estimator` compares each frame with a reference it keeps and
returns such a :class:`~saa.core.types.Transform`; a failed estimate is data
(``ok=False``), never an exception.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.frame import Frame


@dataclass(frozen=True)
class Motion:
    """Rigid image motion reference -> raw (see the module docstring).

    Attributes
    ----------
    tx, ty : float
        Translation of the scene in the raw frame relative to the reference (px).
    theta : float
        Rotation of the scene about ``centre`` (rad, clockwise on screen).
    confidence : float
        0..1, the method's own trust in the estimate.
    ok : bool
        Whether the method produced a usable estimate at all.
    R : (3, 3) float64 or None
        The camera rotation reference -> raw (rays ``v = R u``,
        :mod:`saa.stabilise.rotation`) where the method estimates one.
    """

    tx: float = 0.0
    ty: float = 0.0
    theta: float = 0.0
    confidence: float = 0.0
    ok: bool = False
    R: NDArray[np.float64] | None = None


def rigid_ref_to_raw(tx: float, ty: float, theta: float, centre: tuple[float, float]) -> NDArray[np.float64]:
    """2x3 affine ``p_raw = R(theta)(p_ref - c) + c + t``."""
    c, s = math.cos(theta), math.sin(theta)
    cx, cy = centre
    R = np.array([[c, -s], [s, c]])
    off = np.array([cx, cy]) + np.array([tx, ty]) - R @ np.array([cx, cy])
    return np.hstack([R, off[:, None]])


def rigid_raw_to_ref(tx: float, ty: float, theta: float, centre: tuple[float, float]) -> NDArray[np.float64]:
    """2x3 affine raw -> reference, the exact inverse of :func:`rigid_ref_to_raw`.

    Examples
    --------
    >>> M = rigid_raw_to_ref(2.0, -1.0, 0.0, (10.0, 10.0))
    >>> M @ [12.0, 9.0, 1.0]
    array([10., 10.])
    """
    c, s = math.cos(theta), math.sin(theta)
    cx, cy = centre
    Rt = np.array([[c, s], [-s, c]])
    off = np.array([cx, cy]) - Rt @ (np.array([cx, cy]) + np.array([tx, ty]))
    return np.hstack([Rt, off[:, None]])


def motion_from_raw_to_ref(M: ArrayLike, centre: tuple[float, float]) -> tuple[float, float, float]:
    """(tx, ty, theta) of the rigid motion closest to a raw -> reference affine ``M``."""
    M = np.asarray(M, dtype=float)
    A = np.linalg.inv(np.vstack([M, [0.0, 0.0, 1.0]]))[:2]  # ref -> raw
    theta = math.atan2(A[1, 0] - A[0, 1], A[0, 0] + A[1, 1])
    c = np.asarray(centre, dtype=float)
    t = A[:, :2] @ c + A[:, 2] - c
    return float(t[0]), float(t[1]), theta


def compose(A: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
    """2x3 affine of ``A after B`` (apply B first)."""
    A3 = np.vstack([np.asarray(A, float), [0.0, 0.0, 1.0]])
    B3 = np.vstack([np.asarray(B, float), [0.0, 0.0, 1.0]])
    return (A3 @ B3)[:2]


def invert(A: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a 2x3 affine."""
    return np.linalg.inv(np.vstack([np.asarray(A, float), [0.0, 0.0, 1.0]]))[:2]


def warp_to_reference(image: NDArray[np.uint8], matrix: ArrayLike) -> NDArray[np.uint8]:
    """Warp a raw frame into reference coordinates (bilinear, border replicated).

    ``out(M p) = image(p)`` for the raw -> reference map ``M``, a (2, 3) affine
    (:func:`cv2.warpAffine`) or a (3, 3) homography (:func:`cv2.warpPerspective`;
    OpenCV's forward convention). A pure identity returns a copy.
    """
    M = np.asarray(matrix, dtype=np.float64)
    h, w = image.shape[:2]
    if M.shape == (3, 3):
        if np.array_equal(M, np.eye(3)):
            return image.copy()
        A = affine_within(M, w, h)
        if A is None:
            return cv2.warpPerspective(image, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        M = A
    if np.array_equal(M, np.eye(2, 3)):
        return image.copy()
    return cv2.warpAffine(image, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def affine_within(H: NDArray[np.float64], width: int, height: int, tol_px: float = 0.01
                  ) -> NDArray[np.float64] | None:
    """The affine map through ``H``'s images of three frame corners when it stays within
    ``tol_px`` of ``H`` at the fourth corner, the centre and the edge midpoints (the fast,
    exact-enough warp: :func:`cv2.warpAffine`), else None.

    The perspective part of ``H = K R^T K^-1`` bends the map by about
    ``f a (r / f)^2`` over radius ``r`` for a turn ``a``; it vanishes for a pure roll.
    """
    x1, y1 = width - 1.0, height - 1.0
    src = np.array([[0, 0], [x1, 0], [0, y1], [x1, y1], [x1 / 2, y1 / 2], [x1 / 2, 0], [0, y1 / 2],
                    [x1, y1 / 2], [x1 / 2, y1]])
    q = src @ H[:, :2].T + H[:, 2]
    dst = q[:, :2] / q[:, 2:3]
    A = np.linalg.solve(np.hstack([src[:3], np.ones((3, 1))]), dst[:3]).T  # (2, 3) through three corners
    err = src[3:] @ A[:, :2].T + A[:, 2] - dst[3:]
    return A if float(np.abs(err).max()) <= tol_px else None


def grid_points(width: int, height: int, n: int = 8, margin_frac: float = 0.05) -> NDArray[np.float64]:
    """An ``n x n`` grid of pixel positions ``(n*n, 2)`` covering the image (for residuals)."""
    xs = np.linspace(margin_frac * (width - 1), (1 - margin_frac) * (width - 1), n)
    ys = np.linspace(margin_frac * (height - 1), (1 - margin_frac) * (height - 1), n)
    X, Y = np.meshgrid(xs, ys)
    return np.stack([X.ravel(), Y.ravel()], axis=-1)


class Estimator(abc.ABC):
    """One motion-estimation method: a reference it keeps, and frames compared to it.

    Subclasses implement :meth:`set_reference` and :meth:`measure`; both take
    the whole :class:`~saa.core.frame.Frame` so a method may use the image, the
    attitude or the time. ``measure`` returns a :class:`Motion` (reference ->
    raw) and never raises for a bad estimate.
    """

    #: Short name used in :attr:`saa.core.types.Transform.method`.
    name: str = "base"

    @abc.abstractmethod
    def set_reference(self, frame: Frame) -> bool:
        """Make ``frame`` the reference; False when it cannot serve as one."""

    @abc.abstractmethod
    def measure(self, frame: Frame) -> Motion:
        """Motion of ``frame`` relative to the reference."""

    def reset(self) -> None:
        """Forget the reference."""

    @property
    @abc.abstractmethod
    def has_reference(self) -> bool:
        """Whether a reference is set."""


@runtime_checkable
class StabiliserProtocol(Protocol):
    """The role of a stabiliser: ``step(frame) -> (image, transform)``; ``reset()``.

    ``image`` is the frame warped into the reference (uint8, the camera's shape) and
    ``transform`` its raw -> reference :class:`~saa.core.types.Transform`, whose ``rebase``
    is set on a frame that became the new reference (old -> new reference pixels). A frame
    that cannot be matched is data (``ok=False``), never an exception; a frame of the wrong
    size or type raises ValueError. ``reset()``: the next frame becomes the reference.
    """

    def step(self, frame: Frame) -> tuple[NDArray[np.uint8], Transform]:
        """The stabilised image and its transform."""
        ...

    def reset(self) -> None:
        """Forget the reference."""
        ...


# ---------------------------------------------------------------------- texture
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)
_BAND_GAIN: dict[tuple[float, float], float] = {}


def noise_sigma(image: NDArray[np.generic]) -> float:
    """Standard deviation of white sensor noise in ``image`` (grey levels).

    Notes
    -----
    Immerkaer's estimator: with the 3x3 Laplacian-difference mask ``N``,
    ``sigma = sqrt(pi / 2) / (6 (W - 2)(H - 2)) * sum |I * N|``. Smooth sky
    and clouds contribute little to ``I * N``, so it measures the noise.

    References
    ----------
    J. Immerkaer, "Fast noise variance estimation", CVIU 64(2), 1996.
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape
    if h < 3 or w < 3:
        return 0.0
    r = cv2.filter2D(img, cv2.CV_32F, _IMMERKAER, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    return float(math.sqrt(math.pi / 2.0) * np.abs(r).sum(dtype=np.float64) / (6.0 * (w - 2) * (h - 2)))


def _band(img: NDArray[np.float32], s1: float, s2: float) -> NDArray[np.float32]:
    return cv2.GaussianBlur(img, (0, 0), s1) - cv2.GaussianBlur(img, (0, 0), s2)


def texture_confidence(texture: float, min_snr: float) -> float:
    """Confidence (0..1) an image method may place in a reference of :func:`texture_snr`
    ``texture``: 0 at or below ``min_snr`` (featureless), rising linearly to 1 at ``3 min_snr``;
    1 whatever the texture when ``min_snr`` is 0.

    >>> texture_confidence(1.0, 2.0), texture_confidence(4.0, 2.0), texture_confidence(30.0, 2.0)
    (0.0, 0.5, 1.0)
    """
    return min(1.0, max(0.0, (texture - min_snr) / (2.0 * min_snr))) if min_snr > 0 else 1.0


def texture_snr(image: NDArray[np.generic], *, scale: int = 4, sigma_fine_px: float = 1.0,
                sigma_coarse_px: float = 6.0) -> float:
    """How much trackable structure a frame holds, in units of its own noise.

    The frame is reduced ``scale`` times (area average; less for frames under
    256 px), its least-squares plane removed, band-passed by a difference of
    Gaussians (``sigma_fine_px``, ``sigma_coarse_px`` on the reduced grid, so
    smooth gradients and vignetting vanish), and the RMS of the band is
    divided by the RMS that white noise of the measured :func:`noise_sigma` would
    leave there. About 1 on featureless blue sky; tens with clouds or a horizon.
    """
    img = np.asarray(image)
    h, w = img.shape
    scale = max(1, min(scale, min(h, w) // 64))  # small frames: less reduction
    sw, sh = max(8, w // scale), max(8, h // scale)
    small = cv2.resize(img.astype(np.float32), (sw, sh), interpolation=cv2.INTER_AREA)
    # remove the least-squares plane (sky gradient) so that the borders leave no edges
    yy, xx = np.mgrid[0:sh, 0:sw].astype(np.float32)
    xx -= xx.mean()
    yy -= yy.mean()
    small = small - small.mean() - xx * (float((xx * small).sum()) / float((xx * xx).sum())) \
        - yy * (float((yy * small).sum()) / float((yy * yy).sum()))
    band = _band(small, sigma_fine_px, sigma_coarse_px)
    m = int(3 * sigma_coarse_px)
    core = band[m:-m, m:-m] if (sh > 2 * m + 4 and sw > 2 * m + 4) else band
    rms = float(np.sqrt(np.mean(core.astype(np.float64) ** 2)))
    key = (sigma_fine_px, sigma_coarse_px)
    if key not in _BAND_GAIN:  # RMS gain of the band-pass for unit white noise (fixed seed)
        z = np.random.default_rng(0).standard_normal((256, 256)).astype(np.float32)
        _BAND_GAIN[key] = float(np.sqrt(np.mean(_band(z, *key)[32:-32, 32:-32] ** 2)))
    sig = max(noise_sigma(img), 0.3) * math.sqrt((w / sw) * (h / sh)) ** -1
    return rms / (sig * _BAND_GAIN[key])
