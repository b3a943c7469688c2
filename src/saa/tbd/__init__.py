"""Stage 2: track-before-detect temporal filtering (chapter section 10.5.1.2).

The role (:class:`TemporalFilter`), its output (:class:`TBDOutput`), its config
(:class:`TBDConfig`) and the registry of filters by name (:data:`FILTERS`) live in
:mod:`saa.tbd.base`; the filters are siblings: :class:`HMMFilter` (Algorithm
10.1), :class:`ViterbiFilter` (Algorithm 10.2) and :class:`HMMFilterBank`
(Algorithm 10.3), :class:`LocalHMMFilter` (tile-local, the flight default). The
measurement model B is :mod:`saa.tbd.measurement`.
"""

from __future__ import annotations

from .bank import HMMFilterBank
from .base import FILTERS, TBDConfig, TBDFilter, TBDOutput, TemporalFilter
from .hmm import HMMFilter
from .local import LocalHMMFilter
from .measurement import MeasurementConfig
from .viterbi import ViterbiFilter

__all__ = [
    "FILTERS",
    "HMMFilter",
    "HMMFilterBank",
    "LocalHMMFilter",
    "MeasurementConfig",
    "TBDConfig",
    "TBDFilter",
    "TBDOutput",
    "TemporalFilter",
    "ViterbiFilter",
    "make_filter",
]


def make_filter(cfg: TBDConfig, shape: tuple[int, int]) -> TemporalFilter:
    """Build the filter named by ``cfg.filter`` (:data:`FILTERS`) for images of ``shape`` (H, W).

    Examples
    --------
    >>> type(make_filter(TBDConfig(filter="viterbi"), (12, 16))).__name__
    'ViterbiFilter'
    """
    filter_cls = FILTERS.load(cfg.filter)
    return filter_cls(cfg, shape)  # type: ignore[no-any-return]
