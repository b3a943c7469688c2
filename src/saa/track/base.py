"""The track stage's role: this frame's detections in, the live tracks out.

A tracker offers::

    step(time_s, detections, attitude=None) -> list[Track]
    reset()                                   # forget every track; ids start again at 1

``detections`` are in raw-frame pixels (N = 0: none this frame); ``attitude`` is the
platform's at the frame (radians; None when unknown). The time must not decrease.
Implementation: :class:`saa.track.tracker.Tracker` (its ``backend`` "lean" or "stonesoup").
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from ..core.frame import Attitude
from ..core.types import Detections, Track

__all__ = ["TrackerProtocol"]


@runtime_checkable
class TrackerProtocol(Protocol):
    """The role of a tracker (see the module docstring)."""

    def step(self, time_s: float, detections: Detections, attitude: Attitude | None = None) -> list[Track]:
        """Advance to ``time_s`` with this frame's detections; the live tracks."""
        ...

    def reset(self) -> None:
        """Forget every track."""
        ...
