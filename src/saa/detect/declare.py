"""Declaration gate for real scenes: a declared point must look like a target in the image.

On real footage the temporal filter's belief often settles on a persistent *scene structure*
(a lamp or mast head, a tree top, a cloud edge) rather than on the target. A structure differs
from a target in the image, not in time: a target is a small blob with sky on every side, a
structure's tip continues into the structure. The gate measures every candidate peak of a
declared frame in the image and declares only those that pass, best first; rejected structures
are zeroed in the filter's input for a while (:meth:`DeclarationGate.suppress`) so the belief
moves on. Measured evidence for each test and default: ``docs/evaluation.md``.

**Measurement** (:func:`peak_isolation`), in a ``w x w`` window with border ring ``R``:
background plane ``b = a0 + a1 x + a2 y`` fitted to ``R`` by least squares, ``r = I - b``;
noise ``sigma = 1.4826 median(|r_R - median r_R|)``; polarity ``s = sign(mean r)`` over the
``5 x 5`` centre, contrast ``c = s r``, amplitude ``A = max c`` there; ring excess
``E = max_R |r|``; extent: whether the 8-connected component of ``c >= max(f_ext A, 1)`` holding
the centre reaches the border. Line support ``L`` (:func:`line_support`): on each of 32 rays,
``|c|`` sampled at radii ``r_in .. w/2`` (each sample the largest of three across the ray), the
ray's 10th percentile; ``L`` is the largest. Softness (:func:`peak_softness`): the component's
area ``n`` and edge steepness ``G = max |grad c|`` (3 x 3 Sobel / 8) over it grown by one pixel.

**Test.** Declared when ``A >= a_min``, ``A >= k sigma``, ``E < f_ring A``, the component stays
inside, not ``L >= max(f_line A, k_line sigma)`` (the head of a thin pole or mast, which the codec
blurs under ``f_ring``) and not ``n >= n_soft and G < g_soft A`` (a soft blob: a cloud puff, the
daytime moon). Peaks that pass the first two tests and fail another are *structures*. For a
Gaussian blob of standard deviation ``s``, ``n = 2 pi ln(1/f_ext) s^2 = 8.7 s^2`` and
``G = e^(-1/2) A / s``, so ``n_soft = 40`` px, ``g_soft = 0.35`` reject blobs wider than
``s`` of about 2 px; unresolved targets have a small footprint and are never tested.

**Two images** (``raw_frame``): the stabilised frame is a bilinear warp of the decoded one, which
hides some masts and shows others, so each candidate is measured at ``p`` and at ``T^-1 p`` in the
decoded frame, declared only if it passes in both, a structure if either says so.
**Relative contrast** (``f_c``): passing peaks with ``A < f_c max A`` are dropped before the
relative-score rule, so a static faint speck the posterior prefers does not hide the target.

Limits: a target within ``w/2`` of a structure of comparable contrast (a tree line, a cloud
edge) is not declared; a target larger than about ``w/2`` reads as a structure; a second target
under ``f_c`` of the strongest one's contrast in the same frame is not declared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import ConfigError
from ..tbd.base import TBDOutput
from ..tbd.local import LocalTBDOutput
from .base import DetectorProtocol
from ..core.types import Detections, Transform, affine_points
from ..core.validate import check_range

__all__ = ["DeclarationGate", "DeclareConfig", "SIGHTING_GAP_FRAMES", "line_support", "peak_isolation",
           "peak_softness"]

#: Directions of the rays of :func:`line_support`.
LINE_RAYS = 32

#: Most frames between two sightings of one structure (:meth:`DeclarationGate._remember`).
SIGHTING_GAP_FRAMES = 5


@dataclass(frozen=True)
class DeclareConfig:
    """Settings of the declaration gate (module docstring); off by default.

    Attributes
    ----------
    enabled : bool
        Apply the gate (the compressed-video profile turns it on).
    window_px : int
        Odd side ``w`` of the measurement window (px).
    min_contrast_grey : float
        ``a_min``: least amplitude (grey levels).
    min_snr : float
        ``k``: least amplitude in units of the ring's noise.
    ring_fraction : float
        ``f_ring``: the ring's strongest feature must be below this fraction of ``A``.
    extent_fraction : float
        ``f_ext``: level of the connected-extent test, as a fraction of ``A``.
    n_candidates : int
        Candidate peaks tested per declared frame (best first).
    suppress_frames : int
        Frames for which a rejected structure is removed from the filter's input (0: never).
    suppress_px : int
        Half-side of the square removed around a structure (px).
    suppress_after : int
        Sightings of a structure in place (within ``suppress_px``, at most
        :data:`SIGHTING_GAP_FRAMES` apart) before it is removed.
    line_fraction : float
        ``f_line``: a ray level ``L`` of this fraction of ``A`` (and ``k_line sigma``) is a
        line (a mast or pole under the peak); 0 switches the line test off.
    line_snr : float
        ``k_line``: least ray level in units of the ring's noise.
    line_inner_px : int
        ``r_in``: the rays start this far from the peak (px); they end at ``w/2``.
    raw_frame : bool
        Also measure each peak in the decoded frame at its mapped position, and declare
        it only if it passes there too (:meth:`DeclarationGate.step`).
    relative_contrast : float
        ``f_c``: a passing peak whose amplitude is below this fraction of the strongest
        passing peak's is not declared, and the relative-score rule is applied to the
        rest (:meth:`DeclarationGate.step`); 0 switches it off.
    soft_area_px : int
        ``n_soft``: least area (px) of the extent component for the soft-blob test; 0
        switches the test off.
    soft_steepness : float
        ``g_soft``: a blob of ``n_soft`` px or more whose edge steepness ``G`` is below
        this fraction of ``A`` is a soft blob (a structure).

    The persistence rule (a new point declared once seen on 2 of 3 frames) is applied to the
    gate's declarations by the pipeline: ``detect.confirm_*``
    (:class:`saa.detect.detector.DetectorConfig`).
    """

    enabled: bool = False
    window_px: int = 41
    min_contrast_grey: float = 10.0
    min_snr: float = 5.0
    ring_fraction: float = 0.25
    extent_fraction: float = 0.25
    n_candidates: int = 5
    suppress_frames: int = 30
    suppress_px: int = 6
    suppress_after: int = 3
    line_fraction: float = 0.07
    line_snr: float = 5.0
    line_inner_px: int = 12
    raw_frame: bool = True
    relative_contrast: float = 0.25
    soft_area_px: int = 40
    soft_steepness: float = 0.35

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"enabled: must be true or false, got {self.enabled!r}")
        check_range("window_px", self.window_px, 7, 401, integer=True)
        if self.window_px % 2 == 0:
            raise ConfigError(f"window_px: must be odd, got {self.window_px}")
        check_range("min_contrast_grey", self.min_contrast_grey, 0, 255)
        check_range("min_snr", self.min_snr, 0, 1000)
        check_range("ring_fraction", self.ring_fraction, 0, 10, lo_open=True)
        check_range("extent_fraction", self.extent_fraction, 0, 1, lo_open=True)
        check_range("n_candidates", self.n_candidates, 1, 100, integer=True)
        check_range("suppress_frames", self.suppress_frames, 0, 100_000, integer=True)
        check_range("suppress_px", self.suppress_px, 0, 200, integer=True)
        check_range("suppress_after", self.suppress_after, 1, 1000, integer=True)
        check_range("line_fraction", self.line_fraction, 0, 10)
        check_range("line_snr", self.line_snr, 0, 1000)
        check_range("line_inner_px", self.line_inner_px, 1, self.window_px // 2, integer=True)
        if not isinstance(self.raw_frame, bool):
            raise ConfigError(f"raw_frame: must be true or false, got {self.raw_frame!r}")
        check_range("relative_contrast", self.relative_contrast, 0, 1)
        check_range("soft_area_px", self.soft_area_px, 0, 1_000_000, integer=True)
        check_range("soft_steepness", self.soft_steepness, 0, 10)


def peak_isolation(image: NDArray, xy: ArrayLike, *, window_px: int = 41, extent_fraction: float = 0.25
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Amplitude, ring noise, ring excess and extent of the features at ``xy`` (module docstring).

    Parameters
    ----------
    image : (H, W) array
        Grey image the positions refer to.
    xy : (N, 2) float
        Positions (x right, y down); a non-finite position gives NaN / True.
    window_px : int
        Odd window side ``w``.
    extent_fraction : float
        ``f_ext``.

    Returns
    -------
    amplitude, noise, ring_excess : (N,) float64
        ``A``, ``sigma``, ``E`` in grey levels.
    extended : (N,) bool
        The component at ``max(f_ext A, 1 grey level)`` reaches the window border.

    Examples
    --------
    >>> img = np.full((60, 90), 100, np.uint8)
    >>> img[29:32, 19:22] = 60                  # a 3x3 dark blob: isolated
    >>> img[10:, 65] = 60                       # a vertical pole ...
    >>> img[10:13, 64:67] = 55                  # ... with a dark tip at (65, 11)
    >>> A, s, E, ext = peak_isolation(img, [[20, 30], [65, 11]])
    >>> np.round(A).tolist(), (E < A / 3).tolist(), ext.tolist()
    ([40.0, 45.0], [True, False], [False, True])
    """
    A, sigma, E, ext, _, _ = _figures(_windows(image, xy, window_px, "peak_isolation"), extent_fraction, soft=False)
    return A, sigma, E, ext


