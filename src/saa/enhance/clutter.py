"""Clutter-aware measurement front end: edge gate, censored CFAR, border guard, resolved-object levels.

The chapter's chain (bottom-hat with the 1x5 / 5x1 line pair, then an HMM
filter with one global normaliser) passes cloud corners and narrow sky gaps
between clouds: they are dark, smaller than the element in both directions,
persistent and 3-4 times brighter in ``Y`` than an SNR-4 aircraft. This
module turns the morphology output ``Y`` into a clutter-normalised output ``z``
(still >= 0, target bright) in four steps.

1. **Edge gate** (large-scale structure). A point target hardly changes the
   *low-pass* image, while a cloud edge is a 30-80 grey step. With ``q`` the
   image reduced ``levels`` times by ``cv2.pyrDown`` (Gaussian 5x5 blur and
   halving, so the blur is about ``2^levels`` full-resolution pixels)::

       G(p)   = |grad q|(p) / 2^levels               (grey levels per full-res pixel)
       G_d    = max of G over a (2 r + 1)^2 square    (r = ``gate_radius_px`` / 2^levels)
       m(p)   = [G_d(p) < g_0]                        (1 = clear sky, 0 = clutter)

   ``grad`` is the 3x3 Sobel pair divided by 8. For Gaussian sky noise of
   ``sigma`` grey levels and ``levels = 2``, ``G`` stays near ``0.1 sigma``;
   an SNR-4 dot of 2 px area gives ``G`` about 0.2 grey/px; a cloud edge 2-10
   grey/px. The default ``g_0 = 1`` grey/px lies between them.

2. **Censored cell-averaging CFAR** (local clutter level). The scale of ``Y``
   is the root mean square over a ``W x W`` window minus a ``G x G`` guard
   square around the cell (so the target does not set its own scale), over
   clear-sky pixels only (censoring: cloud pixels do not inflate the scale of
   the clear sky beside them)::

       S_W(f)  = sum of f over the W x W window          (box filter)
       s^2(p)  = (S_W(m Y^2) - S_G(m Y^2)) / (S_W(m) - S_G(m))
       s(p)    = max(s(p), s_floor),   s_floor = floor_fraction * (global clear-sky RMS)
       z(p)    = m(p) Y(p) / s(p)

   On clear sky ``z`` has unit root mean square whatever the noise level, so a
   fixed measurement model applies (:mod:`saa.tbd.local`). The windows are
   evaluated on ``Y`` reduced by ``cfar_decimate`` (area average) to save time
   and interpolated back.

3. **Border guard**: ``z = 0`` within ``border_px`` of the image border (the
   replicated border of the morphology makes cloud edges that cross the image
   border look like points there).

4. **Resolved-object channels** (``scales = L``, default 2). The 1x5 / 5x1 line pair
   keeps only what is smaller than 5 px in *both* directions, and the gates measure
   their statistics around the pixel, so an aircraft resolved wider than ~5 px (an 8 m
   span at 1 km is 9 x 2 px through the 51 deg lens) is removed by the morphology and,
   growing, gates itself (its own gradient and band-pass energy fill the gate windows).
   The frame is therefore also reduced ``l = 1 .. L`` times by ``cv2.pyrDown`` (level
   ``l`` sees the line pair at ``5 * 2^l`` px), and steps 1-3 run on each level ``q_l``
   with its own morphology ``Y_l`` and CFAR, and with guards (CFAR guard cells): the
   edge gate leaves out edges within ``scale_gate_guard_px`` level pixels, so a compact
   object does not gate itself while an edge that reaches beyond the guard (a cloud edge
   or corner) still gates; the texture ring's guard is ``scale_texture_guard_px``; the
   texture threshold is ``scale_texture_k`` (the reduction averages sensor noise away,
   so the clear-sky reference is the sky's faint structure). With ``up`` the bilinear
   resize to the next finer level::

       a_L = z_L,   a_l = max(z_l, up(a_{l+1})),   z = max(z_0, up_0(P(a_1)) - delta)

   ``P`` keeps one peak per resolved object, where the Gaussian-blurred ``a_1`` has a
   5x5 local maximum, valued by the 3x3 maximum of ``a_1`` there (a plateau the
   object's size saturated the filter's likelihood cap, and the belief trailed a moving
   object while neighbouring tiles declared on its edges); ``up_0`` is the
   nearest-neighbour resize to the frame. ``delta = scale_offset`` (3, in units of the
   levels' clear-sky RMS) keeps a point target and clear-sky noise at ``z_0``: the
   levels only add where a resolved object stands well above their own noise.
   Lindeberg's scale-space blob detection and CFAR guard cells are the models
   (references).

An optional multi-scale check (``large_px > 0``) replaces ``Y`` by
``max(0, 2 BH_small - BH_large)`` before the gate: a point target has
``BH_large ~ BH_small``, a corner grows with the element. Measured, it
removes little that the gate does not (docs/clutter.md), so it is off by default.

References
----------
Lai, Ford, Mejias, O'Shea, Walker, "See and Avoid Using Onboard Computer
Vision", section 10.5.1 and the open problems of section 10.7. Finn & Johnson,
"Adaptive detection mode with threshold control as a function of spatially
sampled clutter-level estimates", RCA Review 1968 (cell-averaging CFAR);
Rohling, "Radar CFAR thresholding in clutter and multiple target situations",
IEEE TAES 1983 (censoring). James, Ford, Molloy, "Learning to detect aircraft
for long-range vision-based sense-and-avoid systems", IEEE RA-L 2018 (cloud
clutter as the dominant false-alarm source). Lindeberg, "Feature detection with
automatic scale selection", IJCV 1998 (scale-space detection of blobs of any size);
Rohling 1983 above for guard cells around the cell under test.
"""

from __future__ import annotations

import dataclasses
import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from ..core.threads import in_two
from ..core.validate import check_choice, check_range
from .morphology import bottom_hat

__all__ = [
    "ClutterConfig",
    "ClutterFilter",
    "cfar_gain",
    "cfar_normalise",
    "clutter_measure",
    "edge_gate",
    "edge_strength",
    "texture_energy",
    "texture_gate",
]


