"""Detection: declare targets from the track-before-detect output.

A frame is declared to contain targets when the filter's test statistic exceeds the
threshold (``gamma_k > threshold``); the locations are the posterior's peaks
(:mod:`saa.detect.peaks`) or, for the tile-local filter, the tiles over the threshold
(:mod:`saa.detect.tiles`).

The default thresholds (``threshold`` of each filter in :data:`saa.tbd.base.FILTERS`) come
from :mod:`saa.eval.calibrate`,
for one false declaration per 10 flight hours at 15 frames/s: a Gumbel law
fitted to block maxima (30 frames) of the statistic on target-free 1024x768
frames, thresholded at the per-block exceedance 5.6e-5. Each default is the
larger of two calibrations (measured 2026-12-14, default configs)::

    sky                                   hmm     viterbi   bank
    synthetic (gradient + N(0, 3 grey))   3.463   5.421     3.518
      saa calibrate --filter F --frames 3000 --seed 0
    simulated clear sky, whole front end  4.760   6.949     4.808
      saa calibrate --filter F --sky sim --flights 8 --frames 2400 --seed 0

(target-free mean / largest seen: synthetic 1.90/2.77, 4.23/5.06, 1.89/2.79;
simulated 2.56/3.53, 4.60/5.84, 2.54/3.48). Clouds are clutter and are not
in these numbers; real sky has heavier tails: recalibrate on target-free
footage of the actual camera.

The tile-local filter (``local``, the default chain behind the clutter front end) is
thresholded per tile at 4.0, about 2 above the largest tile statistic on target-free
simulated flights (1.98 on 5,400 frames at 320x240; the measurement and the operating
points of 3.0 / 4.0 / 5.0 on a target flight are in ``docs/evaluation.md``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .base import DetectorConfig
from .peaks import find_peaks, greedy_suppress, refine_peak
from .photometry import blob_photometry
from .tiles import local_detections
from ..core.errors import ConfigError
from ..tbd.base import FILTERS, TBDOutput
from ..tbd.local import LocalTBDOutput
from ..core.types import Detections

__all__ = ["Detector", "DetectorConfig", "default_threshold", "find_peaks", "refine_peak"]


def default_threshold(filter: str) -> float:
    """The calibrated threshold of filter ``filter``'s statistic (:data:`saa.tbd.base.FILTERS`).

    Examples
    --------
    >>> default_threshold("bank")
    4.81
    """
    spec = FILTERS.get(filter)
    if spec.threshold is None:
        raise ConfigError(f"detect.threshold: {spec._who()} has no default threshold; set one")
    return spec.threshold


class Detector:
    """Threshold the statistic and locate the target(s); see module docstring.

    Parameters
    ----------
    cfg : DetectorConfig
        Settings.
    filter : str
        The filter feeding this detector (:data:`saa.tbd.base.FILTERS`); picks the default
        threshold when ``cfg.threshold`` is None.
    """

    def __init__(self, cfg: DetectorConfig | None = None, *, filter: str = "local") -> None:
        self.cfg = cfg or DetectorConfig()
        FILTERS.check("filter", filter)
        self.filter = filter
        self.threshold = (default_threshold(filter) if self.cfg.threshold is None
                          else float(self.cfg.threshold))
        self._last: tuple[TBDOutput, int, tuple[NDArray, NDArray]] | None = None

    def reset(self) -> None:
        """Forget the peak cache (the detector keeps no other state)."""
        self._last = None

    def _peaks(self, out: TBDOutput, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Greedy peaks of ``out``, computed once per output for ``step`` and ``candidates``.

        The greedy order does not depend on ``k``, so the first ``k`` of a longer
        list are exactly the ``k``-peak answer.
        """
        last = self._last
        if last is not None and last[0] is out and last[1] >= k:
            xy, score = last[2]
            return xy[:k], score[:k]
        c = self.cfg
        n = max(k, c.n_candidates, c.max_targets)
        res = find_peaks(out.posterior, k=n, min_separation_px=c.min_separation_px,
                         refine=c.refine)
        self._last = (out, n, res)
        return res[0][:k], res[1][:k]

    def candidates(self, out: TBDOutput, k: int | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Top-``k`` (default ``n_candidates``) peaks of ``out`` and their scores, no threshold.

        Returns ``xy (K, 2)`` (filter image coordinates) and ``score (K,)``, best first.
        """
        return self._peaks(out, k or self.cfg.n_candidates)

    def step(self, out: TBDOutput, image: NDArray | None = None) -> Detections:
        """Detections of one frame (filter image coordinates); N = 0 below threshold.

        ``image`` (the stabilised frame the filter ran on) enables the close-pair test of the
        tile-local path (``close_pair_px``, :func:`close_pairs`)."""
        if not isinstance(out, TBDOutput):
            raise TypeError(f"Detector.step expects a TBDOutput, got {type(out).__name__}")
        stat = float(out.statistic)
        if not stat > self.threshold:
            return Detections.empty(stat)
        c = self.cfg
        if isinstance(out, LocalTBDOutput):                   # saa.tbd.local: per-tile test
            if image is not None and c.close_pair_px > 0:
                near = local_detections(out, self.threshold, min_separation_px=c.min_separation_px,
                                        max_targets=3 * c.max_targets, refine=c.refine,
                                        recent_min=c.recent_llr_min, merge_px=c.close_pair_px)
                return close_pairs(near, image, tile_px=float(out.tile_px), fraction=c.close_pair_contrast,
                                   max_targets=c.max_targets)
            return local_detections(out, self.threshold, min_separation_px=c.min_separation_px,
                                    max_targets=c.max_targets, refine=c.refine,
                                    recent_min=c.recent_llr_min)
        xy, score = self._peaks(out, c.max_targets)
        if len(score) == 0:
            return Detections.empty(stat)
        keep = score >= c.relative_score * score[0]
        keep[0] = True
        n = int(keep.sum())
        return Detections(xy[keep], score[keep], stat, np.full(n, out.branch, np.int64))


def close_pairs(det: Detections, image: NDArray, *, tile_px: float, fraction: float,
                max_targets: int) -> Detections:
    """Keep, strongest first, each declaration that is at least ``tile_px`` (Chebyshev) from
    every stronger kept one, or closer but with image contrast ``A >= fraction * A_j`` for
    each stronger kept ``j`` within ``tile_px`` (``A``: :func:`saa.detect.photometry.blob_photometry`);
    at most ``max_targets``.

    A tile neighbouring a resolved target's declares faint noise points (2-6 grey levels)
    40-65 px from it, which the one-per-tile rule removed together with a real second
    target that close; a real close pair has comparable contrasts (measured:
    ``docs/evaluation.md``, "Close pairs").
    """
    if len(det) <= 1:
        return det
    amp, _ = blob_photometry(image, det.xy)
    keep = greedy_suppress(det.xy, range(len(det)), radius_px=tile_px, max_keep=max_targets,
                           allow=lambda i, j: bool(np.isfinite(amp[i]) and amp[i] >= fraction * amp[j]))
    k = np.asarray(keep, np.int64)                 # det is strongest first
    return Detections(det.xy[k], det.score[k], det.statistic, det.branch[k], det.amplitude[k], det.size_px[k])
