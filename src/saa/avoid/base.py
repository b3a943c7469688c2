"""The avoid stage's role: the tracks and their alerts in, one command out.

An avoider offers ``step(time_s, tracks, alerts) -> Command`` (inactive when there is no
conflict) and ``reset()`` (back on the original course). Implementation:
:class:`saa.avoid.avoider.Avoider`.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

from ..core.types import Alert, Command, Track

__all__ = ["AvoiderProtocol"]


@runtime_checkable
class AvoiderProtocol(Protocol):
    """The role of an avoider (see the module docstring)."""

    def step(self, time_s: float, tracks: Sequence[Track], alerts: Sequence[Alert]) -> Command:
        """One frame: the command."""
        ...

    def reset(self) -> None:
        """Forget the conflict and the command."""
        ...
