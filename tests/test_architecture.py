"""The flight core never imports the simulator, evaluation, reporting, I/O or the CLI."""

from __future__ import annotations

import ast
from pathlib import Path

import saa

PKG = Path(saa.__file__).parent
OUTSIDE = ("sim", "eval", "report", "cli", "bench", "io", "runner", "calibrate")
FORBIDDEN_THIRD_PARTY = ("matplotlib", "tqdm")


def core_modules() -> list[Path]:
    out = []
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG)
        top = rel.parts[0].removesuffix(".py")
        if top in OUTSIDE or top in ("__main__",):
            continue
        out.append(p)
    return out


def _imports(p: Path) -> list[str]:
    tree = ast.parse(p.read_text(encoding="utf-8"))
    rel_pkg = ".".join(("saa",) + p.relative_to(PKG).parent.parts)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = rel_pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
                names.append(mod)
                if not node.module:
                    names += [f"{mod}.{a.name}" for a in node.names]
            else:
                names.append(node.module or "")
    return names


def test_there_is_a_core() -> None:
    names = {p.relative_to(PKG).as_posix() for p in core_modules()}
    assert {"pipeline.py", "camera.py", "enhance.py", "detect.py", "assess.py", "avoid.py"} <= names


def test_flight_core_imports_nothing_from_outside() -> None:
    bad = []
    for p in core_modules():
        for name in _imports(p):
            parts = name.split(".")
            if parts[0] == "saa" and len(parts) > 1 and parts[1] in OUTSIDE:
                bad.append(f"{p.relative_to(PKG)} imports {name}")
            if parts[0] in FORBIDDEN_THIRD_PARTY:
                bad.append(f"{p.relative_to(PKG)} imports {name}")
    assert not bad, "\n".join(bad)
