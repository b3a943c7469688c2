"""Pipeline configuration: TOML loading, validation naming file/key/range, round trip."""

from __future__ import annotations

from pathlib import Path

import pytest

from saa.pipeline.config import PipelineConfig, dump_toml, load_config
from saa.core.errors import ConfigError, InputError


def test_defaults_are_valid() -> None:
    cfg = load_config()
    assert cfg == PipelineConfig()
    assert cfg.tbd.filter == "local" and cfg.enhance.clutter.enabled


def test_a_partial_table_keeps_the_pipeline_defaults(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[tbd]\nbeta = 0.8\n")
    cfg = load_config(p)
    assert cfg.tbd.beta == 0.8 and cfg.tbd.filter == "local" and cfg.enhance.clutter.enabled


def test_toml_round_trip(tmp_path: Path) -> None:
    cfg = PipelineConfig().with_stage("tbd", filter="viterbi").with_stage("camera", lens="narrow17")
    p = tmp_path / "c.toml"
    p.write_text(dump_toml(cfg))
    assert load_config(p) == cfg


def test_lens_preset_sets_camera() -> None:
    cfg = load_config(overrides={"camera": {"lens": "narrow17"}})
    cam = cfg.camera_for(None, 1024, 768)
    assert cam.hfov_deg == pytest.approx(17.0)


@pytest.mark.parametrize(
    "text, words",
    [
        ("[tbd]\nbeta = 1.5\n", ["tbd.beta", "1.5", "(0, 1)"]),
        ("[tbd]\nfilter = 'kalman'\n", ["tbd.filter", "kalman"]),
        ("[tbd]\nbogus = 1\n", ["tbd.bogus", "unknown key"]),
        ("[nonsense]\nx = 1\n", ["nonsense", "unknown key"]),
        ("[camera]\nhfov_deg = 190.0\n", ["camera.hfov_deg", "190"]),
    ],
)
def test_bad_values_name_file_key_range(tmp_path: Path, text: str, words: list[str]) -> None:
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "\n" not in msg
    for w in words:
        assert w in msg


def test_missing_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such config file"):
        load_config(tmp_path / "nope.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[tbd\nbeta=")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(p)


def test_a_key_in_the_wrong_stage_is_an_error_naming_it(tmp_path: Path) -> None:
    p = tmp_path / "old.toml"
    p.write_text("[declare]\nenabled = true\nconfirm_frames = 3\n")
    with pytest.raises(ConfigError, match=r"old.toml: declare.confirm_frames: unknown key"):
        load_config(p)


@pytest.mark.parametrize("stage,change,message", [
    ("track", {"sigma_px": -1}, "track.sigma_px: must be in (0, 100], got -1"),
    ("assess", {"up_frames": 0}, "assess.up_frames: must be in [1, 1000], got 0"),
    ("tbd", {"beta": 2.0}, "tbd.beta: must be in (0, 1), got 2.0"),
    ("detect", {"detector": "nope"}, "detect.detector: must be one of peaks"),
])
def test_with_stage_names_the_field_once(stage: str, change: dict, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        PipelineConfig().with_stage(stage, **change)
    assert str(exc.value).startswith(message)


def test_stage_defaults_agree_with_the_pipeline_defaults() -> None:
    """A stage config built alone has the filter the default pipeline runs."""
    from saa.detect.detector import Detector
    from saa.tbd import TBDConfig, make_filter

    cfg = PipelineConfig()
    assert TBDConfig().filter == cfg.tbd.filter == "local"
    assert cfg.enhance.clutter.enabled                      # the local filter's front end
    assert type(make_filter(cfg.tbd, (32, 32))).__name__ == "LocalHMMFilter"
    assert Detector().threshold == Detector(cfg.detect, filter=cfg.tbd.filter).threshold == 4.0
