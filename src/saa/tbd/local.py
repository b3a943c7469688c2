"""Tile-local HMM track-before-detect: a bank of local filters, one normaliser per tile.

The chapter's HMM filter (Algorithm 10.1) normalises its belief over the whole image, so its
single statistic answers "is there one target somewhere?" and the belief follows the strongest
persistent feature: one cloud corner captures all of it. Here the image is cut into
``T = t_y x t_x`` tiles of about ``tile_px`` pixels; the belief is propagated over the whole
image (a target crosses tile boundaries) but normalised, and tested, per tile ``t``::

    0.  alpha_0(p) = 1 / A_t,   gamma_0^t = 0                 (A_t: pixels of tile t)
    1.  abar_k(p)  = (1 - eps) sum_{a,b} T(a, b) alpha_{k-1}(p - (a, b)) + eps / A_t(p)
    2a. u_k(p)     = b_k(p) abar_k(p)
    2b. N_k^t      = sum_{p in t} u_k(p),        alpha_k(p) = u_k(p) / N_k^{t(p)}
    3.  gamma_k^t  = beta gamma_{k-1}^t + (1 - beta) ln N_k^t
        r_k^t      = (r_{k-1}^t + ln N_k^t) / 2                  (recent evidence)

``N_k^t`` is the predictive likelihood ratio of "one target in tile t" against "noise only", so
a clutter point leaves the other tiles alone and targets in different tiles are declared at
once: tile t declares when ``gamma_k^t > threshold`` and ``r_k^t >= r_min``
(:attr:`saa.detect.detector.DetectorConfig.recent_llr_min`), at its belief peak; the threshold
is calibrated for the maximum over the tiles. ``local_patch = "hmm"``: the symmetric patch of
:class:`~saa.tbd.hmm.HMMFilter`; ``"bank"``: the four biased patches of
:class:`~saa.tbd.bank.HMMFilterBank`, each with its own normalisers, maximum over branches.

Measurement model: the input is standardised by the clutter front end (zero in gated clutter);
zeros are ignored when the scale is estimated, so the share of gated pixels does not change the
model on the remaining clear sky: ``(m+, s+)`` the sigma-clipped mean and std of ``{y > 0}``,
``b(p) = exp(clip(mu (y(p) - m+) / s+ - mu^2 / 2, -c, min(c, llr_max)))``, ``y`` the input or,
with ``measurement.matched_px > 0``, its matched output (:func:`saa.tbd.measurement.matched_output`).
A second tiling, offset by half a tile, runs beside the first, so every target lies at least a
quarter tile inside a tile of one of them.

Re-basing (``shift``, the stabiliser's new reference): the belief is warped and renormalised per
tile, and each tile's ``gamma^t``, ``r^t`` and ``ln N^t`` go to the tile that now holds its belief
peak (:func:`carry_statistics`), so a target moved across a tile boundary keeps its evidence.

Empty tile rows (``TBDConfig.local_skip_empty``; a zero input has ``b = c_0 = b(0) < 1``): only
the tile rows from the first to the last with a non-zero input are propagated; the rest hold the
prior ``1 / A_t`` with its ``N^t = (c_0 A_img + A_pad) / A_t <= 1`` (image, padding pixels).

Implementation: a canvas padded to whole tiles per tiling (padding ``b = 1``); tile sums and factors by ``cv2.reduce``."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.buffers import Reusable
from ..core.threads import in_two
from ._buffers import ConstRows, aligned_empty
from .base import (
    TBDConfig,
    TBDFilter,
    TBDOutput,
    branch_kernels,
    check_frame,
    check_shape,
    gaussian_kernel,
    warp_state,
)
from .measurement import matched_output

#: Strongest tiles per tiling reported in :class:`LocalTBDOutput` (with their peaks).
TOP_TILES = 8

__all__ = ["LocalHMMFilter", "LocalTBDOutput", "positive_scale"]


def positive_scale(Y: NDArray[np.float32], *, stride_px: int = 2, clip_sigma: float = 4.0,
                   _buf: dict[str, NDArray[np.float32]] | None = None) -> tuple[float, float]:
    """Sigma-clipped mean and std of the positive values of ``Y[::s, ::s]``.

    Returns ``(1, 1)`` when fewer than two values are positive.

    Notes
    -----
    First pass over ``{y > 0}``, then two passes over ``{max(m - c s, 1e-30) < y <= m + c s}``
    (``c`` = ``clip_sigma``). Each pass zeroes the values outside its range
    (``cv2.threshold``, to-zero and inverse to-zero) and takes the count ``n``, the
    sum ``S`` and the sum of squares ``Q`` of the rest from one unmasked
    ``cv2.meanStdDev`` (zeros add nothing): ``m = S / n``, ``s^2 = Q / n - m^2``.
    The same statistics as a masked ``meanStdDev``, several times faster.

    Examples
    --------
    >>> Y = np.zeros((8, 8), np.float32); Y[::2, ::2] = 2.0; Y[1, ::2] = 4.0
    >>> m, s = positive_scale(Y, stride_px=1)       # 16 twos, 4 fours; zeros ignored
    >>> round(m, 6), round(s, 6)
    (2.4, 0.8)
    """
    view = Y[::stride_px, ::stride_px]
    buf = {} if _buf is None else _buf
    if "sub" not in buf or buf["sub"].shape != view.shape:
        buf["sub"] = aligned_empty(view.shape)
        buf["kept"] = aligned_empty(view.shape)
    sub, kept = buf["sub"], buf["kept"]
    np.copyto(sub, view)        # a strided copy (GIL released): 3x faster than a nearest resize
    size = float(sub.size)

    def stats(lo: float, hi: float | None) -> tuple[int, float, float]:
        cv2.threshold(sub, lo, 0.0, cv2.THRESH_TOZERO, dst=kept)          # keep y > lo
        if hi is not None:
            cv2.threshold(kept, hi, 0.0, cv2.THRESH_TOZERO_INV, dst=kept)  # keep y <= hi
        n = cv2.countNonZero(kept)
        if n < 2:
            return n, 0.0, 0.0
        mean, sd = cv2.meanStdDev(kept)
        a, d = float(mean[0, 0]), float(sd[0, 0])
        m = a * size / n
        return n, m, math.sqrt(max((d * d + a * a) * size / n - m * m, 0.0))

    n, m, s = stats(0.0, None)
    if n < 2:
        return 1.0, 1.0
    for _ in range(2):
        n2, m2, s2 = stats(max(m - clip_sigma * s, 1e-30), m + clip_sigma * s)
        if n2 < 2:
            break
        m, s = m2, s2
    return m, max(s, 1e-6 * max(1.0, abs(m)))


@dataclass(frozen=True)
class LocalTBDOutput(TBDOutput):
    """:class:`TBDOutput` plus the per-tile statistics and peaks.

    Attributes
    ----------
    tile_statistic : (T,) float64
        ``gamma_k^t`` (maximum over branches) of the :data:`TOP_TILES` strongest
        tiles of each tiling.
    tile_xy : (T, 2) float64
        Peak pixel (x, y) of each tile's belief (best branch of the tile),
        image coordinates.
    tile_branch : (T,) int64
        Best branch per tile.
    tile_peak : (T,) float64
        The tile belief at its peak pixel (posterior probability, the tile's beliefs
        sum to 1): near 1/A_t when the belief is diffuse, large when it holds a target.
    tile_px : int
        Tile side (the separation of two declarations, :func:`saa.detect.tiles.local_detections`).
    """

    tile_px: int = 64
    tile_statistic: NDArray[np.float64] = None  # type: ignore[assignment]
    tile_xy: NDArray[np.float64] = None  # type: ignore[assignment]
    tile_branch: NDArray[np.int64] = None  # type: ignore[assignment]
    tile_peak: NDArray[np.float64] = None  # type: ignore[assignment]
    tile_recent: NDArray[np.float64] = None  # type: ignore[assignment]


def _affine_exp(Y: NDArray[np.float32], b: NDArray[np.float32], scale: float, offset: float,
                lo: float, hi: float) -> None:
    """``b = exp(clip(scale Y + offset, lo, hi))`` into ``b`` (the likelihood ratio; ``scale > 0``).

    The upper clip is applied to ``Y`` first, ``min(Y, (hi - offset) / scale)`` (the same
    value up to rounding); OpenCV's ``min`` / ``max`` are faster than ``np.clip``.
    """
    cv2.min(Y, (hi - offset) / scale, dst=b)
    cv2.addWeighted(b, scale, b, 0.0, offset, dst=b)
    cv2.max(b, lo, dst=b)
    cv2.exp(b, dst=b)


def _col_sums(a: NDArray[np.float32]) -> NDArray[np.float64]:
    """Column sums of a float32 strip, accumulated in float64 (``cv2.reduce``, GIL released)."""
    return cv2.reduce(a, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()


def _row_sums(a: NDArray[np.float32]) -> NDArray[np.float64]:
    """Row sums of a float32 strip, accumulated in float64 (``cv2.reduce``, GIL released)."""
    return cv2.reduce(a, 1, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()


def _best(a: NDArray[np.float64], best_r: NDArray[np.intp] | None) -> NDArray[np.float64]:
    """Per tile (flattened), the value of ``a`` (branch, t_y, t_x) in the best branch ``best_r``
    (None: a single branch, its own values without index arrays)."""
    return a[0].ravel() if best_r is None else np.take_along_axis(a, best_r[None], 0)[0].ravel()


class _Grid:
    """One tiling: the belief of each branch on a padded canvas of whole tiles.

    Canvas pixel ``(i, j)`` is image pixel ``(i - oy, j - ox)``; canvas pixels
    outside the image get ``b = 1`` (no evidence either way), so tiles that
    overlap the image border are diluted, not biased.
    """

    def __init__(self, shape: tuple[int, int], tile: int, offset: int, nbranch: int) -> None:
        H, W = shape
        self.tile, self.off = tile, offset
        self.ty = -(-(H + offset) // tile)
        self.tx = -(-(W + offset) // tile)
        self.cshape = (self.ty * tile, self.tx * tile)
        self.pad = (offset, self.cshape[0] - H - offset, offset, self.cshape[1] - W - offset)
        self.u = [aligned_empty(self.cshape) for _ in range(nbranch)]
        self.spare = aligned_empty(self.cshape)
        self.gamma = np.zeros((nbranch, self.ty, self.tx), np.float64)
        self.log_norm = np.full((nbranch, self.ty, self.tx), np.nan)
        self.ln_avg = np.zeros((nbranch, self.ty, self.tx), np.float64)
        t, b = self.pad[0], self.pad[1]
        self._tile_row = np.arange(t, self.cshape[0] - b) // tile   # tile row of each image row
        # image pixels of each tile (the rest of its A_t = tile^2 pixels is padding)
        rows = np.bincount(self._tile_row, minlength=self.ty).astype(np.float64)
        cols = np.bincount(np.arange(offset, offset + W) // tile, minlength=self.tx).astype(np.float64)
        self.img_count = np.outer(rows, cols)
        self.prior_rows = ConstRows(self.cshape[0], 1.0 / (tile * tile))   # rows held at the prior

    def band(self, row_sums: NDArray[np.float64] | None) -> tuple[int, int]:
        """Tile rows ``[r0, r1)`` from the first to the last holding a non-zero input pixel,
        given the image's row sums (None: every tile row); ``(0, 0)`` when the input is zero."""
        if row_sums is None:
            return 0, self.ty
        nz = np.flatnonzero(row_sums)
        if nz.size == 0:
            return 0, 0
        return int(self._tile_row[nz[0]]), int(self._tile_row[nz[-1]]) + 1

    def expand(self, t: NDArray, dst: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """Per-tile values (t_y, t_x) -> canvas image, constant on each tile (exact)."""
        t = np.ascontiguousarray(t, dtype=np.float32)
        return cv2.resize(t, (self.cshape[1], self.cshape[0]), dst=dst,
                          interpolation=cv2.INTER_NEAREST)

    def _rows(self, t: NDArray) -> NDArray[np.float32]:
        """Per-tile values (t_y, t_x) repeated along each tile's columns: (t_y, 1, canvas width)
        float32, to broadcast over the canvas viewed as (t_y, tile, canvas width) (one long
        inner loop per canvas row, not one per tile row segment: 1.5x faster, same products)."""
        t = np.ascontiguousarray(t, dtype=np.float32)
        # each value repeated over its tile's columns (nearest-neighbour x tile: exact; OpenCV
        # releases the GIL that np.repeat holds, and the pipeline's other thread needs it)
        f = cv2.resize(t, (self.cshape[1], t.shape[0]), interpolation=cv2.INTER_NEAREST)
        return f.reshape(t.shape[0], 1, self.cshape[1])

    def scale_tiles(self, u: NDArray[np.float32], t: NDArray) -> None:
        """``u *= t`` per tile, in place (``t`` (t_y, t_x) cast to float32; the same products
        as ``u * expand(t)`` without the expanded image); ``u`` may be a band of whole tile rows
        with ``t`` the band's rows."""
        u3 = u.reshape(-1, self.tile, self.cshape[1])
        np.multiply(u3, self._rows(t), out=u3)

    def tile_product(self, u: NDArray[np.float32], t: NDArray,
                     pool: ThreadPoolExecutor | None = None,
                     out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """The canvas ``u * expand(t)`` (the same products, by a broadcast multiply), a new
        array or ``out`` (float32, the canvas shape); with ``pool``, the lower tile rows on
        its worker thread."""
        f = self._rows(t)
        if out is None:
            out = np.empty(self.cshape, np.float32)
        shape = (self.ty, self.tile, self.cshape[1])
        u3, o3 = u.reshape(shape), out.reshape(shape)
        in_two(pool, self.ty, lambda a, e: np.multiply(u3[a:e], f[a:e], out=o3[a:e]))
        return out

    def sums(self, u: NDArray[np.float32]) -> NDArray[np.float64]:
        """Per-tile sums (t_y, t_x) of a canvas image: the sums of the tile-wide row segments
        (``cv2.reduce`` over rows of ``tile`` pixels, accumulated in float64; one read of the
        canvas, 5x faster than an INTER_AREA resize), then over the ``tile`` rows of a tile.
        A band of whole tile rows of the canvas gives the sums of its tiles (the same values)."""
        n = self.tile
        if u.shape[1] != self.cshape[1] or u.shape[0] % n or not u.flags.c_contiguous:
            u = np.ascontiguousarray(u).reshape(-1, self.cshape[1])
        seg = cv2.reduce(u.reshape(-1, n), 1, cv2.REDUCE_SUM, dtype=cv2.CV_64F)
        return np.add.reduce(seg.reshape(u.shape[0] // n, n, self.tx), axis=1)   # = .sum(axis=1)

    def image_sums(self, u: NDArray[np.float32], *, normalised: bool = False) -> NDArray[np.float64]:
        """Per-tile sums (t_y, t_x) of a canvas image over its image part only: :meth:`sums`
        (1 per tile when ``normalised``: a belief just normalised per tile) less the sums over
        the padding strips (top and bottom rows lie in the first and last tile rows, left and
        right columns in the first and last tile columns)."""
        out = np.ones((self.ty, self.tx)) if normalised else self.sums(u)
        n = self.tile
        t, b, l, r = self.pad
        CH, CW = self.cshape
        if t:
            out[0] -= _col_sums(u[:t]).reshape(self.tx, n).sum(1)
        if b:
            out[-1] -= _col_sums(u[CH - b:]).reshape(self.tx, n).sum(1)
        if l:
            out[:, 0] -= np.bincount(self._tile_row, _row_sums(u[t:CH - b, :l]), self.ty)
        if r:
            out[:, -1] -= np.bincount(self._tile_row, _row_sums(u[t:CH - b, CW - r:]), self.ty)
        return out

    def peaks(self, u: NDArray[np.float32], tiles: NDArray[np.int64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Argmax image pixel (x, y) of ``u`` in each listed tile (flat indices), (K, 2),
        and the tile belief there (the posterior probability of the peak pixel), (K,)."""
        n = self.tile
        rows, cols = np.divmod(np.asarray(tiles, np.int64), self.tx)
        val, loc = [], []
        for a, c in zip((rows * n).tolist(), (cols * n).tolist()):   # the K strongest tiles only
            _, vmax, _, xy = cv2.minMaxLoc(u[a:a + n, c:c + n])
            val.append(vmax)
            loc.append(xy)
        out = np.column_stack([cols * n, rows * n]).astype(np.float64) - self.off
        if loc:
            out += np.asarray(loc, np.float64)
        return out.reshape(-1, 2), np.asarray(val, np.float64)

    def crop(self, img: NDArray[np.float32]) -> NDArray[np.float32]:
        t, b, l, r = self.pad
        return img[t:self.cshape[0] - b, l:self.cshape[1] - r]


def tile_peaks(g: _Grid, u: NDArray[np.float32]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each tile's belief peak over its image part: canvas pixel ``(x, y)`` (t_y * t_x, 2) and its
    value (t_y * t_x,), tiles in row-major order (the first maximum where several are equal)."""
    n = g.tile
    t, b, l, r = g.pad
    img = np.full(g.cshape, -1.0, np.float32)        # the padding never holds a peak
    img[t:g.cshape[0] - b, l:g.cshape[1] - r] = u[t:g.cshape[0] - b, l:g.cshape[1] - r]
    blocks = img.reshape(g.ty, n, g.tx, n).transpose(0, 2, 1, 3).reshape(g.ty * g.tx, n * n)
    k = np.argmax(blocks, axis=1)
    val = blocks[np.arange(len(k)), k].astype(np.float64)
    rows, cols = np.divmod(np.arange(g.ty * g.tx), g.tx)
    dy, dx = np.divmod(k, n)
    return np.column_stack([cols * n + dx, rows * n + dy]).astype(np.float64), val


def carry_statistics(g: _Grid, Mc: NDArray[np.float64], xy: NDArray[np.float64], val: NDArray[np.float64],
                     stats: tuple[NDArray[np.float64], ...], shape: tuple[int, int]
                     ) -> tuple[NDArray[np.float64], ...]:
    """Per-tile statistics ``stats`` ((t_y, t_x) each) moved with the belief by the canvas map ``Mc``.

    The statistics of a tile (``gamma^t``, ``r^t``, ``ln N^t``, in that order in ``stats``) are the
    evidence for the object at its belief peak: old tile ``t`` with peak ``p_t`` (canvas pixel
    ``xy[t]``, value ``val[t]``) gives them to the new tile holding ``Mc p_t`` when that lies in
    the image; a tile given several takes those of the largest ``stats[0]`` (the strongest
    evidence; the larger peak on a tie). Not the largest peak: a tile of noise is as peaked as a
    target's (one pixel of noise holds most of its belief). A tile given none (its old peaks went
    elsewhere, or it shows area new to the reference) takes the median of the old tiles'
    statistics, the level of a tile of noise. The identity keeps every statistic; a target moved
    into another tile keeps its evidence there, and the tile it left no longer holds it.
    """
    H, W = shape
    n, o = g.tile, g.off
    P = np.column_stack([xy, np.ones(len(xy))]) @ np.asarray(Mc, np.float64).T
    if P.shape[1] == 3:
        with np.errstate(divide="ignore", invalid="ignore"):
            P = P[:, :2] / P[:, 2:3]
    x, y = P[:, 0], P[:, 1]
    inside = np.isfinite(x) & np.isfinite(y) & (x >= o - 0.5) & (x < o + W - 0.5) & (y >= o - 0.5) & (y < o + H - 0.5)
    src = np.flatnonzero(inside)
    dst = (np.floor((y[src] + 0.5) / n).astype(np.int64) * g.tx
           + np.floor((x[src] + 0.5) / n).astype(np.int64))
    key = np.nan_to_num(np.asarray(stats[0], np.float64).ravel()[src], nan=-np.inf)
    order = np.lexsort((-val[src], -key, dst))            # by new tile, strongest evidence first
    dst, src = dst[order], src[order]
    first = np.ones(len(dst), bool)
    first[1:] = dst[1:] != dst[:-1]
    out = []
    for s in stats:
        flat = s.ravel()
        fin = flat[np.isfinite(flat)]
        new = np.full(flat.shape, float(np.median(fin)) if fin.size else np.nan)
        new[dst[first]] = flat[src[first]]
        out.append(new.reshape(s.shape))
    return tuple(out)


class LocalHMMFilter(TBDFilter):
    """HMM filter(s) with tile-local normalisation and statistics; see module docstring.

    Two tilings run side by side, the second offset by half a tile in x and y,
    so every target is at least a quarter tile inside a tile of one of them
    (a target on a tile corner would otherwise split its evidence four ways).

    Parameters
    ----------
    cfg : TBDConfig
        ``beta``, ``patch_px``, ``spread_px`` (``local_patch="hmm"``) or the bank
        kernels (``"bank"``), ``mixing``, ``tile_px``, ``measurement.snr``,
        ``measurement.clip``, ``measurement.clip_sigma`` and ``local_skip_empty`` are used.
    shape : (H, W)
        Image shape.
    parallel : bool
        Advance the second tiling, and split the element-wise passes, on a worker thread
        (the same results; :class:`saa.pipeline.pipeline.Pipeline` decides; default False).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> f = LocalHMMFilter(TBDConfig(filter="local", tile_px=16), (32, 64))
    >>> for k in range(15):
    ...     Y = np.abs(rng.normal(0, 1, (32, 64))).astype(np.float32)
    ...     Y[8, 5] += 6.0; Y[20, 50] += 6.0                # two targets, two tiles
    ...     out = f.step(Y)
    >>> from saa.detect.tiles import local_detections
    >>> det = local_detections(out, 5.0)
    >>> sorted(map(tuple, np.round(det.xy).tolist()))
    [(5.0, 8.0), (50.0, 20.0)]
    """

    def __init__(self, cfg: TBDConfig | None = None, shape: tuple[int, int] = (768, 1024), *,
                 parallel: bool = False) -> None:
        self.cfg = cfg or TBDConfig(filter="local")
        self.shape = check_shape(shape)
        self.parallel = bool(parallel)
        self._pool: ThreadPoolExecutor | None = None
        c = self.cfg
        n = int(min(c.tile_px, max(self.shape)))
        if c.local_patch == "bank":
            kernels = branch_kernels(c)
        else:
            k = gaussian_kernel(c.patch_px, 0.0, c.spread_px)
            kernels = [(k, k)]
        # correlation with the flipped kernels = convolution with T (as saa.tbd.hmm)
        self._kv = [np.ascontiguousarray(kv[::-1], dtype=np.float32) for kv, _ in kernels]
        self._kh = [np.ascontiguousarray(kh[::-1] * (1.0 - c.mixing), dtype=np.float32)
                    for _, kh in kernels]
        self.grids = [_Grid(self.shape, n, 0, len(kernels)), _Grid(self.shape, n, n // 2, len(kernels))]
        self._birth = c.mixing / float(n * n)
        self._reach = c.patch_px // 2                  # rows of the belief one output row reads
        self._b = aligned_empty(self.shape)
        self._matched: NDArray[np.float32] | None = None     # measurement.matched_px > 0
        self._scale_buf: dict[str, NDArray[np.float32]] = {}
        # the posterior canvas of each tiling, reused while no caller holds an earlier output
        self._post = [Reusable() for _ in self.grids]
        self.reset()

    @property
    def tiles(self) -> tuple[int, int]:
        """Tiles of the first grid (t_y, t_x)."""
        return self.grids[0].ty, self.grids[0].tx

    def _measure(self, Y: NDArray[np.float32], rows: tuple[int, int] | None = None
                 ) -> tuple[NDArray[np.float32], float]:
        """``(b, c_0)``: the likelihood ratio (image rows ``[rows)`` only when given; the scale
        from the whole frame) and its value at ``Y = 0``."""
        mc = self.cfg.measurement
        if mc.matched_px > 0:       # the point target's energy summed over its pixels
            Y = self._matched = matched_output(Y, mc.matched_px, self._matched)
        m, s = positive_scale(Y, stride_px=max(1, mc.stride_px // 2), clip_sigma=mc.clip_sigma,
                              _buf=self._scale_buf)
        mu = float(mc.snr)
        b = self._b
        # robust cap, as for the chapter filters
        args = (mu / s, -mu * m / s - 0.5 * mu * mu, -mc.clip, min(mc.clip, mc.llr_max))
        H, W = self.shape
        y0, y1 = (0, H) if rows is None else rows
        # element-wise: the lower half of the rows on the worker thread (the same values)
        pool = self._worker() if self.parallel and W % 16 == 0 else None
        if y0 < y1:
            in_two(pool, y1 - y0, lambda a, e: _affine_exp(Y[y0 + a:y0 + e], b[y0 + a:y0 + e], *args))
        if rows is None:
            return b, 1.0
        # b where Y = 0, by the same ops on a row of zeros (a (1, 1) array would be taken for a
        # scalar by OpenCV's bindings and the result not written into it)
        c0 = np.empty((1, 16), np.float32)
        _affine_exp(np.zeros((1, 16), np.float32), c0, *args)
        return b, float(c0[0, 0])

    def _worker(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="saa-local")
        return self._pool

    def __getstate__(self) -> dict:
        """Picklable: without the worker pool (made again on first use)."""
        state = self.__dict__.copy()
        state["_pool"] = None
        return state

    # ------------------------------------------------------------------ interface
    def reset(self) -> None:
        for g in self.grids:
            for u in g.u:
                u[...] = 1.0 / (g.tile * g.tile)
            g.gamma[...] = 0.0
            g.log_norm[...] = np.nan
            g.ln_avg[...] = 0.0

    def shift(self, matrix_2x3: NDArray) -> None:
        """Warp the belief (image part of each canvas); every tile is renormalised, and each
        tile's statistics move with the belief peak they belong to (:func:`carry_statistics`)."""
        M = np.asarray(matrix_2x3, dtype=np.float64)
        if M.shape not in ((2, 3), (3, 3)) or not np.isfinite(M).all():
            raise ValueError(f"matrix must be a finite (2, 3) affine map or (3, 3) homography, got shape {M.shape}")
        for g in self.grids:
            # canvas map: shift by the pad offset on both sides
            # canvas c = p + off:  c' = A c + (t + off - A off)
            if M.shape == (3, 3):  # homography: Mc = T(off) M T(-off)
                T = np.array([[1.0, 0.0, g.off], [0.0, 1.0, g.off], [0.0, 0.0, 1.0]])
                Ti = np.array([[1.0, 0.0, -g.off], [0.0, 1.0, -g.off], [0.0, 0.0, 1.0]])
                Mc = T @ M @ Ti
            else:
                Mc = M.copy()
                Mc[:, 2] = M[:, 2] + g.off - M[:, :2] @ np.array([g.off, g.off], np.float64)
            for r, u in enumerate(g.u):
                xy, val = tile_peaks(g, u)
                g.gamma[r], g.ln_avg[r], g.log_norm[r] = carry_statistics(
                    g, Mc, xy, val, (g.gamma[r], g.ln_avg[r], g.log_norm[r]), self.shape)
                w = warp_state(u, Mc)
                s = g.sums(w)
                ok = (s > 0) & np.isfinite(s)
                inv = np.where(ok, 1.0 / np.where(ok, s, 1.0), 0.0)
                cv2.multiply(w, g.expand(inv), dst=w)
                if not ok.all():
                    w = np.where(g.expand((~ok).astype(np.float32)) > 0,
                                 np.float32(1.0 / (g.tile * g.tile)), w)
                u[...] = w
            g.prior_rows.clear()                       # every buffer may differ from the prior

    def _advance(self, g: _Grid, b: NDArray[np.float32], band: tuple[int, int] | None = None,
                 c0: float = 1.0) -> None:
        """Steps 1-3 of the module docstring for every branch of tiling ``g``; with ``band``
        (tile rows ``[r0, r1)``) only there, the other tile rows held at the prior with the
        prior's ``N^t`` (module docstring, "Empty tile rows")."""
        beta = self.cfg.beta
        H, W = self.shape
        o, n, CH = g.off, g.tile, g.cshape[0]
        r0, r1 = (0, g.ty) if band is None else band
        a, e = r0 * n, r1 * n
        ia, ie = max(0, a - self._reach), min(CH, e + self._reach)   # rows [a, e) read u[ia:ie]
        ya, yb = max(a, o), min(e, o + H)
        A = float(n * n)
        for r in range(len(g.u)):
            out, u = g.spare, g.u[r]
            g.prior_rows.hold(u, a, e)                  # the rows outside: the prior belief
            if (r0, r1) == (0, g.ty):
                N = np.empty((g.ty, g.tx))
            else:
                N = (c0 * g.img_count + (A - g.img_count)) / A
            if a < e:
                dst = out[ia:ie]
                cv2.sepFilter2D(u[ia:ie], cv2.CV_32F, self._kh[r], self._kv[r], dst=dst,
                                delta=self._birth, borderType=cv2.BORDER_CONSTANT)
                g.prior_rows.written(out, ia, ie)
                if ya < yb:                             # b = 1 on the padding: the image part only
                    img = out[ya:yb, o:o + W]
                    cv2.multiply(img, b[ya - o:yb - o], dst=img)
                N[r0:r1] = np.maximum(g.sums(out[a:e]), 1e-300)
            g.prior_rows.hold(out, a, e)
            ln = np.log(N, out=g.log_norm[r])
            g.gamma[r] = beta * g.gamma[r] + (1.0 - beta) * ln
            g.ln_avg[r] = 0.5 * g.ln_avg[r] + 0.5 * ln
            inv = np.divide(1.0, N, out=N)
            if a < e:
                g.scale_tiles(out[a:e], inv[r0:r1])
            g.spare, g.u[r] = u, out

    def step(self, Y: NDArray) -> LocalTBDOutput:
        Y = check_frame(Y, self.shape)
        H, W = self.shape
        bands: list[tuple[int, int] | None] = [None] * len(self.grids)
        rows = None
        if self.cfg.local_skip_empty:
            row_sums = _row_sums(Y)                      # also the NaN check
            if not np.isfinite(row_sums.sum()):
                raise ValueError("Y gives a non-finite likelihood (does it contain NaN or inf?)")
            bands = [g.band(row_sums) for g in self.grids]
            spans = [(max(0, r0 * g.tile - g.off), min(H, r1 * g.tile - g.off))
                     for g, (r0, r1) in zip(self.grids, bands) if r0 < r1]   # type: ignore[misc]
            rows = (min(s[0] for s in spans), max(s[1] for s in spans)) if spans else (0, 0)
        elif not np.isfinite(cv2.sumElems(Y)[0]):
            raise ValueError("Y gives a non-finite likelihood (does it contain NaN or inf?)")
        b, c0 = self._measure(Y, rows)
        if self.parallel:
            # the two tilings are independent given b: the second advances on a worker thread
            # (OpenCV and NumPy release the GIL; each tiling writes only its own buffers)
            jobs = [self._worker().submit(self._advance, g, b, bd, c0)
                    for g, bd in zip(self.grids[1:], bands[1:])]
            try:
                self._advance(self.grids[0], b, bands[0], c0)
            finally:
                for job in jobs:
                    job.result()
        else:
            for g, bd in zip(self.grids, bands):
                self._advance(g, b, bd, c0)
        gmax = max(float(g.gamma.max()) for g in self.grids)
        stats, xys, brs, lns, pks, lnavg = [], [], [], [], [], []
        post = None
        for gi, g in enumerate(self.grids):
            best_r = None if len(g.u) == 1 else np.argmax(g.gamma, axis=0)
            stat = _best(g.gamma, best_r)
            top = np.argsort(-stat, kind="stable")[:TOP_TILES]
            if best_r is None:
                br = np.zeros(len(top), np.int64)
                xy, pk = g.peaks(g.u[0], top)
            else:
                br = best_r.ravel()[top]
                xy = np.empty((len(top), 2), np.float64)
                pk = np.empty(len(top), np.float64)
                for r, u in enumerate(g.u):
                    sel = br == r
                    if sel.any():
                        xy[sel], pk[sel] = g.peaks(u, top[sel])
            np.minimum(np.maximum(xy, 0.0, out=xy), (W - 1, H - 1), out=xy)   # np.clip: 10x the overhead
            if post is None and float(stat[top[0]]) >= gmax:
                # display / candidate posterior from the tiling holding the best tile:
                # its tile beliefs (best branch) weighted by exp(gamma^t - max)
                # normalised to sum 1 over the image: sum_t w_t S_t, S_t the tile's image part
                r0 = int(br[0])
                w = np.exp(np.minimum(g.gamma[r0] - gmax, 0.0))
                tot = float(np.sum(w * g.image_sums(g.u[r0], normalised=True)))    # each tile's belief sums to 1
                if tot > 0 and math.isfinite(tot):
                    w = w / tot
                post = g.crop(g.tile_product(g.u[r0], w, self._worker() if self.parallel else None,
                                             self._post[gi].get(g.cshape)))
            stats.append(stat[top])
            xys.append(xy)
            pks.append(pk)
            brs.append(br.astype(np.int64))
            lns.append(_best(g.log_norm, best_r)[top])
            lnavg.append(_best(g.ln_avg, best_r)[top])
        _, _, _, loc = cv2.minMaxLoc(post)
        tile_stat = np.concatenate(stats)
        i = int(np.argmax(tile_stat))
        tile_br = np.concatenate(brs)
        return LocalTBDOutput(
            statistic=gmax, posterior=post, location_xy=(float(loc[0]), float(loc[1])),
            branch=int(tile_br[i]), log_norm=float(np.concatenate(lns)[i]),
            tile_px=self.grids[0].tile, tile_statistic=tile_stat, tile_xy=np.concatenate(xys),
            tile_branch=tile_br, tile_peak=np.concatenate(pks), tile_recent=np.concatenate(lnavg),
        )
