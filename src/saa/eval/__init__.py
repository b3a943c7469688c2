"""Evaluation: detection metrics from a results folder and a flight's truth (outside the flight core).

- :mod:`saa.eval.match`: the match rule (distance gate, one-to-one, false alarms).
- :mod:`saa.eval.metrics`: frame level (detection probability, false alarms per frame and
  per hour), declaration time / range / time to CPA, the AOT challenge's EDR and HFAR.
- :mod:`saa.eval.curves`: threshold sweeps (ROC, declaration range vs false alarms).
- :mod:`saa.eval.stats`: Wilson, Poisson and bootstrap intervals.
- :mod:`saa.eval.evaluate`: one results folder against one flight (``saa evaluate``).
- :mod:`saa.eval.study`: the filter x SNR x cloud x jitter grid (``saa study``).
"""

from .match import DEFAULT_GATE_PX, match_flight, match_frame, visible_mask
from .metrics import (
    PILOT_RESPONSE_S,
    AOTConfig,
    AOTResult,
    DeclarationConfig,
    FrameMetrics,
    aot_encounters,
    declaration_index,
    declarations,
    frame_metrics,
    hfar,
)
from .stats import bootstrap, poisson_rate, wilson

__all__ = [
    "DEFAULT_GATE_PX", "PILOT_RESPONSE_S", "AOTConfig", "AOTResult", "DeclarationConfig",
    "FrameMetrics", "aot_encounters", "bootstrap", "declaration_index", "declarations",
    "frame_metrics", "hfar", "match_flight", "match_frame", "poisson_rate", "visible_mask", "wilson",
]
