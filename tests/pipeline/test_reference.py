"""``saa config``: the defaults as commented TOML and docs/config.md, from one source each
(the dataclasses' ``Attributes`` and their own checks)."""

from __future__ import annotations

import contextlib
import io
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from saa.cli import main
from saa.core.validate import check_choice, check_range
from saa.pipeline.config import PipelineConfig, load_config
from saa.pipeline.reference import default_toml, field_docs, markdown, settings

DOCS = Path(__file__).resolve().parents[2] / "docs" / "config.md"


@dataclass(frozen=True)
class _Example:
    """An example config.

    Attributes
    ----------
    beta : float
        Weight of the past, e.g. 0.9. More text that is not the summary.
    kind, other : str
        Two fields, one entry.
    flag : bool
        A switch.

    Notes
    -----
    not : a field
        Not read.
    """

    beta: float = 0.9
    kind: str = "a"
    other: str = "b"
    flag: bool = False

    def __post_init__(self) -> None:
        check_range("example.beta", self.beta, 0, 1, hi_open=True)
        check_choice("kind", self.kind, ("a", "b"))


def _cli(*argv: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["config", *argv]) == 0
    return out.getvalue()


def test_field_docs_read_the_attributes_section() -> None:
    assert field_docs(_Example) == {"beta": "Weight of the past, e.g. 0.9.", "kind": "Two fields, one entry.",
                                    "other": "Two fields, one entry.", "flag": "A switch."}


def test_ranges_come_from_the_checks() -> None:
    got = {s.key: s.allowed for s in settings(_Example())}
    assert got == {"beta": "in [0, 1)", "kind": "one of a|b", "other": "", "flag": "true|false"}


def test_defaults_toml_loads_back_to_the_defaults(tmp_path: Path) -> None:
    text = _cli("--defaults")
    assert text == _cli() == default_toml()
    assert "# threshold =   (not set)" in text and "[tbd.measurement]" in text
    (tmp_path / "d.toml").write_text(text)
    assert load_config(tmp_path / "d.toml") == PipelineConfig()
    assert tomllib.loads(text)["tbd"]["filter"] == "local"


def test_every_setting_is_described_with_its_range() -> None:
    rows = list(settings())
    assert len(rows) > 180
    assert not [f"{s.table}.{s.key}" for s in rows if not s.description]
    assert not [f"{s.table}.{s.key}" for s in rows if not s.allowed]
    track = {s.key: s for s in rows if s.table == "track"}
    assert track["sigma_px"].allowed == "in (0, 100]"                   # the check's own range


def test_docs_config_md_is_current() -> None:
    """Regenerate with ``saa config --markdown > docs/config.md``."""
    assert DOCS.read_text(encoding="utf-8") == markdown() == _cli("--markdown")


def test_markdown_lists_every_table() -> None:
    text = markdown()
    for table in ("camera", "stabilise", "skymask", "enhance", "enhance.clutter", "tbd", "tbd.measurement",
                  "detect", "track", "assess", "avoid", "artefacts", "declare", "hold"):
        assert f"## `[{table}]`" in text


def test_config_options_are_exclusive() -> None:
    with pytest.raises(SystemExit):
        with contextlib.redirect_stderr(io.StringIO()):
            main(["config", "--defaults", "--markdown"])
