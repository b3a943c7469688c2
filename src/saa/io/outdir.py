"""Output folders that never destroy what is not their own, and appear whole or not at all.

:func:`claim_output` checks a command's ``--out`` before any work: not empty, not the
source nor inside it nor above it, not the working directory or one of its parents, its
nearest existing parent a writable folder; an existing folder there is replaced only when
it is empty or is this command family's own output, recognised by its manifest (a JSON
object with ``saa_version``, and a ``written_by`` among ``writers`` when given:
``run.json`` for results folders, ``meta.json`` for simulated flights). Anything else is
refused unless ``force``. It also removes the debris of killed runs into the same place
(a staging folder whose process is gone) and puts back a previous output that a kill
left set aside during the swap.

:class:`StagedOutput` builds the folder under ``.NAME.PID.saa-staging`` beside it and on
success exchanges the two in one ``renameat2(RENAME_EXCHANGE)`` call (two renames where the
system lacks it), then deletes the old one: a reader sees the old folder or the new one,
never a mix, and a failed or interrupted run leaves the old folder as it was.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import os
import shutil
from pathlib import Path
from types import TracebackType
from typing import Sequence

from ..core.errors import InputError

STAGING = "saa-staging"
OLD = "saa-old"

#: Output folders committed by this process, in order (the CLI names the last one when an
#: interrupt comes after it: that output is complete).
COMMITTED: list[Path] = []


def _debris_name(out: Path, kind: str, pid: int | None = None) -> Path:
    return out.with_name(f".{out.name}.{os.getpid() if pid is None else pid}.{kind}")


def is_own_output(folder: Path, manifest: str, writers: Sequence[str] | None = None, *,
                  stamped: bool = True) -> bool:
    """Whether ``folder/manifest`` is a manifest written by saa (and by one of ``writers``);
    ``stamped=False``: any JSON object there (the study-type commands' manifests)."""
    try:
        data = json.loads((folder / manifest).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    if not isinstance(data, dict) or (stamped and "saa_version" not in data):
        return False
    return writers is None or data.get("written_by") in writers


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_debris(out: Path) -> None:
    """Remove staging folders of dead runs into ``out``; restore an old output set aside."""
    parent = out.parent
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    prefix = f".{out.name}."
    for p in entries:
        name = p.name
        if not name.startswith(prefix):
            continue
        rest = name[len(prefix):].split(".")
        if len(rest) != 2 or not rest[0].isdigit() or rest[1] not in (STAGING, OLD):
            continue
        pid = int(rest[0])
        if pid != os.getpid() and _pid_alive(pid):
            continue
        if rest[1] == OLD and not out.exists():
            os.replace(p, out)           # killed between the two renames: put the old one back
        else:
            shutil.rmtree(p, ignore_errors=True)


def claim_output(out: str | os.PathLike[str], *, manifest: str, writers: Sequence[str] | None = None,
                 sources: Sequence[str | os.PathLike[str]] = (), force: bool = False,
                 what: str = "output folder", stamped: bool = True) -> Path:
    """Check ``out`` as a command's output folder (module docstring); return it as a Path.

    Raises
    ------
    InputError
        One line naming ``out`` and why it cannot be used.
    """
    if str(out).strip() == "":
        raise InputError("--out: empty path (name the output folder)")
    path = Path(out)
    full = Path(os.path.abspath(path))
    here = Path(os.path.abspath(os.getcwd()))
    if full == here or full in here.parents:
        raise InputError(f"{path}: is the working directory or one of its parents; name a new folder for --out")
    for s in sources:
        sp = Path(os.path.abspath(s))
        try:
            sp_real = sp.resolve()
            full_real = full.resolve()
        except (OSError, RuntimeError):
            sp_real, full_real = sp, full
        if full_real == sp_real or sp_real in full_real.parents:
            raise InputError(f"{path}: is the source {s} or inside it; write the output elsewhere")
        if full_real in sp_real.parents:
            raise InputError(f"{path}: holds the source {s}; write the output elsewhere")
    anc = full.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise InputError(f"{path}: {anc} is not a folder")
    if full.parent.exists() and not full.parent.is_dir():
        raise InputError(f"{path}: {full.parent} is not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write in {anc} (permission denied)")
    clean_debris(full)
    if full.is_symlink() and not force:
        raise InputError(f"{path}: is a symbolic link; saa replaces output folders as a whole, "
                         "so it will not write there (use --force to replace the link)")
    if full.exists() and not force:
        if not full.is_dir():
            raise InputError(f"{path}: exists and is not a folder (use --force to replace it)")
        try:
            empty = not any(full.iterdir())
        except OSError as exc:
            raise InputError(f"{path}: cannot read the folder ({exc.strerror})") from None
        if not empty and not is_own_output(full, manifest, writers, stamped=stamped):
            raise InputError(f"{path}: holds files that are not a saa {what} (no {manifest} written by saa); "
                             "choose a new folder, or add --force to replace it")
    return path


def claim_folder(out: str | os.PathLike[str], manifest: str, *, force: bool = False,
                 sources: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """:func:`claim_output` for a command that writes its named files into ``out`` (a study,
    a benchmark): ``out`` must be new, empty, or hold that command's ``manifest``."""
    return claim_output(out, manifest=manifest, sources=sources, force=force, stamped=False,
                        what="output folder of this command")


# ---------------------------------------------------------------------------- swap
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically exchange two paths (Linux ``renameat2``); False where unsupported."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError, TypeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(e, os.strerror(e), str(b))


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


class StagedOutput:
    """Build a folder beside ``path`` and swap it into place on success (module docstring).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "r"
    >>> with StagedOutput(out) as tmp:
    ...     _ = (tmp / "a.txt").write_text("1")
    >>> sorted(p.name for p in out.iterdir()), sorted(p.name for p in out.parent.iterdir())
    (['a.txt'], ['r'])
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(os.path.abspath(path))
        self.tmp = _debris_name(self.path, STAGING)

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _remove(self.tmp)
        self.tmp.mkdir()
        return self.tmp

    def commit(self) -> None:
        """Swap the staged folder into place and delete the previous output."""
        self._swap()
        COMMITTED.append(self.path)

    def _swap(self) -> None:
        if not (self.path.exists() or self.path.is_symlink()):
            os.replace(self.tmp, self.path)
            return
        if self.path.is_dir() and not self.path.is_symlink() and _exchange(self.tmp, self.path):
            _remove(self.tmp)                      # now holds the previous output
            return
        old = _debris_name(self.path, OLD)
        _remove(old)
        os.replace(self.path, old)
        os.replace(self.tmp, self.path)
        _remove(old)

    def abort(self) -> None:
        _remove(self.tmp)
        old = _debris_name(self.path, OLD)
        if (old.exists() or old.is_symlink()) and not (self.path.exists() or self.path.is_symlink()):
            os.replace(old, self.path)            # interrupted between the two renames: put it back

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        if et is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()
