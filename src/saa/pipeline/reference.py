"""Every setting of :class:`~saa.pipeline.config.PipelineConfig`, with its description and range.

One source each: a field's description is the first sentence of its entry in the numpydoc
``Attributes`` section of its config dataclass, and its allowed range is what that
dataclass's own validation checks (:func:`saa.core.validate.recording` collects the ranges
while ``__post_init__`` runs on the defaults; a range that depends on another field is the
one at the defaults). :func:`default_toml` is ``saa config --defaults`` (a TOML file of
every default, each key under a comment line); :func:`markdown` is ``docs/config.md``.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import textwrap
from dataclasses import dataclass
from typing import Any, Iterator

from ..core.validate import recording
from .config import PipelineConfig, _toml_value

__all__ = ["Setting", "default_toml", "field_docs", "markdown", "settings"]

_ROLE = re.compile(r":(?:class|mod|func|meth|attr|data|ref):`~?([^`]+)`")
_HEADER = re.compile(r"^(\w[\w ]*)\n-{3,}$", re.M)


@dataclass(frozen=True)
class Setting:
    """One key of the config.

    Attributes
    ----------
    table : str
        Its TOML table (``"tbd.measurement"``; ``""``: the top level).
    key : str
        The key.
    default : Any
        The default value (None: not set).
    description : str
        One line, plain text.
    allowed : str
        The allowed values (``""``: not checked at the defaults).
    """

    table: str
    key: str
    default: Any
    description: str
    allowed: str


def _plain(text: str) -> str:
    """Docstring markup as plain text: ``x`` -> x, :class:`~a.b.C` -> C, :mod:`a.b` -> a.b."""
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if m.group(0).count("~") else m.group(1), text)
    return re.sub(r"\s+", " ", text.replace("``", "").replace("*", "")).strip()


def _first_sentence(text: str) -> str:
    """Up to the first full stop that ends a sentence (not "e.g.", "i.e.", "cf.", "vs.")."""
    for m in re.finditer(r"\.(\s+|$)", text):
        if not re.search(r"(\be\.g|\bi\.e|\bcf|\bvs|\betc|\bapprox|\beq)$", text[: m.start()]):
            return text[: m.start() + 1]
    return text


def field_docs(cls: type) -> dict[str, str]:
    """``{field: first sentence}`` from the numpydoc ``Attributes`` section of ``cls`` (or
    its ``Parameters``, which some config dataclasses list their fields under)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    heads = list(_HEADER.finditer(doc))
    sections = {}
    for i, h in enumerate(heads):
        end = heads[i + 1].start() if i + 1 < len(heads) else len(doc)
        sections[h.group(1).strip()] = doc[h.end():end]
    body = sections.get("Attributes", sections.get("Parameters", ""))
    out: dict[str, str] = {}
    names: list[str] = []
    lines: list[str] = []

    def flush() -> None:
        para = " ".join(lines).split("\n\n")[0]
        for n in names:
            out[n] = _first_sentence(_plain(para))

    for line in body.splitlines():
        if line and not line.startswith(" "):
            flush()
            names = [n.strip() for n in re.split(r"\s:(?:\s|$)", line)[0].split(",") if n.strip()]
            lines = []
        elif not line.strip():
            if lines:
                lines.append("\n\n")
        else:
            lines.append(line.strip())
    flush()
    return out


def _ranges(cfg: Any) -> dict[str, str]:
    """The allowed values of each field of ``cfg``, from its own checks."""
    with recording() as seen:
        cfg.__post_init__()
    return {name.rsplit(".", 1)[-1]: allowed for name, allowed in seen.items()}


def settings(cfg: Any | None = None, table: str = "") -> Iterator[Setting]:
    """Every key of ``cfg`` (default: the default :class:`PipelineConfig`), tables after the
    top-level keys, depth first, in field order."""
    cfg = PipelineConfig() if cfg is None else cfg
    docs, allowed = field_docs(type(cfg)), _ranges(cfg)
    subs = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            subs.append(f.name)
            continue
        rng = "true|false" if isinstance(value, bool) else allowed.get(f.name, "")
        yield Setting(table, f.name, value, docs.get(f.name, ""), rng)
    for name in subs:
        yield from settings(getattr(cfg, name), f"{table}.{name}" if table else name)


def tables(cfg: Any | None = None, table: str = "") -> dict[str, str]:
    """``{table: description}`` of every table (from the parent's ``Attributes``)."""
    cfg = PipelineConfig() if cfg is None else cfg
    docs = field_docs(type(cfg))
    out: dict[str, str] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            name = f"{table}.{f.name}" if table else f.name
            out[name] = docs.get(f.name, "")
            out.update(tables(value, name))
    return out


def default_toml() -> str:
    """The default configuration as TOML, each key under a ``# description (allowed)`` comment.

    Loading it gives the defaults (``load_config``); a key not set by default (None) is
    shown as a comment.
    """
    lines = ["# saa: every setting and its default (saa config --defaults; docs/config.md).",
             "# A config file needs only the keys it changes; ranges are those at the defaults."]
    heads = tables()
    current = None
    for s in settings():
        if s.table != current:
            current = s.table
            if s.table:
                lines += ["", f"[{s.table}]" + (f"  # {heads[s.table]}" if heads.get(s.table) else "")]
        note = s.description + (f" ({s.allowed})" if s.allowed else "")
        lines += textwrap.wrap(note, 96, initial_indent="# ", subsequent_indent="#   ") or ["#"]
        if s.default is None:
            lines.append(f"# {s.key} =   (not set)")
        else:
            lines.append(f"{s.key} = {_toml_value(s.default)}")
    return "\n".join(lines) + "\n"


def markdown() -> str:
    """``docs/config.md``: one table of keys per TOML table (``saa config --markdown``)."""
    out = ["# Configuration reference", "",
           "Every setting of `saa run` / `saa detect` (`--config FILE`, TOML), its default, the",
           "values it accepts and what it does. Generated from the config dataclasses by",
           "`saa config --markdown > docs/config.md` (a test fails when this file is stale);",
           "`saa config --defaults` prints the same as a TOML file to start from. A file needs",
           "only the keys it changes; a range that depends on another key is the one at the",
           "defaults; a bad value fails at load time naming the file, the key and the range."]
    heads = tables()
    current = None
    for s in settings():
        if s.table != current:
            current = s.table
            title = f"`[{s.table}]`" if s.table else "Top level"
            out += ["", f"## {title}", ""]
            if heads.get(s.table):
                out += [heads[s.table], ""]
            out += ["| key | default | allowed | description |", "|---|---|---|---|"]
        default = "not set" if s.default is None else f"`{_toml_value(s.default)}`"
        cells = [f"`{s.key}`", default, s.allowed.replace("|", "\\|"), s.description.replace("|", "\\|")]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
