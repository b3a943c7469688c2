"""One CSV reader for the project's tables (state logs, truth, results).

:func:`read_columns` reads a CSV with a header into stripped string columns and
turns every problem into a one-line :class:`~saa.core.errors.InputError` naming the
file (and line): unreadable, not text, empty, missing required columns, a row
with the wrong number of fields. Callers convert the columns they need.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Sequence

from ..core.errors import InputError


def read_columns(path: str | Path, required: Sequence[str] = (), *, what: str = "file"
                 ) -> dict[str, list[str]]:
    """Columns of a CSV file as lists of stripped strings, in header order.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "t.csv"
    >>> _ = p.write_text("a,b\\n1, 2\\n\\n3,4\\n")
    >>> read_columns(p, ["a"])
    {'a': ['1', '3'], 'b': ['2', '4']}
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text CSV file") from None
    if not rows:
        raise InputError(f"{path}: empty {what} (no header)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    cols: dict[str, list[str]] = {h: [] for h in header}
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{path}: line {ln}: expected {len(header)} fields, got {len(row)}")
        for h, c in zip(header, row):
            cols[h].append(c.strip())
    return cols


