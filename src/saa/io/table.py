"""One CSV reader for the project's tables (state logs, truth, results), one JSON reader for
the metadata beside them.

:func:`read_columns` reads a CSV with a header into stripped string columns and
turns every problem into a one-line :class:`~saa.core.errors.InputError` naming the
file (and line): unreadable, not text, empty, missing required columns, a row
with the wrong number of fields. Callers convert the columns they need.
:func:`read_json_object` reads a ``meta.json`` / ``run.json`` the same way.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Sequence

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


def read_json_object(path: str | Path) -> dict[str, Any]:
    """The JSON object in ``path``, or an InputError naming the file (unreadable, not text,
    not valid JSON, or JSON that is not an object).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "meta.json"
    >>> _ = p.write_text('{"fps": 30}')
    >>> read_json_object(p)
    {'fps': 30}
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: must hold a JSON object")
    return data
