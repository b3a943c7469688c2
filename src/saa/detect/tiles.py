"""Per-tile declarations of the tile-local filter (:class:`saa.tbd.local.LocalHMMFilter`)."""

from __future__ import annotations

import math

import numpy as np

from .peaks import greedy_suppress, refine_peak
from ..tbd.local import LocalTBDOutput
from ..core.types import Detections

__all__ = ["local_detections"]


def local_detections(out: LocalTBDOutput, threshold: float, *, min_separation_px: float = 8.0,
                     max_targets: int = 3, refine: str = "gaussian",
                     recent_min: float = -math.inf, merge_px: float | None = None) -> Detections:
    """Per-tile declarations of a :class:`LocalTBDOutput` (module docstring).

    Tiles with ``gamma^t > threshold`` and recent evidence ``r^t >= recent_min``
    (``tile_recent``: ``r_k = (r_{k-1} + ln N_k) / 2``; the statistic outlives a target
    that left the tile or was lost, :class:`saa.detect.detector.DetectorConfig`), strongest first;
    a declaration within
    ``max(min_separation_px, tile_px)`` (``merge_px`` instead of ``tile_px`` when given)
    (Chebyshev) of a stronger one is dropped
    (a target's evidence leaks into the neighbouring tiles and, through the
    statistic's memory, keeps them high for a few frames after the belief there
    has moved on: measured 12-60 px from the target); at most ``max_targets``.
    Score = the tile statistic; positions refined on the output posterior
    (:func:`saa.detect.peaks.refine_peak`).
    """
    stat = float(out.statistic)
    ts = np.asarray(out.tile_statistic)
    ok = ts.ravel() > threshold
    if recent_min > -math.inf and out.tile_recent is not None:
        ok &= np.asarray(out.tile_recent).ravel() >= recent_min
    hit = np.flatnonzero(ok)
    if hit.size == 0:
        return Detections.empty(stat)
    order = hit[np.argsort(-ts.ravel()[hit], kind="stable")]
    flat_xy = np.asarray(out.tile_xy).reshape(-1, 2)
    flat_br = np.asarray(out.tile_branch).ravel()
    sep = max(float(min_separation_px), float(out.tile_px if merge_px is None else merge_px))
    keep = greedy_suppress(flat_xy, order, radius_px=sep, max_keep=max_targets)
    P = out.posterior
    xy = np.array([refine_peak(P, int(flat_xy[i, 0]), int(flat_xy[i, 1]), method=refine)
                   for i in keep], np.float64)
    return Detections(xy, ts.ravel()[keep].astype(np.float64), stat, flat_br[keep].astype(np.int64))
