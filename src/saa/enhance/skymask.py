"""Sky mask: find the ground / terrain below the horizon so no target is declared on it.

Terrain (trees, buildings, fields, water) is textured and bright-or-dark against the sky, and
morphological detectors light up on it. This stage finds, in every image column, the row where
the sky ends, and returns a boolean mask, ``True`` where detections are allowed. Per frame, on
a coarse grid of ``block_px`` cells:

1. Texture ``T`` per cell: mean ``|Laplacian|`` of the image reduced 4x by area averaging, then
   opened and closed with a 3x3 square (details under ~12 px, such as a target, a pole or a
   wire, never read as terrain). The Laplacian is zero on the sky's smooth ramp.
2. Brightness ``I`` per cell; the sky is a line in the row, ``s(r) = a + b r``, fitted robustly
   to the per-row medians of the cells a texture-only first pass calls sky; anomaly
   ``A = |I - s(r)|``. With ``sky_line_from_top`` (compressed-video profile) a second line is
   fitted to the upper half of those rows, then refitted to the cells within ``A_min`` of it, so
   smooth dark ground taken for sky does not drag the line down to itself; its boundary is
   used only in the columns whose plain boundary step 4b removed. The plain line judges rows
   down to ``hi + line_reach (hi - lo)``, ``lo..hi`` the rows of its sky cells; below, ``A = 0``
   (a line through a sliver of sky above a cloud deck says nothing of the haze far below it).
3. Groundness ``g = max(T / T_thr, A / A_thr)``, ``T_thr = max(k_T T_sky, T_min)``,
   ``A_thr = max(k_A sigma, A_min)``; smoothed in time (``temporal_alpha``).
4. Per column ``c`` the boundary ``b_c`` (sky cells from the top) minimises

   .. math:: J_c(b) = \\sum_{r<b} w_s \\,\\mathrm{clip}(g_{rc} - 1, 0, 1)
                    + \\sum_{r \\ge b} \\mathrm{clip}(2 (1 - g_{rc}), 0, 1)

   (ground called sky costs up to ``w_s > 1``, sky called ground up to 1; the caps keep one
   odd cell from outweighing its column). Two cumulative sums solve the whole grid at once.
5. The boundary is median-filtered across columns (``smooth_cols``), closed over ``spike_cols``
   columns (a large target above the horizon is not ground), interpolated to pixel columns
   and raised by ``margin_px``: ``mask[y, x] = y < B(x) - margin``.

A camera pointed at open sky gives an all-True mask. After Ettinger et al., "Vision-guided
flight stability and control for micro air vehicles", Advanced Robotics 17(7), 2003 (sky /
ground separation per column; the criterion here is texture plus brightness).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.validate import check_range


@dataclass(frozen=True)
class SkyMaskConfig:
    """Sky-mask settings.

    Attributes
    ----------
    enabled : bool
        False: the mask is all True (detect everywhere).
    detect_below_horizon : bool
        True: the mask is computed (``boundary_px`` is available) but detections are allowed
        everywhere.
    block_px : int
        Grid cell size (pixels, multiple of 4).
    texture_k : float
        ``k_T``: texture threshold as a multiple of the sky texture.
    texture_min : float
        ``T_min``: floor of the texture threshold (grey levels per pixel at 1/4 scale).
    brightness_k : float
        ``k_A``: brightness-anomaly threshold in robust sky spreads.
    brightness_min : float
        ``A_min``: floor of the brightness threshold (grey levels).
    sky_weight : float
        ``w_s``: cost weight for calling a ground-like cell sky.
    smooth_cols : int
        Median filter length across grid columns (odd; 1 = none).
    spike_cols : int
        Width (grid columns) of the 1-D grey closing of the boundary that removes narrow
        upward spikes of "ground" (a large target or a cloud edge over a column); real
        terrain narrower than this is lost too. 1 = none.
    margin_px : float
        The mask ends this far above the found boundary (tree tops, codec smear).
    border_px : int
        A strip this wide along the image edges is never sky (the morphology and the
        stabiliser's warp are unreliable there; on the Halmstad clips most persistent false
        alarms sat within a few pixels of an edge). Applies with ``detect_below_horizon`` too.
    temporal_alpha : float
        EMA weight of the newest frame's groundness (1 = no memory).
    min_ground_fraction : float
        A column's boundary stands only if at least this fraction of its cells below the
        boundary are ground-like (``g > 1``) and its bottom cell is: terrain fills the image
        below the horizon, whereas the underside of a cloud has clear sky beneath it (step 4b).
    update_every : int
        Recompute every N frames (the mask is reused in between).
    sky_line_from_top : bool
        Fit the sky's brightness line from the upper half of the first-pass sky rows (step 2).
    line_reach : float
        The brightness line fitted to sky rows ``lo..hi`` judges the rows down to
        ``hi + line_reach * (hi - lo)`` (step 2); below them only texture is evidence of ground.
        The line from the top (``sky_line_from_top``) is not limited.
    """

    enabled: bool = True
    detect_below_horizon: bool = False
    block_px: int = 8
    texture_k: float = 4.0
    texture_min: float = 1.5
    brightness_k: float = 6.0
    brightness_min: float = 20.0
    sky_weight: float = 4.0
    smooth_cols: int = 3
    spike_cols: int = 5
    margin_px: float = 4.0
    border_px: int = 8
    temporal_alpha: float = 0.5
    update_every: int = 1
    min_ground_fraction: float = 0.6
    sky_line_from_top: bool = False
    line_reach: float = 1.0

    def __post_init__(self) -> None:
        check_range("block_px", self.block_px, 4, 256, integer=True)
        if self.block_px % 4:
            raise ValueError(f"block_px must be a multiple of 4, got {self.block_px}")
        check_range("texture_k", self.texture_k, 1.0, 100.0)
        check_range("texture_min", self.texture_min, 0.0, 255.0)
        check_range("brightness_k", self.brightness_k, 0.0, 100.0)
        check_range("brightness_min", self.brightness_min, 0.0, 255.0, lo_open=True)
        check_range("min_ground_fraction", self.min_ground_fraction, 0.0, 1.0)
        check_range("sky_weight", self.sky_weight, 0.0, 100.0, lo_open=True)
        check_range("smooth_cols", self.smooth_cols, 1, 99, integer=True)
        if self.smooth_cols % 2 == 0:
            raise ValueError(f"smooth_cols must be odd, got {self.smooth_cols}")
        check_range("spike_cols", self.spike_cols, 1, 99, integer=True)
        check_range("margin_px", self.margin_px, 0.0, 1e4)
        check_range("border_px", self.border_px, 0, 10_000, integer=True)
        check_range("temporal_alpha", self.temporal_alpha, 0.0, 1.0, lo_open=True)
        check_range("update_every", self.update_every, 1, 10_000, integer=True)
        check_range("line_reach", self.line_reach, 0.0, 1e4)


def _grid_shape(h: int, w: int, block_px: int) -> tuple[int, int]:
    return max(1, int(round(h / block_px))), max(1, int(round(w / block_px)))


def cell_features(image: NDArray[np.uint8], *, block_px: int = 8) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Texture ``T`` and brightness ``I`` per grid cell, each ``(rows, cols)`` float32.

    ``T`` is the area mean over the cell of ``|d/dx| + |d/dy|`` (central differences, in grey
    levels per pixel) of the image reduced 4x by area averaging; ``I`` is the cell's mean.
    """
    if image.ndim != 2:
        raise ValueError(f"cell_features: image must be 2-D, got shape {image.shape}")
    h, w = image.shape
    gr, gc = _grid_shape(h, w, block_px)
    small = area_quarter(image)
    # open then close (3x3 at 1/4 scale = 12 px): removes few-pixel targets of both polarities,
    # keeps edges and extended texture, so a target never reads as terrain.
    k = np.ones((3, 3), np.uint8)
    small = cv2.morphologyEx(cv2.morphologyEx(small, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k).astype(np.float32)
    # |Laplacian|: zero on smooth brightness ramps (the sky darkening towards the horizon),
    # large on texture (trees, buildings) and on both sides of a step edge (the horizon).
    grad = np.abs(cv2.Laplacian(small, cv2.CV_32F, ksize=1, borderType=cv2.BORDER_REPLICATE))
    T = cv2.resize(grad, (gc, gr), interpolation=cv2.INTER_AREA)
    I = cv2.resize(small, (gc, gr), interpolation=cv2.INTER_AREA)
    return T.reshape(gr, gc), I.reshape(gr, gc)


def area_quarter(image: NDArray[np.uint8], *, band_rows: int = 128) -> NDArray[np.uint8]:
    """``cv2.resize(image, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)``.

    When 4 divides both sides, OpenCV's result is ``round(S / 16)`` (ties to even), ``S`` the
    sum of each 4x4 block. Here ``S / 16`` comes exactly from two 2x area reductions in float32
    (each sum of 4 and its quarter are exact in float32 for sums up to 4080), the first one band
    of ``band_rows`` rows at a time (the band's float copy stays in the cache), and is rounded
    by ``cv2.convertScaleAbs`` (ties to even): the same bytes, 1.3x faster at 5 MP and a few
    per cent at 0.8 MP (OpenCV's 2x area reduction is vectorised, its 4x one is not;
    ``scripts/kernel_ab.py``). Other sizes: ``cv2.resize`` itself.
    """
    h, w = image.shape
    if h % 4 or w % 4:
        return cv2.resize(image, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
    band = max(4, band_rows - band_rows % 4)
    half = np.empty((h // 2, w // 2), np.float32)
    for a in range(0, h, band):
        e = min(a + band, h)
        cv2.resize(image[a:e].astype(np.float32), (w // 2, (e - a) // 2), dst=half[a // 2:e // 2],
                   interpolation=cv2.INTER_AREA)
    return cv2.convertScaleAbs(cv2.resize(half, (w // 4, h // 4), interpolation=cv2.INTER_AREA))


def _column_boundary(g: NDArray[np.float32], sky_weight: float) -> NDArray[np.int64]:
    """Per column, the number of sky cells from the top minimising ``J_c(b)`` (step 4)."""
    cs = sky_weight * np.clip(g - 1.0, 0.0, 1.0)        # cost if called sky (capped: one odd cell
    #                                                     never outweighs a column of sky below it)
    cg = np.clip(2.0 * (1.0 - g), 0.0, 1.0)             # cost if called ground
    rows = g.shape[0]
    zero = np.zeros((1, g.shape[1]), g.dtype)
    above = np.vstack([zero, np.cumsum(cs, axis=0)])    # sum_{r<b} cs, b = 0..rows
    below = np.vstack([np.cumsum(cg[::-1], axis=0)[::-1], zero])  # sum_{r>=b} cg
    J = above + below
    # ties: prefer the largest b (more sky) -> argmin on the reversed axis
    return (rows - np.argmin(J[::-1], axis=0)).astype(np.int64)


def _sky_line_from_top(I: NDArray[np.float32], sky: NDArray[np.bool_], near: float
                       ) -> tuple[NDArray[np.float64], float, tuple[int, int]]:
    """:func:`_sky_line` fitted first to the upper half of the sky rows, then to the sky cells
    within ``near`` grey levels of that line (step 2, ``sky_line_from_top``)."""
    rows = np.flatnonzero(sky.any(axis=1))
    if len(rows) < 4:
        return _sky_line(I, sky)
    upper = sky.copy()
    upper[rows[len(rows) // 2]:] = False
    line, _, _ = _sky_line(I, upper)
    keep = sky & (np.abs(I - line[:, None].astype(np.float32)) <= near)
    return _sky_line(I, keep if keep.any() else sky)


def _sky_line(I: NDArray[np.float32], sky: NDArray[np.bool_]) -> tuple[NDArray[np.float64], float, tuple[int, int]]:
    """Robust straight-line fit of sky brightness against row: (s(r) per row, sigma,
    (lo, hi) the first and last row holding a sky cell)."""
    rows = I.shape[0]
    cnt_all = sky.sum(axis=1)
    have = cnt_all > 0
    if not have.any():
        return np.full(rows, float(np.median(I))), float("inf"), (0, rows - 1)
    # per-row median of the sky cells: sort each row with non-sky cells pushed to +inf
    srt = np.sort(np.where(sky, I, np.inf), axis=1)[have]
    c = cnt_all[have]
    lo, hi = (c - 1) // 2, c // 2
    ar = np.arange(len(c))
    mm = 0.5 * (srt[ar, lo] + srt[ar, hi]).astype(float)
    rr, ww = np.flatnonzero(have).astype(float), c.astype(float)
    keep = np.ones(len(rr), bool)
    coef = np.array([0.0, float(np.median(mm))])
    for _ in range(2):
        if keep.sum() >= 2 and np.ptp(rr[keep]) > 0:
            coef = np.polyfit(rr[keep], mm[keep], 1, w=np.sqrt(ww[keep]))
        else:
            coef = np.array([0.0, float(np.median(mm[keep]))])
        res = mm - np.polyval(coef, rr)
        mad = float(np.median(np.abs(res[keep]))) * 1.4826 + 1e-6
        keep = np.abs(res) <= 3.0 * mad + 1.0
    line = np.polyval(coef, np.arange(rows, dtype=float))
    resid = (I - line[:, None])[sky]                   # float64, row-major: I[sky] - line[row]
    sigma = float(np.median(np.abs(resid - np.median(resid)))) * 1.4826 if resid.size else float("inf")
    support = np.flatnonzero(have)
    return line, sigma, (int(support[0]), int(support[-1]))


def line_reach_row(support: tuple[int, int], reach: float | None) -> float:
    """The last row the sky line judges: ``hi + reach (hi - lo)`` (``inf`` for ``reach=None``).

    Examples
    --------
    >>> line_reach_row((0, 2), 1.0), line_reach_row((4, 20), 0.5), line_reach_row((0, 2), None)
    (4.0, 28.0, inf)
    """
    lo, hi = support
    return float("inf") if reach is None else hi + reach * (hi - lo)


def groundness(
    image: NDArray[np.uint8],
    *,
    block_px: int = 8,
    texture_k: float = 4.0,
    texture_min: float = 1.5,
    brightness_k: float = 6.0,
    brightness_min: float = 20.0,
    sky_weight: float = 4.0,
    sky_texture_prior: float | None = None,
    sky_line_from_top: bool = False,
    line_reach: float | None = None,
    features: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None,
) -> tuple[NDArray[np.float32], float]:
    """Groundness ``g`` per grid cell (steps 1-3 of the module docstring).

    Returns ``(g (rows, cols) float32, T_sky)``. ``sky_texture_prior`` (a running ``T_sky``
    from earlier frames) caps this frame's sky texture at 1.25 times the prior, so a view of
    terrain only is not taken for sky; without it, a frame textured everywhere has no
    reference and reads as sky. ``sky_line_from_top``: the sky line of step 2 is fitted
    from the upper sky rows (:func:`_sky_line_from_top`). ``line_reach``: rows below
    :func:`line_reach_row` of the line's sky rows have ``A = 0`` (None: the line judges every
    row). ``features``: this image's :func:`cell_features`, when already computed.
    """
    T, I = features if features is not None else cell_features(image, block_px=block_px)
    rows = T.shape[0]
    t_sky_guess = max(float(np.percentile(T, 25)), 1e-3)
    if sky_texture_prior is not None:
        t_sky_guess = min(t_sky_guess, 1.25 * sky_texture_prior)
    t_thr = max(texture_k * t_sky_guess, texture_min)
    g1 = (T / t_thr).astype(np.float32)
    b1 = _column_boundary(g1, sky_weight)
    sky1 = np.arange(rows)[:, None] < b1[None, :]
    if not sky1.any():
        return g1, t_sky_guess
    t_sky = max(float(np.median(T[sky1])), 1e-3)
    if sky_texture_prior is not None:
        t_sky = min(t_sky, 1.25 * sky_texture_prior)
    t_thr = max(texture_k * t_sky, texture_min)
    if brightness_k <= 0:
        return (T / t_thr).astype(np.float32), t_sky
    line, sigma, support = _sky_line_from_top(I, sky1, brightness_min) if sky_line_from_top else _sky_line(I, sky1)
    a_thr = max(brightness_k * sigma, brightness_min)
    A = np.abs(I - line[:, None].astype(np.float32))
    # the line from the top is not limited: it is asked only for columns the plain fit left all
    # sky, and its evidence for a smooth field below trees is that very extrapolation
    last = line_reach_row(support, None if sky_line_from_top else line_reach)
    if last < rows - 1:
        A[int(np.floor(last)) + 1:] = 0.0
    return np.maximum(T / t_thr, A / a_thr).astype(np.float32), t_sky


def ground_supported(g: NDArray[np.float32], b: NDArray[np.float32], min_fraction: float) -> NDArray[np.float32]:
    """Step 4b: keep a column's boundary only where the cells below it are mostly ground.

    A column whose "ground" is mostly sky-like cells, or whose bottom cell is sky-like,
    is the underside of a cloud (or a target, or a cloud edge) above clear sky, not
    terrain: its boundary is removed (``b = rows``, all sky).

    Examples
    --------
    >>> g = np.zeros((6, 2), np.float32); g[4:, 0] = 2.0; g[1:3, 1] = 2.0   # ground | cloud
    >>> ground_supported(g, np.array([4.0, 1.0], np.float32), 0.6).tolist()
    [4.0, 6.0]
    """
    rows = g.shape[0]
    bi = np.clip(np.round(b).astype(int), 0, rows)
    below = np.arange(rows)[:, None] >= bi[None, :]
    n_below = below.sum(axis=0)
    ground = g > 1.0
    frac = (below & ground).sum(axis=0) / np.maximum(n_below, 1)
    ok = (n_below > 0) & (frac >= min_fraction) & ground[-1]
    return np.where(ok, b, np.float32(rows)).astype(np.float32)


def boundary_to_mask(boundary_px: NDArray[np.float64], shape: tuple[int, int], *, margin_px: float = 0.0) -> NDArray[np.bool_]:
    """``mask[y, x] = y < B(x) - margin`` from per-pixel-column boundary rows ``B`` (W,)."""
    h, w = shape
    lim = np.asarray(boundary_px, dtype=np.float32).reshape(1, w) - np.float32(margin_px)
    return np.arange(h, dtype=np.float32)[:, None] < lim


def sky_mask(image: NDArray[np.uint8], *, cfg: "SkyMaskConfig | None" = None) -> NDArray[np.bool_]:
    """Single-frame sky mask (no temporal memory): ``(H, W)`` bool, True = sky.

    Examples
    --------
    >>> img = np.full((64, 64), 180, np.uint8)
    >>> img[40:] = np.random.default_rng(0).integers(0, 120, (24, 64))  # textured ground
    >>> m = sky_mask(img)
    >>> bool(m[8:20, 8:-8].all()), bool(m[40:].any()), bool(m[:8].any())
    (True, False, False)
    """
    return SkyMasker(cfg or SkyMaskConfig()).step(image)


class SkyMasker:
    """Stateful sky mask: EMA of groundness over frames, recomputed every ``update_every``.

    ``step(image uint8 (H, W)) -> mask (H, W) bool`` (True = sky, detections allowed; a
    read-only array, the same one while the mask is unchanged); ``boundary_px`` holds the last
    per-column boundary row (W,) float32.
    """

    def __init__(self, cfg: SkyMaskConfig | None = None) -> None:
        self.cfg = cfg or SkyMaskConfig()
        self.reset()

    def reset(self) -> None:
        self._g: NDArray[np.float32] | None = None
        self._g_top: NDArray[np.float32] | None = None
        self._mask: NDArray[np.bool_] | None = None
        self._out: NDArray[np.bool_] | None = None
        self._n = 0
        self._t_sky: float | None = None
        self.boundary_px: NDArray[np.float32] | None = None

    def step(self, image: NDArray[np.uint8], *, refresh: bool = False) -> NDArray[np.bool_]:
        """The mask of ``image``; recomputed every ``update_every`` frames, and whenever
        ``refresh`` (the pipeline passes the stabiliser's re-basing: the reused mask would be
        in the old reference's coordinates)."""
        if image.ndim != 2 or image.dtype != np.uint8:
            raise ValueError(f"SkyMasker.step: image must be 2-D uint8, got {image.dtype} {image.shape}")
        c = self.cfg
        h, w = image.shape
        if not c.enabled:
            self._n += 1
            if self._out is None or self._out.shape != (h, w):
                self._out = np.ones((h, w), bool)
                self._out.flags.writeable = False
            return self._out
        if refresh:
            self._n = 0
        if self._mask is not None and self._mask.shape == (h, w) and self._n % c.update_every:
            self._n += 1
            return self._mask_out()
        kw = dict(block_px=c.block_px, texture_k=c.texture_k, texture_min=c.texture_min,
                  brightness_k=c.brightness_k, brightness_min=c.brightness_min,
                  sky_weight=c.sky_weight, sky_texture_prior=self._t_sky, line_reach=c.line_reach)
        feats = cell_features(image, block_px=c.block_px)
        g, t_sky = groundness(image, features=feats, **kw)  # type: ignore[arg-type]
        # slow running sky texture (about 20 updates of memory)
        self._t_sky = t_sky if self._t_sky is None else 0.95 * self._t_sky + 0.05 * t_sky
        self._g = self._smooth(self._g, g)
        b = _column_boundary(self._g, c.sky_weight).astype(np.float32)
        b = ground_supported(self._g, b, c.min_ground_fraction)
        if c.sky_line_from_top:
            # only where the ground-below check removed a column's boundary (all sky) is the
            # line from the top asked: a field under trees. Elsewhere the plain fit stands (a
            # thermal sky darkens steeply just above the horizon: a line from the top would
            # call that band ground).
            g_top, _ = groundness(image, features=feats, sky_line_from_top=True, **kw)  # type: ignore[arg-type]
            self._g_top = self._smooth(self._g_top, g_top)
            b_top = ground_supported(self._g_top, _column_boundary(self._g_top, c.sky_weight).astype(np.float32),
                                     c.min_ground_fraction)
            b = np.where(b >= self._g.shape[0], b_top, b).astype(np.float32)
        if c.smooth_cols > 1 and b.size >= c.smooth_cols:
            b = cv2.medianBlur(b.reshape(1, -1), c.smooth_cols).reshape(-1) if c.smooth_cols <= 5 else \
                _median1d(b, c.smooth_cols)
        if c.spike_cols > 1:
            k = np.ones((1, c.spike_cols), np.uint8)
            b = cv2.morphologyEx(b.reshape(1, -1), cv2.MORPH_CLOSE, k, borderType=cv2.BORDER_REPLICATE).reshape(-1)
        gr, gc = self._g.shape
        cell_h, cell_w = h / gr, w / gc
        # a column of b sky cells ends at row b * cell_h (pixel edge) -> centre coordinates - 0.5
        xc = (np.arange(gc) + 0.5) * cell_w - 0.5
        bnd = np.where(b >= gr, np.float32(h + c.margin_px + 1), b * cell_h - 0.5)
        # interpolate in pixel columns, taking the higher boundary near a step (conservative)
        xs = np.arange(w, dtype=np.float32)
        lin = np.interp(xs, xc, bnd)
        nearest = bnd[np.clip(np.floor(xs / cell_w).astype(int), 0, gc - 1)]
        new_b = np.minimum(lin, nearest).astype(np.float32)
        if (self._mask is None or self._mask.shape != (h, w) or self.boundary_px is None
                or not np.array_equal(new_b, self.boundary_px)):
            # the boundary moves by whole cells: most frames reuse the last mask
            self._mask = boundary_to_mask(new_b, (h, w), margin_px=c.margin_px)
            self._out = None
        self.boundary_px = new_b
        self._n += 1
        return self._mask_out()

    def _smooth(self, prev: NDArray[np.float32] | None, g: NDArray[np.float32]) -> NDArray[np.float32]:
        """Exponential moving average of the groundness (step 3)."""
        if prev is None or prev.shape != g.shape:
            return g
        a = self.cfg.temporal_alpha
        return (a * g + (1.0 - a) * prev).astype(np.float32)

    def _mask_out(self) -> NDArray[np.bool_]:
        """The mask with the border strip cleared, read-only (built once per mask)."""
        assert self._mask is not None
        if self._out is None:
            out = np.ones_like(self._mask) if self.cfg.detect_below_horizon else self._mask.copy()
            b = self.cfg.border_px
            if b:
                out[:b] = False
                out[-b:] = False
                out[:, :b] = False
                out[:, -b:] = False
            out.flags.writeable = False
            self._out = out
        return self._out


def _median1d(b: NDArray[np.float32], k: int) -> NDArray[np.float32]:
    pad = np.pad(b, k // 2, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, k)
    return np.median(win, axis=1).astype(np.float32)