def peak_softness(image: NDArray, xy: ArrayLike, *, window_px: int = 41, extent_fraction: float = 0.25
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Area ``n`` and edge steepness ``G`` of the features at ``xy`` (module docstring).

    Parameters
    ----------
    image : (H, W) array
        Grey image.
    xy : (N, 2) float
        Positions (x right, y down).
    window_px, extent_fraction : int, float
        As in :func:`peak_isolation`; the component is the extent test's.

    Returns
    -------
    area : (N,) float64
        Pixels of the 8-connected component of ``{c >= max(f_ext A, 1)}`` holding the
        centre's maximum (NaN where not measured).
    steepness : (N,) float64
        ``G``: the largest ``|grad c|`` (grey levels per px, 3 x 3 Sobel / 8) on that
        component grown by one pixel (3 x 3).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:81, 0:81]
    >>> puff = 150 + 30 * np.exp(-((xx - 40.0) ** 2 + (yy - 40.0) ** 2) / (2 * 3.0 ** 2))
    >>> dot = np.full((81, 81), 150.0); dot[39:42, 39:42] = 120
    >>> n, G = peak_softness(np.vstack([puff, dot]), [[40, 40], [40, 121]])
    >>> n.tolist(), np.round(G / 30, 2).tolist()      # a puff of s = 3 px, a 3 x 3 dot
    ([69.0, 9.0], [0.19, 0.53])
    """
    return _figures(_windows(image, xy, window_px, "peak_softness"), extent_fraction, soft=True)[4:]


Window = tuple[NDArray[np.float32], NDArray[np.bool_], int, int]


def _windows(image: NDArray, xy: ArrayLike, window_px: int, caller: str) -> list[Window | None]:
    """:func:`_residual_window` at each position (``None`` where not measured)."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"{caller}: image must be 2-D, got shape {img.shape}")
    r = int(window_px) // 2
    return [_residual_window(img, x, y, r) for x, y in np.asarray(xy, dtype=float).reshape(-1, 2)]


