"""Paths that OpenCV can open, whatever bytes the file system holds.

OpenCV takes file names as UTF-8 text; a POSIX path need not be UTF-8 (Python keeps
such bytes as lone surrogates), and OpenCV's video writer crashes on one. :func:`cv_path`
gives OpenCV a UTF-8 name for the same file: the path itself when it is valid UTF-8,
else a name inside a private temporary folder whose symbolic link points at the file's
folder (or at the file), so the file is read or written where it belongs.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


@contextlib.contextmanager
def cv_path(path: str | os.PathLike[str]) -> Iterator[str]:
    """A UTF-8 file name for ``path`` that OpenCV can read or create (module docstring)."""
    p = Path(path)
    if _utf8(str(p)):
        yield str(p)
        return
    tmp = tempfile.mkdtemp(prefix="saa-cv-")
    try:
        full = Path(os.path.abspath(p))
        if _utf8(full.name):
            os.symlink(full.parent, os.path.join(tmp, "d"))
            name = os.path.join(tmp, "d", full.name)
        else:
            suffix = full.suffix if _utf8(full.suffix) else ""
            name = os.path.join(tmp, "f" + suffix)
            os.symlink(full, name)
        yield name
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
