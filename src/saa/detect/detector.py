"""Detection: declare targets from the track-before-detect output.

A frame is declared to contain targets when the filter's test statistic exceeds the
threshold (``gamma_k > threshold``); the locations are the posterior's peaks
(:mod:`saa.detect.peaks`) or, for the tile-local filter, the tiles over the threshold
(:mod:`saa.detect.tiles`).

Default thresholds (``DEFAULT_THRESHOLDS``) come from :mod:`saa.eval.calibrate`,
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

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .peaks import REFINE, find_peaks, greedy_suppress, refine_peak
from .persistence import Persistence
from .photometry import blob_photometry
from .tiles import local_detections
from ..tbd.base import FILTERS, TBDOutput
from ..core.types import Detections
from ..core.validate import check_choice, check_range

__all__ = ["DEFAULT_THRESHOLDS", "Detector", "DetectorConfig", "find_peaks", "refine_peak"]

#: Calibrated thresholds per filter (see module docstring; ``saa calibrate``).
DEFAULT_THRESHOLDS: dict[str, float] = {"hmm": 4.76, "viterbi": 6.95, "bank": 4.81,
                                         "local": 4.0}  # local: per tile (above)


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings.

    Attributes
    ----------
    threshold : float or None
        Declare when ``statistic > threshold``; None: the calibrated default of
        the filter the detector is built for (:data:`DEFAULT_THRESHOLDS`).
    min_separation_px : float
        Two declared targets are at least this far apart (Chebyshev distance, px).
    max_targets : int
        Most targets declared in one frame.
    relative_score : float
        Per-peak test for every peak after the first (module docstring).
    refine : {"gaussian", "parabola", "centroid", "none"}
        Sub-pixel refinement.
    n_candidates : int
        How many candidate peaks :meth:`Detector.candidates` returns.
    close_pair_px : float
        Tile-local filter, with the image (``step(out, image)``, as the pipeline calls it):
        a declaration closer than one tile to a stronger one is kept, down to this
        separation (Chebyshev, px), when its image contrast is at least
        ``close_pair_contrast`` times the stronger one's (:func:`close_pairs`); without the
        image, or with 0, one declaration per tile neighbourhood.
    close_pair_contrast : float
        The contrast ratio of that test.
    confirm_frames, confirm_window_frames, confirm_px, confirm_gap_frames
        The persistence rule of :mod:`saa.detect.persistence`, applied by :class:`saa.pipeline.pipeline.Pipeline`
        to the frame's declarations (after the declaration gate, when that is on): a new
        point (no declared object within ``confirm_px``) is declared once it has been
        declared on ``confirm_frames`` of the last ``confirm_window_frames`` frames within
        ``confirm_px``; from then on it is declared whenever it is seen again within
        ``confirm_px``, with gaps of up to ``confirm_gap_frames`` frames. ``confirm_frames
        = 1`` switches the rule off. Default 2 of 3: 31 of the 33 false declarations on the
        16 simulated target flights of the cloud study were single frames, a target's
        neighbouring tile declaring a noise peak 29-64 px from it; the rule removed 32 of
        them and no detection after the warm-up (``docs/clutter.md``).
    recent_llr_min : float
        Tile-local filter only (:func:`saa.detect.tiles.local_detections`): a tile declares only
        while its recent evidence ``r_k^t = (r_{k-1}^t + ln N_k^t) / 2`` is at least this
        (log likelihood ratio per frame). The statistic ``gamma_k^t`` remembers about
        ``1 / (1 - beta)`` frames, so it outlives the evidence when a target leaves its tile
        or is lost (a resolved aircraft gated near closest approach), and the tile then
        declares the peak of a belief resting on noise, tens of pixels off. Measured on six
        simulated flights (``docs/evaluation.md``): 1.0 removes 14 of 23 false declarations
        and 4 of 2,206 true ones. ``-inf`` switches the test off.
    """

    threshold: float | None = None
    min_separation_px: float = 8.0
    max_targets: int = 3
    relative_score: float = 0.5
    refine: str = "gaussian"
    n_candidates: int = 5
    recent_llr_min: float = 1.0
    close_pair_px: float = 16.0
    close_pair_contrast: float = 0.5
    confirm_frames: int = 2
    confirm_window_frames: int = 3
    confirm_px: float = 12.0
    confirm_gap_frames: int = 15

    def __post_init__(self) -> None:
        if self.threshold is not None:
            check_range("threshold", self.threshold, -1e9, 1e9)
        check_range("min_separation_px", self.min_separation_px, 1, 1000)
        check_range("max_targets", self.max_targets, 1, 100, integer=True)
        check_range("relative_score", self.relative_score, 0, 1)
        check_choice("refine", self.refine, REFINE)
        check_range("n_candidates", self.n_candidates, 1, 1000, integer=True)
        check_range("recent_llr_min", self.recent_llr_min, -math.inf, 1e3)
        check_range("close_pair_px", self.close_pair_px, 0.0, 1000.0)
        check_range("close_pair_contrast", self.close_pair_contrast, 0.0, 1e3)
        self.persistence()          # validates the confirm_* settings

    def persistence(self) -> Persistence:
        """A new :class:`saa.detect.persistence.Persistence` with the ``confirm_*`` settings."""
        return Persistence(self.confirm_frames, self.confirm_window_frames, self.confirm_px,
                           self.confirm_gap_frames)


class Detector:
    """Threshold the statistic and locate the target(s); see module docstring.

    Parameters
    ----------
    cfg : DetectorConfig
        Settings.
    filter : {"hmm", "viterbi", "bank"}
        The filter feeding this detector; picks the default threshold when
        ``cfg.threshold`` is None.
    """

    def __init__(self, cfg: DetectorConfig | None = None, *, filter: str = "bank") -> None:
        self.cfg = cfg or DetectorConfig()
        check_choice("filter", filter, FILTERS)
        self.filter = filter
        self.threshold = (DEFAULT_THRESHOLDS[filter] if self.cfg.threshold is None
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
        if getattr(out, "tile_statistic", None) is not None:  # saa.tbd.local: per-tile test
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
