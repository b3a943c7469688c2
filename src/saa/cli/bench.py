"""``saa bench``: per-stage milliseconds per frame and frames per second at 1024x768."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform

from ..bench import MODULES, BenchRow


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("bench", help="benchmark every stage at 1024x768")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for smoke tests)")
    p.add_argument("--only", nargs="*", choices=MODULES, help="benchmark groups to run")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    rows: list[BenchRow] = []
    print(f"saa bench on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    for name in args.only or MODULES:
        try:
            mod = importlib.import_module(f"saa.bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"saa.bench.{name}":
                continue
            raise
        rows.extend(mod.run(args.quick))
    print(format_table(rows))
    if args.json:
        from ..io.atomic import write_json

        write_json(args.json, [dict(r.__dict__, fps=r.fps, speedup=r.speedup) for r in rows])
    return 0


def format_table(rows: list[BenchRow]) -> str:
    head = f"{'group':<10} {'stage':<44} {'ms/frame':>9} {'fps':>8} {'baseline ms':>12} {'speedup':>8}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        base = f"{r.baseline_ms:12.2f}" if math.isfinite(r.baseline_ms) else f"{'':>12}"
        sp = f"{r.speedup:7.1f}x" if math.isfinite(r.speedup) else f"{'':>8}"
        lines.append(f"{r.group:<10} {r.name:<44} {r.ms_per_frame:9.3f} {r.fps:8.1f} {base} {sp}  {r.note}")
    return "\n".join(lines)