def _figures(wins: list[Window | None], extent_fraction: float, *, soft: bool
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                        NDArray[np.float64], NDArray[np.float64]]:
    """``A, sigma, E, extended`` (:func:`peak_isolation`) and, with ``soft``, ``n, G``
    (:func:`peak_softness`; NaN without) of each window, in one pass over it."""
    n = len(wins)
    amp, noise, excess, area, steep = (np.full(n, np.nan) for _ in range(5))
    ext = np.ones(n, bool)
    grow = np.ones((3, 3), np.uint8)
    for i, got in enumerate(wins):
        if got is None:
            continue
        res, ring, px, py = got
        h, w = res.shape
        rr = res[ring]
        noise[i] = 1.4826 * float(np.median(np.abs(rr - np.median(rr))))
        excess[i] = float(np.abs(rr).max())
        c, A, sx, sy = _centre_contrast(res, px, py)
        amp[i] = A
        if A <= 0.0:
            continue
        lab, st = _extent_component(c, A, extent_fraction)
        k = lab[sy, sx]
        bx, by, bw, bh = st[k, :4]
        ext[i] = bool(bx == 0 or by == 0 or bx + bw == w or by + bh == h)
        if soft:
            area[i] = float(st[k, 4])
            near = cv2.dilate((lab == k).astype(np.uint8), grow) > 0
            g = cv2.magnitude(cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3))
            steep[i] = float(g[near].max()) / 8.0
    return amp, noise, excess, ext, area, steep


