"""``saa bench``: per-stage milliseconds per frame and frames per second at 1024x768."""

from __future__ import annotations

import argparse
import importlib
import math
import os
import platform

from ..bench import MODULES, BenchRow


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("bench", help="benchmark every stage at 1024x768")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for smoke tests)")
    p.add_argument("--only", nargs="*", choices=MODULES, help="benchmark groups to run")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run the groups N times in turn and report each row's median (and range): "
                        "separate runs on a shared machine scatter by 5-10 %%")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    if not 1 <= args.repeat <= 100:
        from ..core.errors import ConfigError

        raise ConfigError(f"--repeat: must be an integer in [1, 100], got {args.repeat}")
    if args.json:
        from ..io.atomic import check_out_file

        check_out_file(args.json, "JSON file")
    print(f"saa bench on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    mods = []
    for name in args.only or MODULES:
        try:
            mods.append(importlib.import_module(f"saa.bench.{name}"))
        except ModuleNotFoundError as exc:
            if exc.name == f"saa.bench.{name}":
                continue
            raise
    runs = [[row for mod in mods for row in mod.run(args.quick)] for _ in range(args.repeat)]
    rows = runs[0] if args.repeat == 1 else combine_runs(runs)
    print(format_table(rows))
    if args.json:
        from ..io.atomic import write_json

        write_json(args.json, [dict(r.__dict__, fps=r.fps, speedup=r.speedup,
                                    runs_ms=[run[i].ms_per_frame for run in runs])
                               for i, r in enumerate(rows)])
    return 0


def combine_runs(runs: list[list[BenchRow]]) -> list[BenchRow]:
    """One row per row of the first run: the median ms/frame and baseline over the runs (the
    same rows in the same order), the range of ms/frame in the note.

    >>> a = [BenchRow("g", "x", 2.0, 4.0)]; b = [BenchRow("g", "x", 3.0, 5.0)]; c = [BenchRow("g", "x", 7.0, 6.0)]
    >>> r = combine_runs([a, b, c])[0]
    >>> r.ms_per_frame, r.baseline_ms, r.note
    (3.0, 5.0, 'median of 3 runs, 2.00-7.00 ms')
    """
    import statistics

    out = []
    for i, first in enumerate(runs[0]):
        same = [run[i] for run in runs]
        if any((r.group, r.name) != (first.group, first.name) for r in same):
            raise RuntimeError(f"bench rows differ between runs at row {i} ({first.name})")
        ms = [r.ms_per_frame for r in same]
        base = [r.baseline_ms for r in same]
        note = f"median of {len(runs)} runs, {min(ms):.2f}-{max(ms):.2f} ms"
        out.append(BenchRow(first.group, first.name, statistics.median(ms),
                            statistics.median(base) if all(math.isfinite(b) for b in base) else float("nan"),
                            f"{note}; {first.note}" if first.note else note))
    return out


def format_table(rows: list[BenchRow]) -> str:
    head = f"{'group':<10} {'stage':<44} {'ms/frame':>9} {'fps':>8} {'baseline ms':>12} {'speedup':>8}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        base = f"{r.baseline_ms:12.2f}" if math.isfinite(r.baseline_ms) else f"{'':>12}"
        sp = f"{r.speedup:7.1f}x" if math.isfinite(r.speedup) else f"{'':>8}"
        lines.append(f"{r.group:<10} {r.name:<44} {r.ms_per_frame:9.3f} {r.fps:8.1f} {base} {sp}  {r.note}")
    return "\n".join(lines)