@dataclass(frozen=True)
class ClutterConfig:
    """Settings of the clutter front end (module docstring).

    Attributes
    ----------
    enabled : bool
        Whether :class:`saa.enhance.enhancer.Enhancer` applies the front end.
    levels : int
        ``pyrDown`` reductions before the gradient (blur about ``2^levels`` px).
    grad_thr_grey_px : float
        Edge gate ``g_0``: clutter where the blurred gradient exceeds it (grey levels / px).
        0 switches the gate off.
    gate_radius_px : int
        Half-side of the square around a strong edge that is gated (full-res pixels).
    texture_k : float
        Texture gate: clutter where the local band-pass energy exceeds ``texture_k``
        times its clear-sky reference (0 switches the gate off).
    texture_window_px : int
        Side of the texture window (full-res pixels).
    cfar_window_px, cfar_guard_px : int
        Odd side ``W`` of the CFAR window and ``G`` of its guard square (full-res pixels).
        ``cfar_window_px = 0`` switches the CFAR off (global RMS of clear sky instead).
    cfar_decimate : int
        The CFAR windows are evaluated on ``Y`` area-reduced by this factor.
    floor_fraction : float
        Floor of the local scale as a fraction of the global clear-sky RMS. 1 (default):
        the CFAR can raise the scale above the clear-sky noise but never lower it
        (a small island of clear sky between gated clouds has few ring samples,
        and a lower floor let their scale fall and raised false alarms).
    border_px : int
        Zeroed border width (pixels).
    large_px : int
        Larger element of the multi-scale check (0 = off; odd, > the enhancer's element).
    gate_guard_px : int
        Guard of the edge gate: strong edges closer than this (half-side, pixels) do
        not gate, so a compact object does not gate itself; an edge that extends
        beyond the guard still does (0: no guard, a plain square).
    texture_guard_px : int
        Side of the texture ring's guard square (full-res pixels).
    scales : int
        Resolved-object channels: pyramid levels ``l = 1 .. scales`` (the frame
        reduced ``l`` times by ``cv2.pyrDown``), each with the enhancer's morphology
        and this front end run at that level (windows, guards and border in that
        level's pixels, edge gate guard ``scale_gate_guard_px``), combined as
        ``z = max(z_0, up(z_l) - scale_offset)`` (module docstring). 0 = off.
    scale_offset : float
        Offset ``delta`` subtracted from each level's normalised output: a point
        target (whose larger levels are weak) and clear-sky noise keep ``z_0``.
    scale_gate_radius_px, scale_gate_guard_px, scale_texture_k, scale_texture_guard_px
        ``gate_radius_px``, ``gate_guard_px``, ``texture_k`` and ``texture_guard_px`` of the
        levels ``l >= 1`` (in that level's pixels). The texture threshold is higher there:
        the reduction averages the sensor noise away, so the clear-sky reference ``T_ref``
        is set by the sky's own faint structure and ``1.3 T_ref`` would gate half the sky.
    gate_every : int
        :class:`ClutterFilter` computes the gates of every level (edge, texture, border)
        on every ``gate_every``-th frame and keeps them for the frames between (1: every
        frame); the CFAR scales run on every frame (``docs/clutter.md``, sessions 4 and 5).
    gate_refresh_z : float
        After a frame whose resolved-object levels raised ``z`` by more than this
        (``max P(a_1) - delta``: under 5.3 on every frame of a 50 %-cloud 1024x768 sky,
        under 7.7 with an SNR-3 point target, 10-58 with the demo's resolved aircraft),
        :class:`ClutterFilter` computes new gates for the coarse levels on the next frame:
        kept ones cannot follow an aircraft growing near closest approach.
    """

    enabled: bool = False
    levels: int = 2
    grad_thr_grey_px: float = 1.0
    gate_radius_px: int = 8
    texture_k: float = 1.3
    texture_window_px: int = 31
    cfar_window_px: int = 33
    cfar_guard_px: int = 9
    cfar_decimate: int = 4
    floor_fraction: float = 1.0
    border_px: int = 4
    large_px: int = 0
    gate_guard_px: int = 0
    texture_guard_px: int = 9
    scales: int = 2
    scale_offset: float = 3.0
    scale_gate_radius_px: int = 12
    scale_gate_guard_px: int = 8
    scale_texture_k: float = 4.0
    scale_texture_guard_px: int = 13
    gate_every: int = 4
    gate_refresh_z: float = 8.0

    def __post_init__(self) -> None:
        check_choice("enabled", self.enabled, (True, False))
        check_range("levels", self.levels, 0, 5, integer=True)
        check_range("grad_thr_grey_px", self.grad_thr_grey_px, 0, 255)
        check_range("gate_radius_px", self.gate_radius_px, 0, 200, integer=True)
        check_range("texture_k", self.texture_k, 0, 100)
        check_range("texture_window_px", self.texture_window_px, 3, 501, integer=True)
        check_range("cfar_window_px", self.cfar_window_px, 0, 501, integer=True)
        check_range("cfar_guard_px", self.cfar_guard_px, 1, 499, integer=True)
        check_range("cfar_decimate", self.cfar_decimate, 1, 8, integer=True)
        check_range("floor_fraction", self.floor_fraction, 0, 10)
        check_range("border_px", self.border_px, 0, 100, integer=True)
        check_range("large_px", self.large_px, 0, 101, integer=True)
        check_range("gate_guard_px", self.gate_guard_px, 0, 199, integer=True)
        check_range("texture_guard_px", self.texture_guard_px, 1, 499, integer=True)
        check_range("scales", self.scales, 0, 4, integer=True)
        check_range("scale_offset", self.scale_offset, 0, 100)
        check_range("scale_gate_radius_px", self.scale_gate_radius_px, 0, 200, integer=True)
        check_range("scale_gate_guard_px", self.scale_gate_guard_px, 0, 199, integer=True)
        check_range("scale_texture_k", self.scale_texture_k, 0, 100)
        check_range("scale_texture_guard_px", self.scale_texture_guard_px, 1, 499, integer=True)
        check_range("gate_every", self.gate_every, 1, 100, integer=True)
        check_range("gate_refresh_z", self.gate_refresh_z, 0, 1e6)
        if self.gate_guard_px and self.gate_guard_px >= self.gate_radius_px:
            raise ConfigError(f"gate_guard_px: must be smaller than gate_radius_px "
                              f"({self.gate_radius_px}), got {self.gate_guard_px}")
        if self.scales:
            self.level_config()   # validates the levels' settings
        if self.texture_guard_px >= self.texture_window_px:
            raise ConfigError(f"texture_guard_px: must be smaller than texture_window_px "
                              f"({self.texture_window_px}), got {self.texture_guard_px}")
        if self.cfar_window_px:
            for name in ("cfar_window_px", "cfar_guard_px"):
                if getattr(self, name) % 2 == 0:
                    raise ConfigError(f"{name}: must be an odd integer, got {getattr(self, name)}")
            if self.cfar_guard_px >= self.cfar_window_px:
                raise ConfigError(f"cfar_guard_px: must be smaller than cfar_window_px "
                                  f"({self.cfar_window_px}), got {self.cfar_guard_px}")
        if self.large_px and self.large_px % 2 == 0:
            raise ConfigError(f"large_px: must be 0 or an odd integer, got {self.large_px}")


    def level_config(self) -> "ClutterConfig":
        """The settings of the resolved-object levels ``l >= 1`` (``scales = 0``)."""
        return dataclasses.replace(
            self, scales=0, gate_radius_px=self.scale_gate_radius_px,
            gate_guard_px=self.scale_gate_guard_px, texture_k=self.scale_texture_k,
            texture_guard_px=self.scale_texture_guard_px)


