"""The ``saa`` command line: a thin layer over importable functions.

Each subcommand lives in its own module with ``register(subparsers)``. Whatever goes
wrong ends as one line on stderr, ``saa CMD: FILE: FIELD: problem``, with no traceback
(``--debug``, before or after the command name, shows it):

* bad input (:class:`saa.core.errors.InputError`, its ``ConfigError``) and a file-system
  fault (an ``OSError``: read-only folder, full disk, a path that is not a folder) exit 2;
* an interrupt (Ctrl-C, or SIGTERM, handled the same way) exits 130 (143 for SIGTERM) with
  nothing committed (or, when it comes after the output was swapped in, says so: that output
  is complete);
* anything else is a bug: exit 1 with its one-line description.

Warnings go through :mod:`logging` as ``saa CMD: warning: ...`` lines. FFmpeg's and
OpenCV's own log output is silenced (``OPENCV_FFMPEG_LOGLEVEL``, ``OPENCV_LOG_LEVEL``;
set either in the environment to see it).
"""

from __future__ import annotations

import os

# before OpenCV is first imported: its FFmpeg backend reads these once
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")       # AV_LOG_QUIET
os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")

import argparse  # noqa: E402
import importlib  # noqa: E402
import logging  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import traceback  # noqa: E402
from typing import Any, Sequence  # noqa: E402

from .. import __version__  # noqa: E402
from ..core.errors import InputError  # noqa: E402

#: Subcommand modules, in the order shown by ``saa --help``.
COMMANDS = (
    "run", "record", "simulate", "evaluate", "study", "scenarios", "closedloop", "sensor_model", "dataset",
    "bench", "demo", "calibrate", "calibrate-imu", "stabilisation", "clutter", "config", "soak", "train",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with one line, as for other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so it unwinds as for Ctrl-C."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="saa", description="Vision-based sense-and-avoid for unmanned aircraft.")
    parser.add_argument("--version", action="version", version=f"saa {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"saa.cli.{name.replace('-', '_')}")
        except ModuleNotFoundError as exc:
            if exc.name == f"saa.cli.{name}":
                continue  # subcommand not built yet
            raise
        mod.register(sub)
    for p in sub.choices.values():
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of an error")
        opts = {o for a in p._actions for o in a.option_strings}
        if "--out" in opts and "--force" not in opts:   # every command that writes a folder
            p.add_argument("--force", action="store_true",
                           help="write into --out even when it holds files that are not this command's")
    return parser


class _LineFormatter(logging.Formatter):
    def __init__(self, command: str) -> None:
        super().__init__()
        self.command = command

    def format(self, record: logging.LogRecord) -> str:
        level = "warning" if record.levelno == logging.WARNING else record.levelname.lower()
        text = " ".join(record.getMessage().split("\n"))
        return f"saa {self.command}: {level}: {text}"


def setup_logging(command: str, debug: bool = False) -> logging.Handler:
    """Print the ``saa`` loggers' warnings (and errors) as one line each on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LineFormatter(command))
    root = logging.getLogger("saa")
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if debug else logging.WARNING)
    logging.captureWarnings(False)
    return handler


def _oserror_line(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else ""
    what = exc.strerror or str(exc)
    return f"{where}: {what}" if where else what


def main(argv: Sequence[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):   # a path that is not UTF-8 prints as its bytes
        try:
            stream.reconfigure(errors="surrogateescape")  # type: ignore[union-attr]
        except (AttributeError, ValueError):
            pass
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:                  # not the main thread (an embedding program's worker)
        pass
    cmd = "?"
    from ..io.outdir import COMMITTED

    n_committed = len(COMMITTED)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        cmd = args.command
        return _run(args)
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        done = COMMITTED[n_committed:]
        if done:   # after the output was swapped in: it is whole, only the exit was cut short
            print(f"saa {cmd}: {what} after committing {done[-1]} (that output is complete)", file=sys.stderr)
        else:
            print(f"saa {cmd}: {what}; no output was committed", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _run(args: argparse.Namespace) -> int:
    """The subcommand, its errors as one line (module docstring)."""
    from ..runner.warnlog import collecting

    cmd = args.command
    debug = bool(getattr(args, "debug", False))
    handler = setup_logging(cmd, debug)
    try:
        with collecting():
            rc = args.func(args)
    except (InputError, OSError, UnicodeError, MemoryError, RecursionError) as exc:
        if debug:
            traceback.print_exc()
        if isinstance(exc, InputError):
            line = str(exc)
        elif isinstance(exc, OSError):
            line = _oserror_line(exc)
        elif isinstance(exc, UnicodeError):
            line = f"text that is not UTF-8 ({exc})"
        else:
            line = f"{type(exc).__name__}: out of memory or too deeply nested input"
        print(f"saa {cmd}: {' '.join(line.split(chr(10)))}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - a bug: one line, the traceback under --debug
        if debug:
            traceback.print_exc()
        text = " ".join(str(exc).split())[:300]
        print(f"saa {cmd}: internal error: {type(exc).__name__}: {text} (run with --debug for the traceback)",
              file=sys.stderr)
        return 1
    finally:
        logging.getLogger("saa").removeHandler(handler)
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
