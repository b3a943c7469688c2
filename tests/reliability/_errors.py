"""The shape of a bad-input failure: one line on stderr, ``saa CMD: ...``, no traceback."""

from __future__ import annotations

import pytest


def one_line(capsys: pytest.CaptureFixture[str], cmd: str, *needles: str) -> str:
    """The single stderr line of a failed command, checked to start ``saa CMD: `` and to hold each needle."""
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"saa {cmd}: ") and "Traceback" not in lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]
