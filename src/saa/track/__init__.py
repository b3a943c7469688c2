"""Tracking stage: angle-only extended Kalman tracks and a track file manager.

See :mod:`saa.track.tracker` for the method, the frames and what comes from
Stone Soup.
"""

from .base import TrackerProtocol
from .tracker import Tracker, TrackerConfig

__all__ = ["Tracker", "TrackerConfig", "TrackerProtocol"]
