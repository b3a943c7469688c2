"""Bad input and bad output places, for every command: one line naming file and field, exit 2.

And nothing that is not the command's own output is ever deleted, overwritten or mixed.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.cli import main
from _errors import one_line
from _flights import dot_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dot_flight(tmp_path_factory.mktemp("bad") / "flight", n=12, shape=(48, 64))


def _copy(flight: Path, tmp_path: Path) -> Path:
    return shutil.copytree(flight, tmp_path / "f")


def _set_meta(f: Path, **kv: object) -> None:
    meta = json.loads((f / "meta.json").read_text())
    meta.update(kv)
    (f / "meta.json").write_text(json.dumps(meta, allow_nan=True))


# ---------------------------------------------------------------------------- meta.json
CAM = {"fx": 60.0, "fy": 60.0, "cx": 31.5, "cy": 23.5}


@pytest.mark.parametrize("meta, field", [
    ({"camera": {**CAM, "dist": [float("nan"), 0, 0, 0]}}, "camera.dist[0]"),
    ({"camera": {**CAM, "width": 640, "height": 480}}, "camera.width"),
    ({"camera": CAM, "hfov_deg": 0}, "hfov_deg"),
    ({"camera": CAM, "hfov_deg": 200}, "hfov_deg"),
    ({"camera": {"fx": 60.0}}, "camera"),
    ({"fps": "15"}, "fps"),
    ({"fps": None}, "fps"),
    ({"camera": {**CAM, "fx": "60"}}, "camera.fx"),
    ({"camera": {**CAM, "cx": 500.0}}, "principal point"),
    ({"fps": 1e9}, "fps"),
])
def test_bad_meta(flight, tmp_path, capsys, meta, field) -> None:
    f = _copy(flight, tmp_path)
    _set_meta(f, **meta)
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", "meta.json", field)
    assert not (tmp_path / "o").exists()


def test_good_camera_block_used(flight, tmp_path) -> None:
    f = _copy(flight, tmp_path)
    _set_meta(f, camera={**CAM, "width": 64, "height": 48, "dist": [0.01, 0, 0, 0]})
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    cam = json.loads((tmp_path / "o" / "run.json").read_text())["camera"]
    assert cam["fx"] == 60.0 and cam["dist"][0] == 0.01


# ---------------------------------------------------------------------------- state.csv
def _state(f: Path, frames: list[int], times: list[float] | None = None) -> None:
    with open(f / "state.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad"])
        for i, k in enumerate(frames):
            w.writerow([k, (times[i] if times else k / 15.0), 0.0, 0.001 * k, 0.0])


@pytest.mark.parametrize("frames, times, needle", [
    (list(range(6)), None, "covers"),                                   # fewer rows than frames
    (list(range(12)), [k / 15 for k in range(11)] + [0.1], "time_s"),   # not monotonic
    (list(range(12)), [0.0] + [k / 15 for k in range(11)], "time_s"),   # a duplicate time
])
def test_bad_state(flight, tmp_path, capsys, frames, times, needle) -> None:
    f = _copy(flight, tmp_path)
    _state(f, frames, times)
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", "state.csv", needle)


def test_state_gap_warns_and_frames_in_it_not_stabilised(flight, tmp_path, capsys) -> None:
    f = _copy(flight, tmp_path)
    _state(f, [0, 1, 2, 3, 9, 10, 11])
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet", "--stabilise", "imu"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("saa detect: warning: ") and "state.csv" in err[0]
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["warnings"] == [err[0].removeprefix("saa detect: warning: ")]
    with open(tmp_path / "o" / "frames.csv") as fh:
        ok = {int(r["frame"]): int(r["stab_ok"]) for r in csv.DictReader(fh)}
    assert all(ok[k] == 1 for k in range(4)) and all(ok[k] == 0 for k in range(4, 9))


def test_imu_without_state_is_an_error(flight, tmp_path, capsys) -> None:
    assert main(["detect", str(flight), "--out", str(tmp_path / "o"), "--quiet", "--stabilise", "imu"]) == 2
    one_line(capsys, "detect", "--stabilise imu", "state log")


# ---------------------------------------------------------------------------- other inputs
@pytest.mark.parametrize("fps", ["1e-9", "1e9", "nan", "0"])
def test_fps_range(flight, tmp_path, capsys, fps) -> None:
    assert main(["detect", str(flight), "--out", str(tmp_path / "o"), "--quiet", "--fps", fps]) == 2
    one_line(capsys, "detect", "--fps")


@pytest.mark.parametrize("shape", [(48, 1), (1, 64)])
def test_frames_one_pixel_wide_or_high(tmp_path, capsys, shape) -> None:
    d = tmp_path / "imgs"
    d.mkdir()
    for i in range(3):
        cv2.imwrite(str(d / f"{i}.png"), np.full(shape, 100, np.uint8))
    assert main(["detect", str(d), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", "0.png", "frame size")


def test_first_frame_bad_is_skipped_too(flight, tmp_path, capsys) -> None:
    f = _copy(flight, tmp_path)
    (f / "frames" / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet", "--skip-bad-frames"]) == 0
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["frames"] == 11 and run["skipped_frames"] == 1 and len(run["warnings"]) == 1


def test_config_not_utf8(flight, tmp_path, capsys) -> None:
    c = tmp_path / "c.toml"
    c.write_bytes(b"[detect]\nthreshold = 3 # \xff\xfe\n")
    assert main(["detect", str(flight), "--out", str(tmp_path / "o"), "--quiet", "--config", str(c)]) == 2
    one_line(capsys, "detect", "c.toml", "UTF-8")


def test_internal_error_is_one_line_and_debug_shows_traceback(flight, tmp_path, capsys, monkeypatch) -> None:
    import saa.runner.job as job

    def boom(*a, **k):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(job, "_loop", boom)
    assert main(["detect", str(flight), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    one_line(capsys, "detect", "internal error", "injected", "--debug")
    assert main(["detect", str(flight), "--out", str(tmp_path / "o"), "--quiet", "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- --out
@pytest.mark.parametrize("where", ["", "file/sub", "source", "source/frames", "source_parent", "cwd", "user"])
def test_bad_out_refused_and_nothing_touched(flight, tmp_path, capsys, monkeypatch, where) -> None:
    f = _copy(flight, tmp_path)
    (tmp_path / "file").write_text("mine")
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    monkeypatch.chdir(user)
    out = {"": "", "file/sub": str(tmp_path / "file" / "sub"), "source": str(f), "source/frames": str(f / "frames"),
           "source_parent": str(tmp_path), "cwd": ".", "user": str(user)}[where]
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    for cmd in (["detect", str(f)], ["run", str(f)]):
        assert main([*cmd, "--out", out, "--quiet"]) == 2
        one_line(capsys, cmd[0])
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    assert (user / "notes.txt").read_text() == "mine" and (tmp_path / "file").read_text() == "mine"


def test_user_folder_replaced_only_with_force(flight, tmp_path, capsys) -> None:
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    assert main(["detect", str(flight), "--out", str(user), "--quiet"]) == 2
    one_line(capsys, "detect", "--force")
    assert main(["detect", str(flight), "--out", str(user), "--quiet", "--force"]) == 0
    assert not (user / "notes.txt").exists() and (user / "run.json").is_file()


def test_detect_into_run_folder_replaces_it_whole(flight, tmp_path) -> None:
    out = tmp_path / "o"
    assert main(["run", str(flight), "--out", str(out), "--quiet", "--no-report"]) == 0
    assert (out / "annotated.mkv").is_file() and (out / "commands.csv").is_file()
    assert main(["detect", str(flight), "--out", str(out), "--quiet", "--no-track"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["candidates.csv", "config.toml", "detections.csv",
                                                     "frames.csv", "run.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


# ---------------------------------------------------------------------------- simulate --out
SIM = ["simulate", "--duration", "0.4", "--size", "64x48", "--fps", "10"]


@pytest.mark.parametrize("what", ["user_folder", "file", "results", "cwd", "recording"])
def test_simulate_never_deletes_what_is_not_a_simulated_flight(flight, tmp_path, capsys, monkeypatch, what) -> None:
    target = tmp_path / "t"
    if what == "user_folder":
        target.mkdir()
        (target / "thesis.tex").write_text("mine")
    elif what == "file":
        target.write_text("mine")
    elif what == "results":
        assert main(["detect", str(flight), "--out", str(target), "--quiet"]) == 0
    elif what == "recording":       # a flight written by another saa writer (tests/_flights.py)
        shutil.copytree(flight, target)
    elif what == "cwd":
        target.mkdir()
        (target / "thesis.tex").write_text("mine")
        monkeypatch.chdir(target)
    capsys.readouterr()
    before = {str(p): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert main([*SIM, "--out", "." if what == "cwd" else str(target)]) == 2
    one_line(capsys, "simulate")
    assert {str(p): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_simulate_replaces_its_own_flight(tmp_path) -> None:
    out = tmp_path / "f"
    assert main([*SIM, "--out", str(out)]) == 0
    (out / "frames" / "extra.png").write_bytes(b"x")
    assert main([*SIM, "--out", str(out), "--seed", "1"]) == 0
    assert not (out / "frames" / "extra.png").exists()
    assert json.loads((out / "meta.json").read_text())["written_by"] == "saa simulate"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# ---------------------------------------------------------------------------- evaluate
def _truth(f: Path, rows: list[list[object]]) -> None:
    with open(f / "truth.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "target_id", "x", "y", "range_m"])
        w.writerows(rows)


@pytest.mark.parametrize("rows, needle", [
    ([[0, 0.0, 1, float("nan"), 20.0, 900.0]], "column x"),
    ([[-1, 0.0, 1, 10.0, 20.0, 900.0]], "column frame"),
    ([[12, 0.8, 1, 10.0, 20.0, 900.0]], "past the flight"),
    ([[1.5, 0.1, 1, 10.0, 20.0, 900.0]], "column frame"),
    ([[1, math.inf, 1, 10.0, 20.0, 900.0]], "column time_s"),
])
def test_evaluate_checks_truth(flight, tmp_path, capsys, rows, needle) -> None:
    out = tmp_path / "o"
    assert main(["detect", str(flight), "--out", str(out), "--quiet"]) == 0
    f = _copy(flight, tmp_path)
    _truth(f, rows)
    capsys.readouterr()
    assert main(["evaluate", str(out), "--truth", str(f), "--no-plots"]) == 2
    one_line(capsys, "evaluate", "truth.csv", needle)
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("n, shape, needle", [(8, (48, 64), "n_frames"), (12, (40, 64), "camera.height")])
def test_evaluate_refuses_another_flights_results(flight, tmp_path, capsys, n, shape, needle) -> None:
    """Results of a flight with another frame count, or another frame size."""
    other = dot_flight(tmp_path / "other", n=n, shape=shape)
    out = tmp_path / "o"
    assert main(["detect", str(other), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), "--truth", str(flight), "--no-plots"]) == 2
    one_line(capsys, "evaluate", needle)
