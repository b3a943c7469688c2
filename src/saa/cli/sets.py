"""``--set STAGE.KEY=VALUE``: pipeline config overrides on the command line (``saa dataset``,
``saa clutter-study``)."""

from __future__ import annotations

import argparse
import tomllib
from typing import Any

from ..core.errors import InputError

__all__ = ["add_set_option", "parse_sets"]


def add_set_option(p: argparse.ArgumentParser) -> None:
    """The repeatable ``--set`` option, into ``args.set``."""
    p.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE",
                   help="config override, e.g. detect.max_targets=1 (TOML value syntax)")


def parse_sets(items: list[str]) -> dict[str, Any]:
    """The nested override dict of ``--set`` items (a value that is not TOML is a string).

    Examples
    --------
    >>> parse_sets(["tbd.beta=0.97", "enhance.clutter.enabled=true", "tbd.filter=local"])
    {'tbd': {'beta': 0.97, 'filter': 'local'}, 'enhance': {'clutter': {'enabled': True}}}
    """
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it or "." not in it.split("=", 1)[0]:
            raise InputError(f"--set {it!r}: expected STAGE.KEY=VALUE")
        key, val = it.split("=", 1)
        try:
            v = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            v = val  # a bare word: a string
        d = out
        parts = key.strip().split(".")
        for k in parts[:-1]:
            d = d.setdefault(k, {})
        d[parts[-1]] = v
    return out
