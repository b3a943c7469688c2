"""Threat assessment (chapter section 10.6): constant bearing, looming and time to collision
give each track an alert level.
"""

from .base import AssessorProtocol
from .assessor import LEVELS, AssessConfig, Assessor

__all__ = [
    "AssessConfig",
    "Assessor",
    "AssessorProtocol",
    "LEVELS",
]
