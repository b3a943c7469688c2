"""The flight core's shared pieces: the records between stages, the frame, the camera model
(eq. 10.4), the coordinate frames, errors and value checks. Every stage package imports
from here; nothing here imports a stage.
"""

from .camera import LENSES, Camera
from .errors import ConfigError, InputError
from .frame import Attitude, Frame
from .types import Alert, Command, Detections, Track, Transform, affine_points
from .validate import check_choice, check_range

__all__ = [
    "affine_points",
    "Alert",
    "Attitude",
    "Camera",
    "check_choice",
    "check_range",
    "Command",
    "ConfigError",
    "Detections",
    "Frame",
    "InputError",
    "LENSES",
    "Track",
    "Transform",
]