def _centre_contrast(res: NDArray[np.float32], px: int, py: int) -> tuple[NDArray[np.float32], float, int, int]:
    """The contrast image ``c = s r`` (polarity ``s`` of the 5 x 5 centre's mean), the
    amplitude ``A`` (the centre's maximum of ``c``) and its pixel ``(x, y)`` in the window."""
    h, w = res.shape
    a0, a1, b0, b1 = max(py - 2, 0), min(py + 3, h), max(px - 2, 0), min(px + 3, w)
    c = res if float(res[a0:a1, b0:b1].mean()) >= 0.0 else -res
    cc = c[a0:a1, b0:b1]
    k = int(np.argmax(cc))
    return c, float(cc.flat[k]), b0 + k % cc.shape[1], a0 + k // cc.shape[1]


def _extent_component(c: NDArray[np.float32], A: float, extent_fraction: float
                      ) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Labels and stats (``cv2.connectedComponentsWithStats``, 8-connected) of
    ``{c >= max(f_ext A, 1)}``."""
    mask = (c >= max(extent_fraction * A, 1.0)).astype(np.uint8)
    _, lab, st, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return lab, st


def _residual_window(img: NDArray, x: float, y: float, r: int
                     ) -> tuple[NDArray[np.float32], NDArray[np.bool_], int, int] | None:
    """The window of half-side ``r`` around (x, y) (clipped at the image border) minus the
    plane fitted to its border ring (module docstring), the ring mask and the centre's
    position in the window; None when (x, y) is not finite, off the image, or the window
    is under 3 x 3 pixels."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    H, W = img.shape
    cx, cy = int(round(x)), int(round(y))
    if not (0 <= cx < W and 0 <= cy < H):
        return None
    x0, x1, y0, y1 = max(cx - r, 0), min(cx + r + 1, W), max(cy - r, 0), min(cy + r + 1, H)
    win = img[y0:y1, x0:x1].astype(np.float32)
    h, w = win.shape
    if h < 3 or w < 3:
        return None
    ring, pinv, gx, gy = _window_geometry(h, w)
    coef = pinv @ win[ring].astype(np.float64)
    res = win - (np.float32(coef[0]) + np.float32(coef[1]) * gx + np.float32(coef[2]) * gy)
    return res, ring, cx - x0, cy - y0


