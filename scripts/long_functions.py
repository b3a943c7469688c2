#!/usr/bin/env python3
"""List the functions of ``src/`` longer than N lines (default 80), longest first.

``python scripts/long_functions.py [N]`` prints, per function, its total lines, the lines
after its docstring, and ``path:line name``.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def long_functions(limit: int) -> list[tuple[int, int, str]]:
    rows = []
    for p in sorted((ROOT / "src").rglob("*.py")):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            total = node.end_lineno - node.lineno + 1
            first = node.body[0]
            doc = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                and isinstance(first.value.value, str)
            code = node.end_lineno - (first.end_lineno + 1 if doc else first.lineno) + 1
            if total > limit:
                rows.append((total, code, f"{p.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return sorted(rows, reverse=True)


if __name__ == "__main__":
    for total, code, where in long_functions(int(sys.argv[1]) if len(sys.argv) > 1 else 80):
        print(f"{total:4d} lines ({code:3d} after the docstring)  {where}")
