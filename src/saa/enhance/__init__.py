"""Stage 1, enhancement (chapter section 10.5.1.1): point features made bright on a flat
background.

:mod:`.base` (the enhancer's role), :mod:`.morphology` (bottom-hat, top-hat,
close-minus-open), :mod:`.enhancer` (the stage: morphology, then the clutter front end), :mod:`.clutter` (edge and texture gates, censored
CFAR, coarse pyramid levels for resolved objects), :mod:`.skymask` (sky / ground
segmentation), :mod:`.conditioning` (compressed video: both polarities, codec grid removed).
"""

from .base import EnhancerProtocol
from .morphology import bottom_hat, close_minus_open, enhance, top_hat
from .enhancer import EnhanceConfig, Enhancer
from .clutter import ClutterConfig, ClutterFilter
from .skymask import SkyMaskConfig, SkyMasker
from .conditioning import ArtefactConfig, ConditionedEnhancer

__all__ = [
    "ArtefactConfig",
    "bottom_hat",
    "close_minus_open",
    "ClutterConfig",
    "ClutterFilter",
    "ConditionedEnhancer",
    "enhance",
    "EnhanceConfig",
    "Enhancer",
    "EnhancerProtocol",
    "SkyMaskConfig",
    "SkyMasker",
    "top_hat",
]
