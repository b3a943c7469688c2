"""The ``saa`` command line: a thin layer over importable functions.

Each subcommand lives in its own module with ``register(subparsers)``; user
mistakes (:class:`saa.core.errors.InputError`) become a one-line message and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from .. import __version__
from ..core.errors import InputError

#: Subcommand modules, in the order shown by ``saa --help``.
COMMANDS = (
    "run", "simulate", "evaluate", "study", "scenarios", "closedloop", "dataset",
    "bench", "demo", "calibrate", "stabilisation", "clutter", "train",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with one line, as for other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="saa", description="Vision-based sense-and-avoid for unmanned aircraft.")
    parser.add_argument("--version", action="version", version=f"saa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"saa.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"saa.cli.{name}":
                continue  # subcommand not built yet
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except InputError as exc:
        print(f"saa {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"saa {args.command}: interrupted; no output was committed", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
