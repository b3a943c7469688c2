"""``saa config``: every setting, its default, its range and what it does."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("config", help="print every setting with its default, range and description",
                       description="Print the default configuration: as TOML with one comment line per "
                                   "key (--defaults, a file to start from), or as the Markdown reference "
                                   "of docs/config.md (--markdown).")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--defaults", action="store_true", help="the default TOML, commented (default)")
    what.add_argument("--markdown", action="store_true", help="the reference as Markdown (docs/config.md)")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    from ..pipeline.reference import default_toml, markdown

    sys.stdout.write(markdown() if args.markdown else default_toml())
    return 0
