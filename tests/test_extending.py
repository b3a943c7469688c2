"""``docs/extending.md`` works as written: its Python example runs and prints what it says,
and its entry-point snippets register that detector for a config to select by name."""

from __future__ import annotations

import contextlib
import io
import re
import tomllib
from pathlib import Path

import numpy as np

from saa.core.camera import Camera
from saa.detect.base import DETECTORS
from saa.pipeline import Pipeline
from saa.pipeline.config import load_config

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)


def test_the_example_runs_and_declares_the_dot() -> None:
    (code,) = _blocks("python")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(DOC), "exec"), {"__name__": "extending_example"})
    said = re.search(r"# raw-frame pixels \(x, y\): (.*)$", code, re.M).group(1)   # type: ignore[union-attr]
    assert out.getvalue().strip() == said == "[[69. 60.]]"


def test_the_entry_point_snippets_select_the_detector(tmp_path, monkeypatch) -> None:
    code, = _blocks("python")
    pyproject, config = (tomllib.loads(t) for t in _blocks("toml"))
    (name, target), = pyproject["project"]["entry-points"]["saa.detectors"].items()
    module, _, cls = target.partition(":")
    pkg = tmp_path / module.replace(".", "/")
    pkg.parent.mkdir(parents=True)
    (pkg.parent / "__init__.py").write_text("")
    pkg.with_suffix(".py").write_text(code)
    info = tmp_path / "mypkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mypkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[saa.detectors]\n{name} = {target}\n")
    (tmp_path / "cfg.toml").write_text(f'[detect]\ndetector = "{config["detect"]["detector"]}"\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    DETECTORS.refresh()
    try:
        cfg = load_config(tmp_path / "cfg.toml")
        with contextlib.redirect_stdout(io.StringIO()):
            pipe = Pipeline(cfg, Camera.from_hfov(51.0, 32, 24))
        assert type(pipe.detector).__name__ == cls and pipe.detector.threshold == 3.0
        assert np.isfinite(pipe.detector.candidates(_out())[1]).all()
    finally:
        DETECTORS.refresh()


def _out():
    from saa.tbd.base import TBDOutput

    return TBDOutput(4.0, np.full((24, 32), 1 / 768, np.float32), (3.0, 5.0))
