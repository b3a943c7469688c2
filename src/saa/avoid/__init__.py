"""Avoidance (chapter section 10.6): the bearing-based exponential error law turned into a
heading and climb command.
"""

from .base import AvoiderProtocol
from .avoider import AvoidConfig, Avoider, COMMAND_COLUMNS, command_row

__all__ = [
    "AvoidConfig",
    "Avoider",
    "AvoiderProtocol",
    "COMMAND_COLUMNS",
    "command_row",
]
