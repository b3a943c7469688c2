"""The detect stage's role, its config and the registry of detectors by name.

A detector turns one frame's temporal-filter output into declared detections::

    step(out: TBDOutput, image=None) -> Detections       # filter image coordinates; N = 0: none
    candidates(out, k=None) -> (xy (K, 2), score (K,))  # the strongest peaks, no threshold
    reset()

with ``threshold`` (the statistic's threshold in use) and ``cfg`` (its
:class:`DetectorConfig`, whose ``max_targets`` and ``relative_score`` the declaration gate
applies to the peaks it passes, :class:`saa.detect.declare.DeclarationGate`).
:data:`DETECTORS` names the implementations; each is built as ``cls(cfg, filter=name)``
with the name of the temporal filter feeding it (:data:`saa.tbd.base.FILTERS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .peaks import REFINE
from .persistence import Persistence
from ..core.registry import Registry, Spec
from ..core.types import Detections
from ..core.validate import check_choice, check_range, note_allowed
from ..tbd.base import TBDOutput

__all__ = ["DETECTORS", "DetectorConfig", "DetectorProtocol"]

#: The detectors by name; plug-ins: entry-point group ``saa.detectors`` (:mod:`saa.core.registry`).
DETECTORS = Registry("saa.detectors", "detector", (
    Spec("peaks", "saa.detect.detector:Detector"),
))


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings.

    Attributes
    ----------
    threshold : float or None
        Declare when ``statistic > threshold``; None: the calibrated default of the filter
        the detector is built for (``threshold`` of its :data:`saa.tbd.base.FILTERS` entry).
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
        Tile-local filter only, with the image: a declaration closer than one tile to a
        stronger one is kept, down to this separation (Chebyshev, px), when its image contrast
        is at least ``close_pair_contrast`` times the stronger one's. The image is
        ``step(out, image)``'s, as the pipeline calls it (:func:`close_pairs`); without it, or
        with 0, one declaration per tile neighbourhood.
    close_pair_contrast : float
        Tile-local filter only: the contrast ratio of the close-pair test (``close_pair_px``).
    confirm_frames : int
        Persistence rule: a new point is declared once seen on this many of the last
        ``confirm_window_frames`` frames (1: the rule is off).
    confirm_window_frames : int
        Persistence rule: the window of frames of ``confirm_frames``.
    confirm_px : float
        Persistence rule: sightings within this distance are one point (px).
    confirm_gap_frames : int
        Persistence rule: a declared point stays declared through gaps of up to this many frames.
    detector : str
        Which detector the pipeline builds: "peaks" (:class:`saa.detect.detector.Detector`)
        or a plug-in's (:data:`DETECTORS`).
    recent_llr_min : float
        Tile-local filter only (:func:`saa.detect.tiles.local_detections`): a tile declares only
        while its recent evidence ``r_k^t = (r_{k-1}^t + ln N_k^t) / 2`` is at least this
        (log likelihood ratio per frame). The statistic ``gamma_k^t`` remembers about
        ``1 / (1 - beta)`` frames, so it outlives the evidence when a target leaves its tile
        or is lost (a resolved aircraft gated near closest approach), and the tile then
        declares the peak of a belief resting on noise, tens of pixels off. Measured on six
        simulated flights (``docs/evaluation.md``): 1.0 removes 14 of 23 false declarations
        and 4 of 2,206 true ones. ``-inf`` switches the test off.

    Notes
    -----
    The persistence rule (:mod:`saa.detect.persistence`) is applied by
    :class:`saa.pipeline.pipeline.Pipeline` to the frame's declarations (after the
    declaration gate, when that is on): a new point (no declared object within
    ``confirm_px``) is declared once it has been declared on ``confirm_frames`` of the last
    ``confirm_window_frames`` frames within ``confirm_px``; from then on it is declared
    whenever it is seen again within ``confirm_px``, with gaps of up to
    ``confirm_gap_frames`` frames. Default 2 of 3: 31 of the 33 false declarations on the 16
    simulated target flights of the cloud study were single frames, a target's neighbouring
    tile declaring a noise peak 29-64 px from it; the rule removed 32 of them and no
    detection after the warm-up (``docs/clutter.md``).

    ``recent_llr_min``, ``close_pair_px`` and ``close_pair_contrast`` apply only to the
    tile-local filter's output (:func:`saa.detect.tiles.local_detections`); they are rules of
    the detector, which applies them, so they stay in this table.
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
    detector: str = "peaks"

    def __post_init__(self) -> None:
        if self.threshold is not None:
            check_range("threshold", self.threshold, -1e9, 1e9)
        else:
            note_allowed("threshold", "not set, or in [-1e+09, 1e+09]")
        check_range("min_separation_px", self.min_separation_px, 1, 1000)
        check_range("max_targets", self.max_targets, 1, 100, integer=True)
        check_range("relative_score", self.relative_score, 0, 1)
        check_choice("refine", self.refine, REFINE)
        check_range("n_candidates", self.n_candidates, 1, 1000, integer=True)
        check_range("recent_llr_min", self.recent_llr_min, -math.inf, 1e3)
        check_range("close_pair_px", self.close_pair_px, 0.0, 1000.0)
        check_range("close_pair_contrast", self.close_pair_contrast, 0.0, 1e3)
        self.persistence()          # validates the confirm_* settings
        DETECTORS.check("detector", self.detector)

    def persistence(self) -> Persistence:
        """A new :class:`saa.detect.persistence.Persistence` with the ``confirm_*`` settings."""
        return Persistence(self.confirm_frames, self.confirm_window_frames, self.confirm_px,
                           self.confirm_gap_frames)


@runtime_checkable
class DetectorProtocol(Protocol):
    """The role of a detector (see the module docstring)."""

    cfg: DetectorConfig
    threshold: float

    def step(self, out: TBDOutput, image: NDArray | None = None) -> Detections:
        """Detections of one frame (filter image coordinates); N = 0 below the threshold."""
        ...

    def candidates(self, out: TBDOutput, k: int | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The top-``k`` peaks of ``out`` and their scores, best first, no threshold."""
        ...

    def reset(self) -> None:
        """Forget what earlier frames left (caches)."""
        ...
