"""The documentation is a reference: no narration of how the work went, short module
docstrings, and a README whose Python example runs and whose command table is complete."""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import pytest

from _flights import dot_flight
from saa.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: Files exempt from the checks (none).
PENDING: set[str] = set()

MAX_MODULE_DOCSTRING_LINES = 40
SESSION = re.compile(r"\bsession\b", re.IGNORECASE)


def _rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def _text_files() -> list[Path]:
    files = [README]
    for top in ("src", "docs"):
        files += [p for p in (ROOT / top).rglob("*")
                  if p.is_file() and p.suffix in {".py", ".md", ".txt", ".toml", ".html", ".csv"}]
    return sorted(f for f in files if _rel(f) not in PENDING)


def test_no_narration_of_work_sessions():
    hits = []
    for p in _text_files():
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if SESSION.search(line):
                hits.append(f"{_rel(p)}:{n}: {line.strip()[:100]}")
    assert not hits, "narration ('session') found:\n" + "\n".join(hits)


def test_module_docstrings_are_short():
    long = []
    for p in sorted((ROOT / "src").rglob("*.py")):
        if _rel(p) in PENDING:
            continue
        doc = ast.get_docstring(ast.parse(p.read_text(encoding="utf-8")), clean=False)
        if doc and len(doc.splitlines()) > MAX_MODULE_DOCSTRING_LINES:
            long.append(f"{_rel(p)}: {len(doc.splitlines())} lines")
    assert not long, f"module docstrings over {MAX_MODULE_DOCSTRING_LINES} lines:\n" + "\n".join(long)


def test_checks_catch_what_they_look_for(tmp_path):
    assert SESSION.search("measured in Session 8") and not SESSION.search("sessions_dir")
    src = '"""' + "\n".join(["line"] * (MAX_MODULE_DOCSTRING_LINES + 1)) + '"""\n'
    doc = ast.get_docstring(ast.parse(src), clean=False)
    assert len(doc.splitlines()) > MAX_MODULE_DOCSTRING_LINES


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def test_readme_is_short():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 150


def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    blocks = _python_blocks(README.read_text(encoding="utf-8"))
    assert len(blocks) == 1, "the README has one Python example"
    code = blocks[0]
    assert len(code.splitlines()) <= 15
    dot_flight(tmp_path / "flight", n=30, snr=8.0)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    # the drifting dot (x = 80 + 0.2 k, y = 50 + 0.05 k) is reported where it is
    found = re.findall(r"frame (\d+): detection at x=([\d.]+) y=([\d.]+)", out)
    assert len(found) >= 10, out
    for k, x, y in found:
        assert abs(float(x) - (80 + 0.2 * int(k))) < 2 and abs(float(y) - (50 + 0.05 * int(k))) < 2


def _subcommands() -> set[str]:
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return set(action.choices)
    raise AssertionError("saa has no subcommands")


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_readme_command_table_lists_every_subcommand(name):
    table = [line for line in README.read_text(encoding="utf-8").splitlines() if line.startswith("| `saa ")]
    assert any(line.startswith(f"| `saa {name}") and line[len(f"| `saa {name}")] in " `" for line in table), \
        f"saa {name} is missing from the README's command table"
