"""The assess stage's role: the live tracks in, one alert per assessed track out.

An assessor offers ``step(time_s, tracks) -> list[Alert]`` (sorted by track id) and
``reset()`` (forget every track's history). Implementation: :class:`saa.assess.assessor.Assessor`.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

from ..core.types import Alert, Track

__all__ = ["AssessorProtocol"]


@runtime_checkable
class AssessorProtocol(Protocol):
    """The role of an assessor (see the module docstring)."""

    def step(self, time_s: float, tracks: Sequence[Track]) -> list[Alert]:
        """Assess this frame's tracks."""
        ...

    def reset(self) -> None:
        """Forget every track's history and level."""
        ...
