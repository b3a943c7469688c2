"""The record that flows from a source into the pipeline (flight-core type)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Attitude:
    """Platform attitude from the IMU (radians), Z-Y-X Euler angles of body in NED."""

    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class Frame:
    """One input frame.

    Attributes
    ----------
    index : int
        Frame index from 0.
    time_s : float
        Seconds from the first frame.
    image : (H, W) uint8
        Grey image (colour input is converted by the source).
    attitude : Attitude or None
        IMU attitude at this frame, when a state log is present.
    name : str
        Where the frame came from (file name or ``video.mp4#123``), for messages.
    """

    index: int
    time_s: float
    image: NDArray[np.uint8]
    attitude: Attitude | None = None
    name: str = ""
