"""Errors that the command line turns into a one-line message and exit code 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad user input: a missing file, a corrupt frame, an out-of-range value.

    The message is one line and names the file (or key) and the problem.
    """


class ConfigError(InputError, ValueError):
    """A configuration value out of its allowed range, or an unknown key."""
