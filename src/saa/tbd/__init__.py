"""Stage 2: track-before-detect temporal filtering (chapter section 10.5.1.2).

The interface (:class:`TBDFilter`, :class:`TBDOutput`, :class:`TBDConfig`) lives in
:mod:`saa.tbd.base`; the filters are siblings: :class:`HMMFilter` (Algorithm
10.1), :class:`ViterbiFilter` (Algorithm 10.2) and :class:`HMMFilterBank`
(Algorithm 10.3). The measurement model B is :mod:`saa.tbd.measurement`.
"""

from __future__ import annotations

from .bank import HMMFilterBank
from .base import FILTERS, TBDConfig, TBDFilter, TBDOutput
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
    "ViterbiFilter",
    "make_filter",
]

_CLASSES = {"hmm": HMMFilter, "viterbi": ViterbiFilter, "bank": HMMFilterBank,
            "local": LocalHMMFilter}


def make_filter(cfg: TBDConfig, shape: tuple[int, int]) -> TBDFilter:
    """Build the filter named by ``cfg.filter`` for images of ``shape`` (H, W).

    Examples
    --------
    >>> type(make_filter(TBDConfig(filter="viterbi"), (12, 16))).__name__
    'ViterbiFilter'
    """
    return _CLASSES[cfg.filter](cfg, shape)
