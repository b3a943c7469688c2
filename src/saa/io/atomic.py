"""Atomic file output: write to a temporary name, rename on success.

A failed or interrupted run never leaves a half-written file that looks complete
(``../shared/DESIGN.md``): :class:`AtomicFile` writes ``name.partial`` and renames
it onto ``name`` only when its ``with`` block ends without an exception.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Iterable, Sequence

from .outdir import StagedOutput


class AtomicFile:
    """Context manager giving a text file that appears under ``path`` only on success.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with AtomicFile(d / "a.txt") as f:
    ...     _ = f.write("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """

    def __init__(self, path: str | os.PathLike[str], mode: str = "w", newline: str | None = "") -> None:
        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".partial")
        self.mode = mode
        self.newline = newline if "b" not in mode else None
        self._fh: IO[Any] | None = None

    def __enter__(self) -> IO[Any]:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if "b" in self.mode:
            self._fh = open(self.tmp, self.mode)
        else:
            # a path that is not UTF-8 (a surrogate in the text) is written escaped, not an error
            self._fh = open(self.tmp, self.mode, newline=self.newline, encoding="utf-8",
                            errors="backslashreplace")
        return self._fh

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        assert self._fh is not None
        try:
            self._fh.close()                      # may raise (disk full on the last flush)
            if et is None:
                os.replace(self.tmp, self.path)
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        if et is not None:
            self.tmp.unlink(missing_ok=True)


class CsvSink:
    """A CSV file written row by row, committed atomically by :meth:`close`.

    Use :meth:`abort` (or leave the ``with`` block by an exception) to discard it.
    """

    def __init__(self, path: str | os.PathLike[str], header: Sequence[str]) -> None:
        self._af = AtomicFile(path)
        self._fh = self._af.__enter__()
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(header)
        self.header = tuple(header)
        self.rows = 0

    def write(self, row: Sequence[Any]) -> None:
        self._w.writerow([_fmt(v) for v in row])
        self.rows += 1

    def writemany(self, rows: Iterable[Sequence[Any]]) -> None:
        for r in rows:
            self.write(r)

    def close(self) -> None:
        if self._fh is not None:
            self._af.__exit__(None, None, None)
            self._fh = None  # type: ignore[assignment]

    def abort(self) -> None:
        if self._fh is not None:
            self._af.__exit__(RuntimeError, RuntimeError("abort"), None)
            self._fh = None  # type: ignore[assignment]

    def __enter__(self) -> "CsvSink":
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        if et is None:
            self.close()
        else:
            self.abort()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}" if abs(v) < 1e5 else f"{v:.9g}"
    return v


def check_out_file(path: str | os.PathLike[str], what: str = "file") -> Path:
    """``path`` as a Path, or one-line InputError when a file cannot be written there (a folder
    in the way, a parent that is missing or not a folder): checked before long work starts."""
    from ..core.errors import InputError

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder; give a {what} name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{p}: {parent} is not a folder" if parent.exists() else f"{p}: no folder {parent}")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{p}: the folder {parent} is not writable")
    return p


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write JSON atomically (indent 2, sorted keys off, NaN written as null)."""
    with AtomicFile(path) as f:
        json.dump(_clean(data), f, indent=2)
        f.write("\n")


def write_csv(path: str | os.PathLike[str], header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Write a whole CSV atomically."""
    with CsvSink(path, header) as s:
        s.writemany(rows)


def _clean(obj: Any) -> Any:
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        obj = str(obj)
    if isinstance(obj, str):
        try:
            obj.encode("utf-8")
        except UnicodeEncodeError:     # a path that is not UTF-8: its bytes written as \xNN
            obj = obj.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return obj


#: A folder built under a temporary name and swapped into place on success
#: (:class:`saa.io.outdir.StagedOutput`; the name is kept for its callers).
StagedDir = StagedOutput
