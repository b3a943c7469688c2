"""The registries of filters and detectors, and plug-ins found through real entry points
(a distribution's ``.dist-info`` written to a temporary folder on ``sys.path``)."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.errors import ConfigError
from saa.core.frame import Frame
from saa.core.registry import Registry, Spec
from saa.detect.base import DETECTORS
from saa.detect.detector import Detector
from saa.pipeline import Pipeline, PipelineConfig
from saa.pipeline.config import load_config
from saa.tbd import FILTERS, TBDConfig, make_filter

PLUGIN = '''
import numpy as np
from saa.core.types import Detections
from saa.tbd.bank import HMMFilterBank


class EveryFrame:
    """Declares the posterior's peak on every frame."""

    def __init__(self, cfg, *, filter):
        self.cfg, self.threshold, self.filter = cfg, -1e9, filter

    def candidates(self, out, k=None):
        return np.array([out.location_xy]), np.array([out.statistic])

    def step(self, out, image=None):
        return Detections(*self.candidates(out), out.statistic)

    def reset(self):
        pass


class Bank2(HMMFilterBank):
    default_threshold = 2.5
'''


def install(root: Path, dist: str, entry_points: str, module: str = "", source: str = "") -> None:
    """Write a minimal installed distribution ``dist`` into ``root`` (on ``sys.path``)."""
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    if module:
        (root / f"{module}.py").write_text(source)


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A folder on ``sys.path`` for distributions; the registries read it afresh."""
    monkeypatch.syspath_prepend(str(tmp_path))
    for r in (FILTERS, DETECTORS):
        r.refresh()
    yield tmp_path
    for r in (FILTERS, DETECTORS):
        r.refresh()


def test_builtin_names_thresholds_and_chains():
    assert FILTERS.names()[:4] == ("hmm", "viterbi", "bank", "local")
    assert [FILTERS.get(n).clutter_front_end for n in ("hmm", "viterbi", "bank", "local")] == [False] * 3 + [True]
    assert type(make_filter(TBDConfig(filter="viterbi"), (8, 8))).__name__ == "ViterbiFilter"
    assert DETECTORS.load("peaks") is Detector
    with pytest.raises(ConfigError, match=r"^filter: must be one of hmm\|viterbi\|bank\|local, got 'kalman'"):
        TBDConfig(filter="kalman")


def test_builtin_names_never_read_the_entry_points(monkeypatch):
    def boom(**kw):
        raise AssertionError("entry points read")

    monkeypatch.setattr(importlib.metadata, "entry_points", boom)
    r = Registry("saa.test", "thing", [Spec("a", "math:sqrt")])
    assert "a" in r and r.load("a")(9.0) == 3.0
    TBDConfig(filter="bank")
    Detector(filter="local")


def test_a_plugin_detector_and_filter_through_entry_points(site):
    install(site, "saa-plugin-demo", "[saa.detectors]\nevery = saa_plugin_demo:EveryFrame\n\n"
            "[saa.filters]\nbank2 = saa_plugin_demo:Bank2\n", "saa_plugin_demo", PLUGIN)
    assert "every" in DETECTORS.names() and "bank2" in FILTERS.names()
    spec = FILTERS.get("bank2")
    assert spec.threshold == 2.5 and not spec.clutter_front_end and "saa-plugin-demo" in spec.plugin
    assert Detector(filter="bank2").threshold == 2.5
    cfg_file = site / "cfg.toml"
    cfg_file.write_text('[tbd]\nfilter = "bank2"\n\n[detect]\ndetector = "every"\nconfirm_frames = 1\n')
    cfg = load_config(cfg_file).with_filter("bank2")
    pipe = Pipeline(cfg, Camera.from_hfov(51.0, 32, 24))
    assert type(pipe.detector).__name__ == "EveryFrame" and pipe.detector.filter == "bank2"
    r = pipe.step(Frame(0, 0.0, np.full((24, 32), 120, np.uint8)))
    assert type(pipe.tbd).__name__ == "Bank2" and len(r.detections) == 1


def test_a_broken_plugin_is_an_error_naming_it(site):
    install(site, "saa-broken", "[saa.detectors]\nbroken = saa_broken:Nope\n", "saa_broken",
            "raise ImportError('needs libfoo')\n")
    TBDConfig(filter="bank")                                  # built-ins still work
    with pytest.raises(ConfigError, match=r"plug-in 'broken' of saa-broken \(saa.detectors\): "
                                          r"cannot load 'saa_broken:Nope' \(ImportError: needs libfoo\)"):
        Pipeline(PipelineConfig().with_stage("detect", detector="broken"), Camera.from_hfov(51.0, 32, 24))


def test_a_plugin_may_not_take_a_builtin_name(site):
    install(site, "saa-rogue", "[saa.filters]\nbank = os:getcwd\n")
    assert FILTERS.get("bank").target == "saa.tbd.bank:HMMFilterBank"    # built-in first
    with pytest.raises(ConfigError, match=r"plug-in 'bank' of saa-rogue \(saa.filters\): the name of a built-in filter"):
        FILTERS.names()


def test_unknown_names_list_what_is_known(site):
    install(site, "saa-plugin-demo", "[saa.detectors]\nevery = saa_plugin_demo:EveryFrame\n",
            "saa_plugin_demo", PLUGIN)
    with pytest.raises(ConfigError, match=r"detect.detector: must be one of peaks\|every, got 'nope'"):
        PipelineConfig().with_stage("detect", detector="nope")
