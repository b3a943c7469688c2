"""The shape of the package: the flight core never imports the simulator, evaluation,
reporting, I/O or the CLI, and no module imports itself through others (no import cycle,
function-level imports included)."""

from __future__ import annotations

import ast
from pathlib import Path

import saa

PKG = Path(saa.__file__).parent
OUTSIDE = ("sim", "eval", "report", "cli", "bench", "io", "runner", "onboard")
CORE_PACKAGES = ("core", "stabilise", "enhance", "tbd", "detect", "track", "assess", "avoid", "pipeline")
FORBIDDEN_THIRD_PARTY = ("matplotlib", "tqdm")


def _module(p: Path) -> str:
    parts = ("saa",) + p.relative_to(PKG).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def all_modules() -> dict[str, Path]:
    return {_module(p): p for p in sorted(PKG.rglob("*.py"))}


def core_modules() -> list[Path]:
    out = []
    for p in sorted(PKG.rglob("*.py")):
        top = p.relative_to(PKG).parts[0].removesuffix(".py")
        if top in OUTSIDE or top in ("__main__",):
            continue
        out.append(p)
    return out


def _imports(p: Path, known: set[str] | None = None) -> list[str]:
    """Every module ``p`` imports, at any depth of its code; ``from X import name`` counts as
    an import of ``X.name`` where that is a module of ``known``."""
    tree = ast.parse(p.read_text(encoding="utf-8"))
    here = _module(p).split(".")
    if p.name != "__init__.py":
        here = here[:-1]
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names if known is not None and f"{mod}.{a.name}" in known]
            if not node.module and not subs:
                subs = [f"{mod}.{a.name}" for a in node.names]
            names += subs if subs and len(subs) == len(node.names) else [mod] + subs
    return names


def test_there_is_a_core() -> None:
    names = {p.relative_to(PKG).parts[0] for p in core_modules()}
    assert set(CORE_PACKAGES) <= names
    for pkg in CORE_PACKAGES:
        assert (PKG / pkg / "__init__.py").exists(), f"saa.{pkg} is a package"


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


def import_graph() -> dict[str, set[str]]:
    mods = all_modules()
    known = set(mods)
    graph: dict[str, set[str]] = {}
    for name, p in mods.items():
        graph[name] = {m for m in _imports(p, known) if m in known and m != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles() -> None:
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_cycle_finder_sees_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
