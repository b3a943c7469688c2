"""Stage 3, detection: targets declared from the temporal filter's output.

:mod:`.base` (the detector's role, its config, the registry of detectors), :mod:`.detector`
(the threshold test and the calibrated defaults), :mod:`.peaks` (posterior
peaks, sub-pixel refinement), :mod:`.tiles` (the tile-local filter's per-tile declarations),
:mod:`.declare` (the declaration gate for compressed video), :mod:`.persistence` (k-of-n
confirmation), :mod:`.photometry` (contrast and size in the image), :mod:`.hold` (resolved
aircraft the filter lost, held by their blob).
"""

from .base import DETECTORS, DetectorConfig, DetectorProtocol
from .detector import Detector, default_threshold
from .peaks import find_peaks, refine_peak
from .tiles import local_detections
from .declare import DeclarationGate, DeclareConfig
from .persistence import Persistence
from .photometry import blob_measure, blob_photometry
from .hold import HoldConfig, ResolvedHold

__all__ = [
    "blob_measure",
    "blob_photometry",
    "DeclarationGate",
    "DeclareConfig",
    "default_threshold",
    "Detector",
    "DetectorConfig",
    "DetectorProtocol",
    "DETECTORS",
    "find_peaks",
    "HoldConfig",
    "local_detections",
    "Persistence",
    "refine_peak",
    "ResolvedHold",
]
