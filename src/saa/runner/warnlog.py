"""The warnings of one run: one line each on stderr (through :mod:`logging`) and in ``run.json``.

Any code emits a warning in one of two ways, and both land here while a run collects:

* ``logging.getLogger(__name__).warning("FILE: FIELD: problem")`` from any module of the
  package (every ``saa.*`` logger propagates to the ``saa`` logger), or
* ``warnings.warn("FILE: FIELD: problem")`` (the flight core, which logs nothing itself).

:func:`collecting` attaches a handler to the ``saa`` logger and routes
:func:`warnings.warn` into it (text only, no source line), so each warning is one record;
the command line prints the records as ``saa CMD: warning: ...``
(:func:`saa.cli.setup_logging`) and collects around the whole command, and the runner
writes the collected list (a nested collector starts from the outer one's) into
``run.json["warnings"]``. Code running in a forked worker process (the pipeline's front
stages) logs in that process: its warnings reach stderr but not the list.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from typing import Any, Iterator

LOGGER = "saa"
_log = logging.getLogger(LOGGER + ".warnings")


class WarningList(logging.Handler):
    """Collects the text of every WARNING-or-worse record of the ``saa`` loggers."""

    #: At most this many messages are kept (a long run warning every frame stays small);
    #: ``count`` is the true number.
    limit = 1000

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.messages: list[str] = []
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.messages) >= self.limit:
            return
        try:
            self.messages.append(record.getMessage())
        except Exception:                      # noqa: BLE001 - a bad format is still a warning
            self.messages.append(str(record.msg))


_active: list[WarningList] = []


def show_as_log(message: Any, category: type[Warning], filename: str, lineno: int, file: Any = None,
          line: str | None = None) -> None:
    text = str(message)
    if category not in (UserWarning, RuntimeWarning):
        text = f"{category.__name__}: {text}"
    _log.warning("%s", text)


@contextlib.contextmanager
def collecting() -> Iterator[WarningList]:
    """Collect the run's warnings into the yielded handler's ``messages`` (module docstring)."""
    handler = WarningList()
    if _active:            # nested (the command line collects around the run): start from its list
        handler.messages = list(_active[-1].messages)
        handler.count = _active[-1].count
    root = logging.getLogger(LOGGER)
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.WARNING:
        old_level = root.level
        root.setLevel(logging.WARNING)
    else:
        old_level = None
    old_show = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always", UserWarning)
        warnings.showwarning = show_as_log
        outer = _active[-1] if _active else None
        if outer is not None:
            root.removeHandler(outer)          # one record is counted once
        _active.append(handler)
        try:
            yield handler
        finally:
            _active.pop()
            warnings.showwarning = old_show
            root.removeHandler(handler)
            if outer is not None:
                outer.messages[:] = handler.messages
                outer.count = handler.count
                root.addHandler(outer)
            if old_level is not None:
                root.setLevel(old_level)