@functools.lru_cache(maxsize=16)
def _level_config(c: ClutterConfig) -> ClutterConfig:
    """:meth:`ClutterConfig.level_config`, once per config (the settings are frozen)."""
    return c.level_config()


def _as_f32(img: NDArray) -> NDArray[np.float32]:
    arr = np.asarray(img)
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"image must be a non-empty 2-D (H, W) array, got shape {arr.shape}")
    if arr.dtype == np.float32:
        return arr
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"image must be real-valued, got dtype {arr.dtype}")
    if arr.dtype == np.uint8:                 # exact, and half the time of astype
        return cv2.add(arr, 0.0, dtype=cv2.CV_32F)
    return arr.astype(np.float32)


def edge_strength(img: NDArray, *, levels: int = 2) -> NDArray[np.float32]:
    """Blurred gradient magnitude ``G`` at ``1 / 2^levels`` resolution (grey levels per px).

    ``G = |(Sobel_x q, Sobel_y q)| / (8 * 2^levels)`` with ``q`` the image reduced
    ``levels`` times by ``cv2.pyrDown``; the result has the reduced shape.

    Examples
    --------
    >>> ramp = np.tile(np.arange(64, dtype=np.float32) * 0.5, (64, 1))   # 0.5 grey / px
    >>> G = edge_strength(ramp, levels=2)
    >>> G.shape, round(float(np.median(G)), 3)
    ((16, 16), 0.5)
    """
    q = _as_f32(img)
    for _ in range(levels):
        q = cv2.pyrDown(q)
    gx = cv2.Sobel(q, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(q, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    G = cv2.magnitude(gx, gy)
    cv2.multiply(G, 1.0 / (8.0 * 2 ** levels), dst=G)
    return G


@functools.lru_cache(maxsize=32)
def _ring_kernel(r: int, g: int) -> NDArray[np.uint8]:
    """``(2 r + 1)^2`` square of ones with a zero ``(2 g + 1)^2`` guard square in the middle
    (``g = 0``: no guard): the offsets ``d`` with ``max(|d_x|, |d_y|) > g`` (all when ``g = 0``)."""
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    if g > 0:
        k[r - g:r + g + 1, r - g:r + g + 1] = 0
    k.flags.writeable = False                # cached: shared between calls
    return k


def _gate_max(G: NDArray[np.float32], radius_px: int, guard_px: int, levels: int) -> NDArray[np.float32]:
    """Max of ``G`` (at ``1 / 2^levels`` resolution) over the gate's square minus its guard."""
    r = int(np.ceil(radius_px / 2 ** levels))
    g = int(np.ceil(guard_px / 2 ** levels)) if guard_px > 0 else 0
    if r <= 0:
        return G
    return cv2.dilate(G, _ring_kernel(r, min(g, r - 1)), borderType=cv2.BORDER_REPLICATE)


def edge_gate(img: NDArray, *, levels: int = 2, grad_thr_grey_px: float = 1.0,
              gate_radius_px: int = 8, guard_px: int = 0) -> NDArray[np.float32]:
    """Clear-sky mask ``m`` (1.0 = keep, 0.0 = clutter) at full resolution.

    ``m = [max(G over the square of half-side r minus the guard) < g_0]`` with ``r =
    gate_radius_px / 2^levels`` and the guard half-side ``g = guard_px / 2^levels``
    rounded up (cells ``d`` with ``max(|d_x|, |d_y|) <= g`` are left out; ``guard_px = 0``:
    the plain square), resized to the image by nearest neighbour. With a guard, a
    compact object (its own gradient within ``g`` cells) does not gate itself, while an
    edge that reaches beyond the guard (a cloud edge, a corner of a cloud) still gates.

    Examples
    --------
    >>> img = np.full((64, 64), 150, np.uint8); img[:, 40:] = 220     # a cloud edge at x = 40
    >>> m = edge_gate(img)
    >>> float(m[32, 10]), float(m[32, 40]), float(m[32, 63])
    (1.0, 0.0, 1.0)
    """
    arr = np.asarray(img)
    H, W = arr.shape[:2]
    G = _gate_max(edge_strength(arr, levels=levels), gate_radius_px, guard_px, levels)
    m = (G < grad_thr_grey_px).astype(np.float32)
    return cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST)


def texture_energy(img: NDArray, *, window_px: int = 31, guard_px: int = 9) -> NDArray[np.float32]:
    """Local RMS of the half-resolution Laplacian-pyramid band (a ring), at half resolution.

    ``q_1 = pyrDown(img)``, ``L = q_1 - pyrUp(pyrDown(q_1))`` (features of 2-8
    full-res pixels: cloud texture, edges; sensor noise is halved by the
    reduction), ``T`` the root mean square of ``L`` over a ``window_px / 2``
    half-res square minus a ``guard_px / 2`` guard square (the cell's own
    feature, e.g. the target, does not count).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> flat = (150 + rng.normal(0, 2, (64, 64))).astype(np.float32)
    >>> tex = flat + 6 * (cv2.resize(rng.random((16, 16), dtype=np.float32), (64, 64)) - 0.5)
    >>> bool(texture_energy(tex)[16, 16] > 1.3 * texture_energy(flat)[16, 16])
    True
    """
    return _texture_from_half(cv2.pyrDown(_as_f32(img)), window_px, guard_px)


def _texture_from_half(q1: NDArray[np.float32], window_px: int, guard_px: int,
                       q2: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    if q2 is None:
        q2 = cv2.pyrDown(q1)
    L = cv2.subtract(q1, cv2.pyrUp(q2, dstsize=(q1.shape[1], q1.shape[0])))
    cv2.multiply(L, L, dst=L)
    k = max(3, (window_px // 2) | 1)
    g = max(1, (guard_px // 2) | 1)
    T = _ring_mean(L, k, g, border=cv2.BORDER_REFLECT)
    cv2.max(T, 0.0, dst=T)
    cv2.multiply(T, 1.0 / (k * k - g * g), dst=T)
    cv2.sqrt(T, dst=T)
    return T


def texture_gate(img: NDArray, keep: NDArray | None = None, *, texture_k: float = 1.3,
                 window_px: int = 31, guard_px: int = 9) -> NDArray[np.float32]:
    """Clear-sky mask from texture: ``m_T = [T < k_T T_ref]`` at full resolution.

    ``T_ref`` is the 25th percentile of ``T`` (:func:`texture_energy`) over the
    pixels of ``keep`` (the edge gate's clear sky; all pixels when None): a
    reference that holds while up to about three quarters of them are cloud.
    """
    arr = np.asarray(img)
    H, W = arr.shape[:2]
    T = texture_energy(arr, window_px=window_px, guard_px=guard_px)
    vals = T
    if keep is not None:
        ks = cv2.resize(np.asarray(keep, np.float32), (T.shape[1], T.shape[0]),
                        interpolation=cv2.INTER_NEAREST)
        vals = T[ks > 0]
        if vals.size < 16:
            vals = T
    vals = vals.ravel()
    ref = float(np.percentile(vals[::8] if vals.size >= 128 else vals, 25))
    m = (T < texture_k * max(ref, 1e-6)).astype(np.float32)
    return cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST)


def _ring_mean(f: NDArray[np.float32], window: int, guard: int,
               border: int = cv2.BORDER_CONSTANT) -> NDArray[np.float32]:
    """Sum of ``f`` over the ``window`` square minus the ``guard`` square (zero padded)."""
    kw = (window, window)
    kg = (guard, guard)
    sw = cv2.boxFilter(f, cv2.CV_32F, kw, normalize=False, borderType=border)
    sg = cv2.boxFilter(f, cv2.CV_32F, kg, normalize=False, borderType=border)
    return cv2.subtract(sw, sg)


def cfar_gain(Y: NDArray, mask: NDArray | None = None, *, window_px: int = 33,
              guard_px: int = 9, decimate: int = 2, floor_fraction: float = 0.5
              ) -> NDArray[np.float32]:
    """The gain ``g = m / max(s, s_floor)`` of the censored CFAR, so that ``z = g Y``
    (:func:`cfar_normalise`; module docstring, step 2). Same parameters; ``window_px = 0``:
    ``g = m / s_global``."""
    Y = _as_f32(Y)
    H, W = Y.shape
    m = np.ones_like(Y) if mask is None else _as_f32(mask)
    if m.shape != Y.shape:
        raise ValueError(f"mask shape {m.shape} differs from Y shape {Y.shape}")
    Y2 = cv2.multiply(cv2.multiply(Y, m), Y)  # m Y^2 (m is 0/1 or a weight)
    if window_px == 0:
        tot_m = float(cv2.sumElems(m)[0])
        g_rms = float(np.sqrt(cv2.sumElems(Y2)[0] / tot_m)) if tot_m > 0 else 0.0
        return cv2.multiply(m, 1.0 / max(g_rms, 1e-6))
    d = max(1, int(decimate))
    if d > 1 and min(H, W) >= 4 * d:
        size = (max(1, W // d), max(1, H // d))
        y2s = cv2.resize(Y2, size, interpolation=cv2.INTER_AREA)
        ms = cv2.resize(m, size, interpolation=cv2.INTER_AREA)
        wd, gd = _cfar_windows(window_px, guard_px, d)
    else:
        y2s, ms, wd, gd = Y2, m, window_px, guard_px
    tot_m = float(cv2.sumElems(ms)[0])
    g_rms = float(np.sqrt(cv2.sumElems(y2s)[0] / tot_m)) if tot_m > 0 else 0.0
    floor = max(floor_fraction * g_rms, 1e-6)
    num = _ring_mean(y2s, wd, gd)
    den = _ring_mean(ms, wd, gd)
    cv2.max(den, 1e-3 * (wd * wd - gd * gd), dst=den)
    var = cv2.divide(num, den)
    cv2.max(var, floor * floor, dst=var)
    inv = cv2.pow(var, -0.5)
    if inv.shape != Y.shape:
        inv = cv2.resize(inv, (W, H), interpolation=cv2.INTER_LINEAR)
    return cv2.multiply(inv, m)


def cfar_normalise(Y: NDArray, mask: NDArray | None = None, *, window_px: int = 33,
                   guard_px: int = 9, decimate: int = 2, floor_fraction: float = 0.5
                   ) -> NDArray[np.float32]:
    """Censored cell-averaging CFAR: ``z = m Y / max(s, s_floor)`` (module docstring, step 2).

    Parameters
    ----------
    Y : (H, W) float
        Morphology output (not modified).
    mask : (H, W) float or None
        Clear-sky mask ``m`` (1 keep, 0 clutter); None keeps every pixel.
    window_px, guard_px : int
        Odd window and guard sides (full-res pixels); ``window_px = 0``: one
        global scale (the RMS of ``Y`` over the mask).
    decimate : int
        The ring sums are evaluated on area-reduced images (factor), then
        resized back bilinearly.
    floor_fraction : float
        ``s_floor = floor_fraction * sqrt(sum m Y^2 / sum m)``.

    Returns
    -------
    (H, W) float32, >= 0: ``Y`` times :func:`cfar_gain`

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> Y = np.abs(rng.normal(0, 2.0, (128, 128))).astype(np.float32)
    >>> z = cfar_normalise(Y, window_px=33, guard_px=9, decimate=1)
    >>> round(float(np.sqrt(np.mean(z[40:88, 40:88] ** 2))), 1)         # unit RMS
    1.0
    """
    g = cfar_gain(Y, mask, window_px=window_px, guard_px=guard_px, decimate=decimate,
                  floor_fraction=floor_fraction)
    return cv2.multiply(_as_f32(Y), g, dst=g)


def clutter_measure(img: NDArray, Y: NDArray, cfg: ClutterConfig | None = None, *,
                    se: str = "lines", size_px: int = 5,
                    morph: Callable[[NDArray], NDArray[np.float32]] | None = None,
                    _buf: dict | None = None,
                    _pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The clutter-normalised output ``z`` of frame ``img`` with morphology output ``Y``.

    Parameters
    ----------
    img : (H, W) uint8 or float
        The (stabilised) frame the morphology was computed on.
    Y : (H, W) float32 or uint8
        Its morphology output (bottom-hat / top-hat / CMO, >= 0; uint8 as the morphology
        of a uint8 frame gives it before its float conversion: the same result).
    cfg : ClutterConfig
        Settings.
    se, size_px : str, int
        The enhancer's element (used by the multi-scale check and, when ``morph`` is
        None, by the resolved-object channels as a bottom-hat).
    morph : callable, optional
        The enhancer's morphology ``img -> Y`` (for the channels ``l >= 1``).

    Returns
    -------
    (H, W) float32, >= 0 (a new array)

    Notes
    -----
    ``z = g(p) Y'(p)`` with the gain ``g = B(p) m(p) / max(s(p), s_floor)``,
    ``Y' = max(0, 2 Y - BH_large)`` when ``large_px > 0`` else ``Y``, ``m`` the edge
    gate, ``s`` the censored CFAR scale and ``B`` the border guard (module docstring).
    With ``scales = L > 0`` the result is ``max(z_0, up_0(P(a_1)) - delta)`` with
    ``a_L = z_L`` and ``a_l = max(z_l, up(a_{l+1}))`` (``P``: :func:`_peaks`; ``up``:
    bilinear, ``up_0``: nearest-neighbour resize), where ``z_l`` is this function with
    :meth:`ClutterConfig.level_config` applied to ``q_l``, the frame reduced ``l`` times
    by ``cv2.pyrDown`` (uint8 frames stay uint8), and its morphology ``morph(q_l)``
    (levels stop before a side would fall below 16 px). :class:`ClutterFilter` can keep
    the gates of one frame for the next ones (``gate_every``).
    """
    c = cfg or ClutterConfig()
    return _front(img, Y, c, morph, se, size_px, _buf, _pool, None)[0]


@dataclass(frozen=True)
class _Kept:
    """What :class:`ClutterFilter` keeps between gate updates: the gates of the full level
    and of the coarse levels (``gate_every``; ``coarse`` None: compute them on this frame),
    and the resolved-object levels' strongest contribution to ``z`` on the frame
    (``max P(a_1) - delta``, 0 if none; above ``gate_refresh_z`` the next frame computes
    new coarse gates)."""

    mask0: "_Mask"
    coarse: list["_Mask"] | None
    resolved_z: float = 0.0


def _front(img: NDArray, Y: NDArray, c: ClutterConfig,
           morph: Callable[[NDArray], NDArray[np.float32]] | None, se: str, size_px: int,
           buf: dict | None, pool: ThreadPoolExecutor | None, kept: _Kept | None,
           out: NDArray[np.float32] | None = None) -> tuple[NDArray[np.float32], _Kept]:
    """``(z, kept)`` of :func:`clutter_measure`: the gates of every level computed on this
    frame when ``kept`` is None, else those given (the caller checks their shapes); the
    CFAR scales always on this frame; ``z`` written into ``out`` when it fits (:func:`_apply`)."""
    def level0(p: ThreadPoolExecutor | None) -> tuple[NDArray[np.float32], _Mask]:
        Yl = _level_input(img, Y, c, se, size_px)
        m0 = _level_mask(img, Yl.shape, c) if kept is None else kept.mask0
        return _apply(Yl, _level_cfar(Yl, m0, c, buf, p), p, out), m0

    if not c.scales:
        z, m0 = level0(pool)
        return z, _Kept(m0, [])
    if morph is None:
        morph = functools.partial(bottom_hat, se=se, size_px=size_px)
    coarse = None if kept is None else kept.coarse
    if pool is None:
        z, m0 = level0(None)
        acc, gl = _coarse_levels(img, c, morph, se, size_px, buf, coarse)
    else:
        # the coarse levels (their own scratch buffers) on the worker while the full level
        # runs here: independent until the combination below, so the same result
        job = pool.submit(_coarse_levels, img, c, morph, se, size_px, buf, coarse)
        try:
            z, m0 = level0(None)
        finally:
            acc, gl = job.result()
    resolved = 0.0 if acc is None else _add_resolved(z, acc, float(c.scale_offset))
    return z, _Kept(m0, gl, resolved)


def _add_resolved(z: NDArray[np.float32], acc: NDArray[np.float32], delta: float) -> float:
    """``z = max(z, up_0(P(acc)) - delta)`` in place (:func:`clutter_measure`, Notes); the
    largest ``P(acc) - delta`` where positive (a resolved object's strength), else 0."""
    H, W = z.shape
    h1, w1 = acc.shape
    if H == 2 * h1 and W == 2 * w1 and z.flags.c_contiguous:
        # up_0 is the 2x2 block copy: only the peaks above delta can change z, each its block
        got = _peak_points(acc, delta)
        if got is None:
            return 0.0
        xs, ys, v = got
        v = v - np.float32(delta)
        idx = ((2 * W) * ys + 2 * xs)[:, None] + np.array([0, 1, W, W + 1])
        zf = z.reshape(-1)                                   # a view: z is C-contiguous
        zf[idx] = np.maximum(zf[idx], v[:, None])
        return float(v.max())
    pk = _peaks_above(acc, delta)
    if pk is None:
        return 0.0
    up = cv2.resize(pk, (W, H), interpolation=cv2.INTER_NEAREST)
    cv2.subtract(up, delta, dst=up)
    cv2.max(z, up, dst=z)
    return max(float(up.max()), 0.0)


def _coarse_levels(img: NDArray, c: ClutterConfig, morph: Callable[[NDArray], NDArray[np.float32]],
                   se: str, size_px: int, _buf: dict | None,
                   masks: list["_Mask"] | None = None
                   ) -> tuple[NDArray[np.float32] | None, list["_Mask"]]:
    """``(a_1, [m_1, m_2, ...])`` of :func:`clutter_measure` (``a_1`` None when the frame is
    too small for a level): the levels ``l >= 1``, each with its own scratch buffers in
    ``_buf["level<l>"]``; their gates computed here when ``masks`` is None, else those
    given; their CFAR scales always on this frame."""
    cl = _level_config(c)
    pyr = [np.asarray(img)]
    if pyr[0].dtype != np.uint8:
        pyr[0] = _as_f32(pyr[0])
    while len(pyr) <= c.scales and min(pyr[-1].shape) >= 32:
        pyr.append(cv2.pyrDown(pyr[-1]))           # uint8 stays uint8 (rounded)
    acc = None                                      # max over the levels >= l, at level l
    out: list[_Mask] = [None] * (len(pyr) - 1)     # type: ignore[list-item]
    for level in range(len(pyr) - 1, 0, -1):
        q = pyr[level]
        sub = None if _buf is None else _buf.setdefault(f"level{level}", {})
        Yl = _level_input(q, morph(q), cl, se, size_px)
        ml = _level_mask(q, Yl.shape, cl) if masks is None else masks[level - 1]
        zl = _apply(Yl, _level_cfar(Yl, ml, cl, sub, None), None)
        out[level - 1] = ml
        if acc is not None:
            finer = cv2.resize(acc, (zl.shape[1], zl.shape[0]), interpolation=cv2.INTER_LINEAR)
            cv2.max(zl, finer, dst=zl)
        acc = zl
    return acc, out


def _peaks(a: NDArray[np.float32]) -> NDArray[np.float32]:
    """``p = max_{3x3}(a) * [g = max_{5x5} g]`` with ``g`` the 5x5 Gaussian (sigma 1) blur of
    ``a``: the resolved object's response as one peak near its centre (zero elsewhere); the
    blur only locates the peak (the centre of a plateau), its value is ``a``'s own (a blur
    would lower a small object's peak by a factor 2-4).

    The level outputs are plateaus the size of the object; saturated by the filter's
    likelihood cap, a plateau lets the belief settle on the part covered longest (the
    trailing part of a moving object) and lets neighbouring tiles declare on its edges.
    """
    keep, d3 = _peak_parts(a)
    p = np.zeros_like(a)
    cv2.copyTo(d3, keep, p)
    return p


_SQUARE3 = np.ones((3, 3), np.uint8)
_SQUARE5 = np.ones((5, 5), np.uint8)
_SQUARE3.flags.writeable = False
_SQUARE5.flags.writeable = False


def _peak_parts(a: NDArray[np.float32]) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """``([g = max_{5x5} g] as 0/255, max_{3x3} a)``: the two factors of :func:`_peaks`."""
    g = cv2.GaussianBlur(a, (5, 5), 1.0, borderType=cv2.BORDER_REPLICATE)
    keep = cv2.compare(g, cv2.dilate(g, _SQUARE5, borderType=cv2.BORDER_REPLICATE),
                       cv2.CMP_GE)
    return keep, cv2.dilate(a, _SQUARE3, borderType=cv2.BORDER_REPLICATE)


#: Reach of :func:`_peaks` (pixels): ``p(x)`` depends on ``a`` within 1 + 2 + 2 px of ``x``.
_PEAK_REACH = 5


def _peaks_above(a: NDArray[np.float32], delta: float) -> NDArray[np.float32] | None:
    """:func:`_peaks` where it exceeds ``delta`` (zero or below elsewhere; None: nowhere).

    ``p(x) > delta`` needs ``max_{3x3} a > delta`` at ``x``, i.e. a pixel ``a > delta``
    within 1 px; so ``p`` is computed on the bounding box of those pixels widened by
    ``1 + _PEAK_REACH`` px (there the box's replicated border cannot reach a pixel within
    1 px of the box, and the box's edges on the image border are the image's own): the
    same values wherever ``p > delta``, and nothing to do on a frame without a resolved
    object above its levels' noise.
    """
    box = _hot_box(a, delta)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    if (x1 - x0) * (y1 - y0) >= a.size // 2:
        return _peaks(a)
    p = np.zeros_like(a)
    p[y0:y1, x0:x1] = _peaks(np.ascontiguousarray(a[y0:y1, x0:x1]))
    return p


def _hot_box(a: NDArray[np.float32], delta: float) -> tuple[int, int, int, int] | None:
    """``(x0, y0, x1, y1)``: the bounding box of ``a > delta`` widened by ``1 + _PEAK_REACH``
    px and clipped to the image (:func:`_peaks_above`); None when no pixel exceeds ``delta``."""
    hot = cv2.compare(a, delta, cv2.CMP_GT)
    if not cv2.countNonZero(hot):
        return None
    x, y, w, h = cv2.boundingRect(hot)
    r = 1 + _PEAK_REACH
    H, W = a.shape
    return max(0, x - r), max(0, y - r), min(W, x + w + r), min(H, y + h + r)


def _peak_points(a: NDArray[np.float32], delta: float
                 ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float32]] | None:
    """``(xs, ys, p)``: the pixels where :func:`_peaks` exceeds ``delta`` (``delta >= 0``) and
    its values there, in row-major order; None if there are none. The same pixels and values
    as ``_peaks_above(a, delta) > delta`` without building the peak image: ``p(x) > delta``
    exactly where ``x`` is a 5x5 maximum of the blur and ``max_{3x3} a > delta``."""
    box = _hot_box(a, delta)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    if (x1 - x0) * (y1 - y0) >= a.size // 2:
        x0, y0, sub = 0, 0, a
    else:
        sub = np.ascontiguousarray(a[y0:y1, x0:x1])
    keep, d3 = _peak_parts(sub)
    cv2.bitwise_and(keep, cv2.compare(d3, delta, cv2.CMP_GT), dst=keep)
    if not cv2.countNonZero(keep):
        return None
    xs, ys = cv2.findNonZero(keep).reshape(-1, 2).T
    return xs + x0, ys + y0, d3[ys, xs]


def _level_input(img: NDArray, Y: NDArray, c: ClutterConfig, se: str, size_px: int
                 ) -> NDArray:
    """``Y'`` of one level: ``Y`` as float32 (a uint8 ``Y`` stays uint8: the CFAR's products
    take it as it is, the same values without a float copy), or ``max(0, 2 Y - BH_large)``
    (float32) when ``large_px``."""
    Y = np.asarray(Y)
    if not (Y.dtype == np.uint8 and Y.ndim == 2 and Y.size and not c.large_px):
        Y = _as_f32(Y)
    if np.asarray(img).shape[:2] != Y.shape:
        raise ValueError(f"image shape {np.asarray(img).shape} differs from Y shape {Y.shape}")
    if c.large_px:
        big = bottom_hat(img, se=se, size_px=c.large_px)
        Y = cv2.addWeighted(Y, 2.0, big, -1.0, 0.0)
        cv2.max(Y, 0.0, dst=Y)
    return Y


def _apply(Y: NDArray, g: NDArray[np.float32], pool: ThreadPoolExecutor | None,
           out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
    """``z = g Y`` float32 (a new array, or ``out`` when it is a C-contiguous float32 array of
    the shape; ``Y`` float32 or uint8; with ``pool``, the lower rows on its worker)."""
    ok = (out is not None and out.shape == Y.shape and out.dtype == np.float32
          and out.flags.c_contiguous and out.flags.writeable)
    z = out if ok else np.empty(Y.shape, np.float32)
    in_two(pool, Y.shape[0],
           lambda a, e: cv2.multiply(Y[a:e], g[a:e], dst=z[a:e], dtype=cv2.CV_32F), align=2)
    return z


@dataclass(frozen=True)
class _Mask:
    """The gates of one level (edge, texture, border): ``m`` at half resolution with its
    quarter-resolution area average ``ms`` and its (H/2, W) widening ``mh`` (``half``: the
    fast path of :func:`_gain_half`), or ``m`` at full resolution (the generic path). On the
    fast path also what the CFAR needs of the gates alone, made once per gate update: the
    clear-sky count ``tot_m = sum ms`` and the ring count ``den = max(ring(ms), 1e-3 (wd^2 -
    gd^2))``."""

    half: bool
    m: NDArray[np.float32]
    ms: NDArray[np.float32] | None = None
    mh: NDArray[np.float32] | None = None
    tot_m: float = 0.0
    den: NDArray[np.float32] | None = None


def _fast_path(shape: tuple[int, int], c: ClutterConfig) -> bool:
    """Whether the gates' grids nest exactly in the half-resolution grid (:func:`_gain_half`)."""
    H, W = shape
    q = max(2 ** c.levels, c.cfar_decimate)
    return (c.cfar_decimate in (2, 4) and bool(c.cfar_window_px) and c.border_px % 2 == 0
            and c.levels >= 1 and H % q == 0 and W % q == 0)


def _level_mask(img: NDArray, shape: tuple[int, int], c: ClutterConfig) -> _Mask:
    """The gates of one level: edge gate, texture gate and border guard (module docstring)."""
    H, W = shape
    if not _fast_path(shape, c):
        mask = None
        if c.grad_thr_grey_px > 0:
            mask = edge_gate(img, levels=c.levels, grad_thr_grey_px=c.grad_thr_grey_px,
                             gate_radius_px=c.gate_radius_px, guard_px=c.gate_guard_px)
        if c.texture_k > 0:
            mt = texture_gate(img, mask, texture_k=c.texture_k, window_px=c.texture_window_px,
                              guard_px=c.texture_guard_px)
            mask = mt if mask is None else cv2.multiply(mask, mt)
        if c.border_px:
            if mask is None:
                mask = np.ones(shape, np.float32)
            b = c.border_px
            mask[:b] = 0.0
            mask[-b:] = 0.0
            mask[:, :b] = 0.0
            mask[:, -b:] = 0.0
        return _Mask(False, mask)                 # type: ignore[arg-type]
    h2, w2 = H // 2, W // 2
    q1 = cv2.pyrDown(_as_f32(img))
    q2 = cv2.pyrDown(q1)                     # shared by the edge gate and the texture band
    m = np.ones((h2, w2), np.float32)
    if c.grad_thr_grey_px > 0:
        # = edge_strength(q1, levels - 1) / 2 (grey levels per full-res pixel); the scalings
        # are powers of two, so the result is the same to the bit
        if c.levels >= 2:
            G = edge_strength(q2, levels=c.levels - 2)
            cv2.multiply(G, 0.25, dst=G)
        else:
            G = edge_strength(q1, levels=0)
            cv2.multiply(G, 0.5, dst=G)
        G = _gate_max(G, c.gate_radius_px, c.gate_guard_px, c.levels)
        m = cv2.resize((G < c.grad_thr_grey_px).astype(np.float32), (w2, h2),
                       interpolation=cv2.INTER_NEAREST)
    if c.texture_k > 0:
        T = _texture_from_half(q1, c.texture_window_px, c.texture_guard_px, q2)
        nz = cv2.countNonZero(m)
        vals = T.ravel() if nz == m.size or nz < 16 else T[m > 0]    # all sky: no masked copy
        ref = float(np.percentile(vals[::8], 25))
        cv2.multiply(m, (T < c.texture_k * max(ref, 1e-6)).astype(np.float32), dst=m)
    if c.border_px:
        b = c.border_px // 2
        m[:b] = 0.0
        m[-b:] = 0.0
        m[:, :b] = 0.0
        m[:, -b:] = 0.0
    ms = cv2.resize(m, (W // 4, H // 4), interpolation=cv2.INTER_AREA) if c.cfar_decimate == 4 else m
    wd, gd = _cfar_windows(c.cfar_window_px, c.cfar_guard_px, c.cfar_decimate)
    den = _ring_mean(ms, wd, gd)
    cv2.max(den, 1e-3 * (wd * wd - gd * gd), dst=den)
    return _Mask(True, m, ms, cv2.resize(m, (W, h2), interpolation=cv2.INTER_NEAREST),
                 float(cv2.sumElems(ms)[0]), den)


def _cfar_windows(window_px: int, guard_px: int, d: int) -> tuple[int, int]:
    """The CFAR window and guard sides ``(wd, gd)`` (odd) on the grid reduced ``d`` times."""
    wd = max(3, (window_px // d) | 1)
    gd = max(1, (guard_px // d) | 1)
    return wd, (wd - 2 if gd >= wd else gd)


def _level_cfar(Y: NDArray, mask: _Mask, c: ClutterConfig, buf: dict | None,
                pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The gain ``g = m / max(s, s_floor)`` of one level given its gates (``z = g Y``)."""
    if not mask.half:
        return cfar_gain(Y, mask.m, window_px=c.cfar_window_px, guard_px=c.cfar_guard_px,
                         decimate=c.cfar_decimate, floor_fraction=c.floor_fraction)
    return _gain_half(Y, mask, c, buf, pool)


def _gain_half(Y: NDArray, mask: _Mask, c: ClutterConfig,
               buf: dict[str, NDArray[np.float32]] | None = None,
               pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The censored CFAR gain with the gates kept at half resolution (same result as the
    generic path, fewer full-resolution passes): valid when the gates' grids nest exactly in
    the half-res grid (:func:`_fast_path`: image sides divisible by ``2^levels`` and the CFAR
    factor, even border, ``cfar_decimate`` 2 or 4)."""
    H, W = Y.shape
    h2, w2 = H // 2, W // 2
    m, mh = mask.m, mask.mh
    if buf is None:
        buf = {}
    for name in ("y2", "inv"):
        if name not in buf or buf[name].shape != Y.shape:
            buf[name] = np.empty(Y.shape, np.float32)
    Y2 = buf["y2"]
    # a uint8 Y (the enhancer's morphology of a uint8 frame): its squares are exact in float32
    in_two(pool, H, lambda a, e: cv2.multiply(Y[a:e], Y[a:e], dst=Y2[a:e], dtype=cv2.CV_32F),
           align=2)
    y2s = cv2.resize(Y2, (w2, h2), interpolation=cv2.INTER_AREA)
    cv2.multiply(y2s, m, dst=y2s)            # = area(m_full Y^2): m_full is constant on 2x2 blocks
    d = c.cfar_decimate
    if d == 4:
        y2s = cv2.resize(y2s, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
    tot_m = mask.tot_m
    g_rms = float(np.sqrt(cv2.sumElems(y2s)[0] / tot_m)) if tot_m > 0 else 0.0
    floor = max(c.floor_fraction * g_rms, 1e-6)
    wd, gd = _cfar_windows(c.cfar_window_px, c.cfar_guard_px, c.cfar_decimate)
    num = _ring_mean(y2s, wd, gd)
    var = cv2.divide(num, mask.den)
    cv2.max(var, floor * floor, dst=var)
    inv = cv2.resize(cv2.pow(var, -0.5), (W, H), dst=buf["inv"], interpolation=cv2.INTER_LINEAR)
    # inv *= m_full: m is constant on 2x2 blocks, so it is widened only (h2, W) and broadcast
    # over each row pair (the same products as with the full-resolution mask, one pass less)

    def gate(a: int, e: int) -> None:        # rows a..e-1 (a, e even): g = inv m_full
        i3 = inv[a:e].reshape(-1, 2, W)
        np.multiply(i3, mh[a // 2:e // 2, None, :], out=i3)

    in_two(pool, H, gate, align=2)
    return inv


class ClutterFilter:
    """Stage object: ``step(img, Y) -> z`` via :func:`clutter_measure`, reusing scratch buffers.

    With ``cfg.gate_every = n > 1`` (default 4) the gates of every level (edge and texture
    gates, border) are computed on every ``n``-th frame, and on any frame with
    ``refresh=True`` (the stabiliser re-based its reference), and kept for the frames
    between; the censored CFAR scales are computed on every frame (kept too, they cost the
    faint targets a third of their detections at 30 % cloud). The coarse levels' gates are
    also computed anew after a frame where those levels saw a resolved object stronger than
    ``cfg.gate_refresh_z``: a resolved aircraft growing near closest approach outgrows kept
    gates and is declared on its rim. Measured in ``docs/clutter.md`` (sessions 4 and 5):
    2.6 ms less per 1024x768 frame at ``n = 4`` on skies without such an object, the same
    Pd and false alarms on the cloud study and the demo. ``gate_updates`` counts the
    frames that computed every level's gates.

    ``parallel = True`` runs the coarse levels, and half the rows of the full-resolution
    element-wise passes, on a worker thread (the same result; :class:`saa.pipeline.pipeline.Pipeline`
    decides, default False).
    """

    def __init__(self, cfg: ClutterConfig | None = None, *, se: str = "lines", size_px: int = 5,
                 morph: Callable[[NDArray], NDArray[np.float32]] | None = None,
                 parallel: bool = False) -> None:
        self.cfg = cfg or ClutterConfig()
        self.se, self.size_px, self.morph = se, size_px, morph
        self.parallel = parallel
        self._buf: dict = {}
        self._pool: ThreadPoolExecutor | None = None
        self.reset()

    def step(self, img: NDArray, Y: NDArray, *, refresh: bool = False,
             out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """The clutter-normalised output of one frame (a new array, or ``out`` when it is a
        C-contiguous float32 array of the shape: written there, no copy); ``refresh`` forces
        new gates (``gate_every``)."""
        Y = np.asarray(Y)
        par = bool(self.parallel)
        if par and self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="saa-clutter")
        kept = self._kept
        if refresh or kept is None or self._age >= self.cfg.gate_every or self._shape != Y.shape[:2]:
            kept = None
        elif kept.resolved_z > self.cfg.gate_refresh_z:
            kept = dataclasses.replace(kept, coarse=None)     # a resolved object: new coarse gates
        z, self._kept = _front(img, Y, self.cfg, self.morph, self.se, self.size_px, self._buf,
                               self._pool if par else None, kept, out)
        self._shape = Y.shape[:2]
        self._age = 1 if kept is None else self._age + 1
        self.gate_updates += kept is None
        return z

    def __getstate__(self) -> dict:
        """Picklable (:class:`saa.pipeline.forked.Forked` hands the state back): without the worker pool."""
        state = self.__dict__.copy()
        state["_pool"] = None
        state["_buf"] = {}                        # scratch only: made again on first use
        return state

    def reset(self) -> None:
        """Forget the kept gates (the next frame computes new ones) and zero ``gate_updates``."""
        self._kept: _Kept | None = None
        self.gate_updates = 0
        self._age = 0
        self._shape: tuple[int, ...] = ()