def line_support(image: NDArray, xy: ArrayLike, *, window_px: int = 41, inner_px: int = 12) -> NDArray[np.float64]:
    """Line support ``L`` at each position (module docstring): the contrast of the
    strongest straight line running from ``inner_px`` out to ``window_px // 2`` px.

    Parameters
    ----------
    image : (H, W) array
        Grey image.
    xy : (N, 2) float
        Positions (x right, y down); NaN where not finite or off the image.
    window_px, inner_px : int
        Window side ``w`` (the rays end at ``w // 2``) and first radius ``r_in``.

    Returns
    -------
    (N,) float64
        ``L`` in grey levels, on the window's plane-removed residual ``r``.

    Notes
    -----
    With ``r`` as in :func:`peak_isolation`, rays ``theta_j = 2 pi j / 32`` and radii
    ``rho = r_in .. w/2``: ``s_j(rho) = max_{l in -1,0,1} |r|(p + rho u_j + l u_j^perp)``
    (positions rounded to pixels, samples outside the window left out),
    ``L = max_j P10_rho s_j(rho)`` (10th percentile; a ray needs 3 samples). Both
    polarities count: a white mast under a dark lamp is still a mast.

    Examples
    --------
    >>> img = np.full((80, 80), 100, np.uint8)
    >>> img[30:33, 30:33] = 40                   # a dark head ...
    >>> img[33:, 31] = 90                        # ... on a faint 1 px pole
    >>> img[60:63, 60:63] = 40                   # an isolated blob
    >>> np.round(line_support(img, [[31, 31], [61, 61]])).tolist()
    [10.0, 0.0]
    """
    return _line_levels(_windows(image, xy, window_px, "line_support"), int(window_px) // 2, int(inner_px))


def _line_levels(wins: list[Window | None], r_out: int, r_in: int) -> NDArray[np.float64]:
    """:func:`line_support` of each window (NaN where not measured)."""
    dx, dy = _ray_offsets(r_out, r_in)
    out = np.full(len(wins), np.nan)
    for i, got in enumerate(wins):
        if got is None:
            continue
        res, _, px, py = got
        res = np.abs(res)
        h, w = res.shape
        sx, sy = dx + px, dy + py                                   # (3, rays, radii)
        inside = (sx >= 0) & (sx < w) & (sy >= 0) & (sy < h)
        v = np.where(inside, res[np.clip(sy, 0, h - 1), np.clip(sx, 0, w - 1)], -np.inf).max(axis=0)
        n = np.isfinite(v).sum(axis=1)                              # samples per ray
        v.sort(axis=1)                                              # -inf (outside) first
        k = v.shape[1] - n + np.floor(0.1 * np.maximum(n - 1, 0)).astype(int)
        lev = np.take_along_axis(v, np.minimum(k, v.shape[1] - 1)[:, None], axis=1)[:, 0]
        lev = np.where(n >= 3, lev, 0.0)
        out[i] = float(max(lev.max(), 0.0))
    return out


@lru_cache(maxsize=8)
def _ray_offsets(r_out: int, r_in: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pixel offsets ``(3, LINE_RAYS, radii)`` of the rays of :func:`line_support` (read-only)."""
    ang = np.arange(LINE_RAYS) * (2.0 * np.pi / LINE_RAYS)
    ux, uy = np.cos(ang)[None, :, None], np.sin(ang)[None, :, None]
    rho = np.arange(r_in, r_out + 1, dtype=float)[None, None, :]
    lat = np.array([-1.0, 0.0, 1.0])[:, None, None]
    dx = np.round(rho * ux - lat * uy).astype(np.int64)
    dy = np.round(rho * uy + lat * ux).astype(np.int64)
    for a in (dx, dy):
        a.flags.writeable = False
    return dx, dy


@lru_cache(maxsize=16)
def _window_geometry(h: int, w: int) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float32],
                                             NDArray[np.float32]]:
    """Border-ring mask, least-squares plane operator ``(M^T M)^-1 M^T`` over the ring, and
    the column / row grids of an ``h x w`` window (shared, read-only)."""
    ring = np.zeros((h, w), bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    ry, rx = np.nonzero(ring)
    M = np.column_stack([np.ones(len(rx)), rx, ry]).astype(np.float64)
    pinv = np.linalg.pinv(M)
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    for a in (ring, pinv, gx, gy):
        a.flags.writeable = False
    return ring, pinv, gx, gy


class DeclarationGate:
    """Declare the candidate peaks that pass the image tests; remember rejected structures.

    Parameters
    ----------
    cfg : DeclareConfig
        Settings.
    """

    def __init__(self, cfg: DeclareConfig | None = None) -> None:
        self.cfg = cfg or DeclareConfig()
        self._structures: list[tuple[int, int, int]] = []  # (x, y, frames left), filter image px
        self._pending: list[list[int]] = []                 # [x, y, sightings, last frame]
        self._recent: list[tuple[float, float, int]] = []   # declared peaks (x, y, frame)
        self._frame = 0
        self.rejected = 0

    def reset(self) -> None:
        """Forget the remembered structures and the frame count."""
        self.forget()
        self._frame = 0
        self.rejected = 0

    def passes(self, image: NDArray, xy: ArrayLike) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """``(declare, structure)`` flags of the peaks at ``xy`` (module docstring)."""
        ok, structure, _ = self.measure(image, xy)
        return ok, structure

    def measure(self, image: NDArray, xy: ArrayLike
                ) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.float64]]:
        """``(declare, structure, A)``: :meth:`passes` and the amplitudes ``A`` (NaN: not measured)."""
        ok, structure, fig = self.figures(image, xy)
        return ok, structure, fig["A"]

    def figures(self, image: NDArray, xy: ArrayLike, *, all_lines: bool = False
                ) -> tuple[NDArray[np.bool_], NDArray[np.bool_], dict[str, NDArray[np.float64]]]:
        """``(declare, structure, figures)``: :meth:`passes` and every measured figure of the
        module docstring, per peak: ``A, sigma, E, ext, n, G, L`` (NaN: not measured; ``L``
        is measured only on the bright, isolated peaks unless ``all_lines``)."""
        c = self.cfg
        wins = _windows(image, xy, c.window_px, "DeclarationGate.measure")   # each window fitted once
        A, sigma, E, ext, n, G = _figures(wins, c.extent_fraction, soft=c.soft_area_px > 0)
        A0 = np.nan_to_num(A, nan=-1.0)
        bright = (A0 >= c.min_contrast_grey) & (A0 >= c.min_snr * np.nan_to_num(sigma, nan=np.inf))
        isolated = (np.nan_to_num(E, nan=np.inf) < c.ring_fraction * A0) & ~ext
        L = np.full(len(A0), np.nan)
        if all_lines:
            cand = np.flatnonzero(np.isfinite(A))
            L[cand] = _line_levels([wins[i] for i in cand], c.window_px // 2, c.line_inner_px)
        if c.line_fraction > 0 and (bright & isolated).any():
            cand = np.flatnonzero(bright & isolated)
            if not all_lines:
                L[cand] = _line_levels([wins[i] for i in cand], c.window_px // 2, c.line_inner_px)
            L0 = np.nan_to_num(L, nan=0.0)
            line = (L0 >= c.line_fraction * A0) & (L0 >= c.line_snr * np.nan_to_num(sigma, nan=np.inf))
            isolated &= ~line
        if c.soft_area_px > 0:
            soft = (np.nan_to_num(n, nan=0.0) >= c.soft_area_px) & (np.nan_to_num(G, nan=np.inf) < c.soft_steepness * A0)
            isolated &= ~soft
        structure = bright & ~isolated
        fig = {"A": A, "sigma": sigma, "E": E, "ext": ext.astype(np.float64), "n": n, "G": G, "L": L}
        return bright & isolated, structure, fig

    def _strong(self, ok: NDArray[np.bool_], A: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``ok`` less the passing peaks under ``f_c`` times the strongest passing amplitude."""
        fc = self.cfg.relative_contrast
        if fc <= 0 or ok.sum() < 2:
            return ok
        a = np.nan_to_num(A, nan=0.0)
        return ok & (a >= fc * a[ok].max())

    def step(self, out: TBDOutput, image: NDArray, detector: DetectorProtocol, declared: Detections, *,
             raw: NDArray | None = None, transform: Transform | None = None) -> Detections:
        """The gated detections of one frame (filter image coordinates).

        ``declared`` is the detector's answer for ``out``; when it is empty, so is the
        gate's. Otherwise the detector's first ``n_candidates`` peaks are tested, best
        first; passing peaks under ``relative_contrast`` times the strongest passing
        peak's amplitude are dropped, and the rest are declared under the detector's own
        rules relative to the best of them (``score >= relative_score * score_best``, at
        most ``max_targets``). For the tile-local filter (per-tile detections) the declared
        points themselves are tested.

        ``image`` is the stabilised frame the filter sees. With ``raw`` (the frame as
        decoded) and its ``transform`` (raw -> reference), each peak is also measured in
        ``raw`` at ``transform.to_raw(xy)``, and declared only if it passes in both: the
        warp's bilinear interpolation spreads a 1-2 px mast over two columns at about half
        its contrast, under the line test, on a panning camera, while it also blurs the
        head, so neither image alone finds every structure (``docs/evaluation.md``).
        """
        self._frame += 1
        if len(declared) == 0:
            return declared
        dcfg = detector.cfg
        if isinstance(out, LocalTBDOutput):
            ok, structure, A = self._measure_at(image, declared.xy, raw, transform)
            self._remember(declared.xy[structure], declared.xy[ok])
            return declared.select(self._strong(ok, A))
        xy, score = detector.candidates(out, max(self.cfg.n_candidates, dcfg.max_targets))
        if len(score) == 0:
            return declared
        ok, structure, A = self._measure_at(image, xy, raw, transform)
        self._remember(xy[structure], xy[ok])
        idx = np.flatnonzero(self._strong(ok, A))
        if len(idx) == 0:
            return Detections.empty(declared.statistic)
        idx = idx[score[idx] >= dcfg.relative_score * score[idx[0]]][:dcfg.max_targets]
        return Detections(xy[idx], score[idx], declared.statistic, np.full(len(idx), out.branch, np.int64))

    def _measure_at(self, image: NDArray, xy: NDArray[np.float64], raw: NDArray | None, transform: Transform | None
                    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.float64]]:
        """:meth:`measure` in ``image`` at ``xy`` and, with ``raw``, also in ``raw`` at the
        mapped positions: declared only where both pass, a structure where either says so."""
        ok, structure, A = self.measure(image, xy)
        if raw is None or transform is None or not self.cfg.raw_frame or not (ok | structure).any():
            return ok, structure, A
        ok_r, structure_r, _ = self.measure(raw, transform.to_raw(xy))
        return ok & ok_r, structure | structure_r, A

    def _remember(self, structure_xy: NDArray[np.float64], passing_xy: NDArray[np.float64]) -> None:
        """Count structure sightings; one seen ``suppress_after`` times in place becomes active.

        A sighting within ``window_px / 2`` of a peak declared in this frame or in the last
        ``suppress_frames`` frames is not counted: it is a side lobe of the target's belief
        (the target on its ring), or the target itself where it is briefly not isolated
        (passing a tree line). Sightings of one structure are within ``suppress_px`` of each
        other and at most ``SIGHTING_GAP_FRAMES`` frames apart.
        """
        c = self.cfg
        if c.suppress_frames <= 0:
            return
        f = self._frame
        self._pending = [e for e in self._pending if f - e[3] <= SIGHTING_GAP_FRAMES]
        self._recent = [e for e in self._recent if f - e[2] < c.suppress_frames]
        self._recent += [(float(x), float(y), f) for x, y in passing_xy]
        if len(structure_xy) == 0:
            return
        half = c.window_px // 2
        near_xy = np.array([e[:2] for e in self._recent]).reshape(-1, 2)
        for x, y in structure_xy:
            if len(near_xy) and np.abs(near_xy - (x, y)).max(axis=1).min() <= half:
                continue
            ix, iy = int(round(x)), int(round(y))
            near = [e for e in self._pending if max(abs(e[0] - ix), abs(e[1] - iy)) <= c.suppress_px and e[3] < f]
            if near:
                e = near[0]
                e[0], e[1], e[2], e[3] = ix, iy, e[2] + 1, f
            else:
                e = [ix, iy, 1, f]
                self._pending.append(e)
            if e[2] >= c.suppress_after:
                self._pending.remove(e)
                self._structures.append((ix, iy, c.suppress_frames))
                self.rejected += 1

    @property
    def active(self) -> int:
        """Number of structures currently removed from the filter's input."""
        return len(self._structures)

    def suppress(self, Y: NDArray[np.float32]) -> None:
        """Zero ``Y`` (in place) around the remembered structures and age them by one frame.

        ``Y`` is the filter's input for the coming frame, in filter image coordinates.
        """
        if not self._structures:
            return
        H, W = Y.shape
        s = self.cfg.suppress_px
        keep = []
        for x, y, left in self._structures:
            Y[max(y - s, 0):min(y + s + 1, H), max(x - s, 0):min(x + s + 1, W)] = 0.0
            if left > 1:
                keep.append((x, y, left - 1))
        self._structures = keep

    def rebase(self, matrix_2x3: NDArray) -> None:
        """The stabiliser re-based its reference (``matrix_2x3``: old -> new reference px):
        map the remembered structures, their sightings and the recent declarations into the
        new reference."""
        s, p, r = self._structures, self._pending, self._recent
        s_xy, p_xy, r_xy = (np.rint(affine_points(matrix_2x3, [e[:2] for e in s])).astype(int),
                            np.rint(affine_points(matrix_2x3, [e[:2] for e in p])).astype(int),
                            affine_points(matrix_2x3, [e[:2] for e in r]))
        self._structures = [(int(x), int(y), e[2]) for (x, y), e in zip(s_xy, s)]
        self._pending = [[int(x), int(y), e[2], e[3]] for (x, y), e in zip(p_xy, p)]
        self._recent = [(float(x), float(y), e[2]) for (x, y), e in zip(r_xy, r)]

    def forget(self) -> None:
        """Drop the remembered structures, their sightings and the recent declarations."""
        self._structures.clear()
        self._pending.clear()
        self._recent.clear()
