"""``saa detect`` / ``saa run`` end to end on tiny flights, and bad input handling."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.cli import main

from _flights import dot_flight

RESULT_FILES = ("detections.csv", "candidates.csv", "frames.csv", "tracks.csv", "alerts.csv", "run.json")


def _rows(p: Path) -> list[dict[str, str]]:
    with open(p, newline="") as fh:
        return list(csv.DictReader(fh))


def _no_results(out: Path) -> None:
    if out.exists():
        left = [p.name for p in out.iterdir()]
        assert not any(n in left for n in RESULT_FILES), left


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dot_flight(tmp_path_factory.mktemp("f") / "flight", n=30, snr=8.0)


def test_detect_finds_the_dot(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["detect", str(flight), "--out", str(out), "--quiet"]) == 0
    for name in RESULT_FILES:
        assert (out / name).is_file(), name
    det = _rows(out / "detections.csv")
    assert len(det) > 10
    last = det[-1]
    k = int(last["frame"])
    # truth of that frame: x = 80 + 0.2 k, y = 50 + 0.05 k (raw coordinates)
    assert abs(float(last["x"]) - (80 + 0.2 * k)) < 1.5
    assert abs(float(last["y"]) - (50 + 0.05 * k)) < 1.5
    run = json.loads((out / "run.json").read_text())
    assert run["frames"] == 30 and run["config"]["tbd"]["filter"] == "local"
    assert run["config"]["enhance"]["clutter"]["enabled"] is True
    assert "total" in run["timings"] and run["git_commit"]
    tracks = _rows(out / "tracks.csv")
    assert tracks and {r["status"] for r in tracks} <= {"tentative", "confirmed", "coasting"}
    assert "frames" in capsys.readouterr().out


@pytest.mark.parametrize("filt", ["hmm", "viterbi", "bank", "local"])
def test_every_filter_runs(flight: Path, tmp_path: Path, filt: str) -> None:
    out = tmp_path / filt
    assert main(["detect", str(flight), "--out", str(out), "--filter", filt, "--no-track", "--quiet"]) == 0
    assert not (out / "tracks.csv").exists()
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["tbd"]["filter"] == filt
    # the chapter's filters run on the plain morphology output, unchanged
    assert run["config"]["enhance"]["clutter"]["enabled"] is (filt == "local")


def test_run_writes_video_and_report(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", str(flight), "--out", str(out), "--quiet"]) == 0
    for name in ("commands.csv", "annotated.mkv", "report.png", "report.html", "config.toml"):
        assert (out / name).is_file(), name
    cap = cv2.VideoCapture(str(out / "annotated.mkv"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 30
    # the config written beside the results loads again
    assert main(["detect", str(flight), "--out", str(tmp_path / "again"), "--config", str(out / "config.toml"),
                 "--quiet", "--no-track"]) == 0


def test_video_input(tmp_path: Path) -> None:
    """An mp4 written by the test itself goes through ``saa detect``."""
    path = tmp_path / "clip.mp4"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (160, 120), True)
    rng = np.random.default_rng(3)
    for k in range(20):
        img = np.full((120, 160, 3), 150, np.uint8)
        img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        cv2.circle(img, (60 + k // 4, 40), 1, (60, 60, 60), -1)
        wr.write(img)
    wr.release()
    out = tmp_path / "out"
    assert main(["detect", str(path), "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["frames"] == 20 and run["fps_source"] == pytest.approx(30.0)
    # a video file gets the compressed-video profile unless a chain is asked for
    assert run["config"]["video_conditioning"] is True and run["config"]["tbd"]["filter"] == "bank"
    out3 = tmp_path / "out3"
    assert main(["detect", str(path), "--out", str(out3), "--quiet", "--filter", "local"]) == 0
    run3 = json.loads((out3 / "run.json").read_text())
    assert run3["config"]["video_conditioning"] is False and run3["config"]["tbd"]["filter"] == "local"
    # compressed real video: conditioning (polarity, block grid, noise floor) on request
    out2 = tmp_path / "out2"
    assert main(["detect", str(path), "--out", str(out2), "--quiet", "--video-conditioning"]) == 0
    run2 = json.loads((out2 / "run.json").read_text())
    assert run2["config"]["video_conditioning"] is True and run2["config"]["artefacts"]["polarity"] == "auto"
    # the config file and the command line win over the profile
    toml = tmp_path / "nogate.toml"
    toml.write_text("[declare]\nenabled = false\n")
    out4 = tmp_path / "out4"
    assert main(["detect", str(path), "--out", str(out4), "--quiet", "--profile", "video",
                 "--config", str(toml), "--threshold", "6.5"]) == 0
    c4 = json.loads((out4 / "run.json").read_text())["config"]
    assert c4["declare"]["enabled"] is False and c4["tbd"]["filter"] == "bank"
    assert c4["detect"]["threshold"] == 6.5 and c4["video_conditioning"] is True


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["detect", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "nope" in _err(capsys)
    _no_results(out)


def test_empty_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    assert main(["detect", str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 2
    assert "no frames" in _err(capsys)


def test_non_image_file(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    (f / "frames" / "000005.txt").write_text("hello")
    assert main(["detect", str(f), "--out", str(tmp_path / "out")]) == 2
    assert "000005.txt" in _err(capsys)
    _no_results(tmp_path / "out")


def test_corrupt_frame_fails_cleanly_or_is_skipped(flight: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    (f / "frames" / "000012.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "out"
    assert main(["detect", str(f), "--out", str(out), "--quiet"]) == 2
    err = _err(capsys)
    assert "000012.png" in err and "corrupt" in err
    _no_results(out)
    assert main(["detect", str(f), "--out", str(out), "--quiet", "--skip-bad-frames"]) == 0
    warned = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(warned) == 1 and warned[0].startswith("saa detect: warning: ") and "000012.png" in warned[0]
    run = json.loads((out / "run.json").read_text())
    assert run["skipped_frames"] == 1 and run["frames"] == 29
    assert len(run["warnings"]) == 1 and "000012.png" in run["warnings"][0]


def test_mixed_frame_sizes(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    cv2.imwrite(str(f / "frames" / "000020.png"), np.zeros((60, 80), np.uint8))
    assert main(["detect", str(f), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = _err(capsys)
    assert "000020.png" in err and "differs" in err
    _no_results(tmp_path / "out")


def test_failed_run_keeps_earlier_results(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["detect", str(flight), "--out", str(out), "--quiet"]) == 0
    before = (out / "detections.csv").read_bytes()
    f = shutil.copytree(flight, tmp_path / "f")
    (f / "frames" / "000003.png").write_bytes(b"")
    assert main(["detect", str(f), "--out", str(out), "--quiet"]) == 2
    assert (out / "detections.csv").read_bytes() == before
    assert not any(p.name.endswith(".partial") for p in out.iterdir())


@pytest.mark.parametrize("opt", [["--hfov", "200"], ["--fps", "0"], ["--threshold", "nan"], ["--max-frames", "0"]])
def test_out_of_range_option(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], opt: list[str]) -> None:
    assert main(["detect", str(flight), "--out", str(tmp_path / "out"), *opt]) == 2
    assert opt[0] in _err(capsys)
    _no_results(tmp_path / "out")


def test_bad_config_value(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[tbd]\nbeta = 1.5\n")
    assert main(["detect", str(flight), "--out", str(tmp_path / "out"), "--config", str(cfg)]) == 2
    err = _err(capsys)
    assert "bad.toml" in err and "tbd.beta" in err and "1.5" in err


def test_nan_in_state_log(flight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    lines = ["frame,time_s,roll_rad,pitch_rad,yaw_rad"] + [f"{k},{k / 15},0,0,0" for k in range(30)]
    lines[8] = "7,0.4667,0,nan,0"
    (f / "state.csv").write_text("\n".join(lines) + "\n")
    assert main(["detect", str(f), "--out", str(tmp_path / "out")]) == 2
    err = _err(capsys)
    assert "state.csv" in err and "line 9" in err and "pitch_rad" in err
