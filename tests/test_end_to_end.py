"""End to end: a short simulated flight through ``saa run``; every output checked against truth."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from saa.cli import main
from saa.io.flight import Truth
from saa.sim import make_scenario, write_flight


def _rows(p: Path) -> list[dict[str, str]]:
    with open(p, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # clear sky, head-on from 14 s before the collision (range 700 m -> 300 m, the image grows),
    # physical contrast, small frames to keep the test quick
    scn = make_scenario("head-on", width=320, height=240, duration_s=8.0, tcpa_s=14.0, clouds=0.0, jitter_px=0.3)
    return write_flight(scn, tmp_path_factory.mktemp("e2e") / "flight", seed=3)


@pytest.fixture(scope="module")
def results(flight: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("e2e") / "out"
    assert main(["run", str(flight), "--out", str(out), "--quiet", "--video", "high"]) == 0
    return out


def test_all_outputs_written(results: Path) -> None:
    for name in ("detections.csv", "candidates.csv", "frames.csv", "tracks.csv", "alerts.csv", "commands.csv",
                 "run.json", "config.toml", "annotated.mp4", "report.png", "report.html"):
        assert (results / name).is_file(), name
    run = json.loads((results / "run.json").read_text())
    assert run["frames"] == 120
    assert set(run["timings"]) >= {"stabilise", "enhance", "tbd", "detect", "track", "total"}


def test_detections_match_truth(flight: Path, results: Path) -> None:
    truth = Truth.read(flight)
    det = _rows(results / "detections.csv")
    assert len(det) > 80, "the target in clear sky should be declared in most frames"
    errs = []
    for r in det:
        m = truth.frame == int(r["frame"])
        errs.append(math.hypot(float(r["x"]) - truth.x[m][0], float(r["y"]) - truth.y[m][0]))
    errs_a = np.array(errs)
    assert np.median(errs_a) < 1.0, "positions are reported in raw-frame pixels"
    # the default tile-local chain also declares, now and then, a tile next to a strong
    # resolved target (a known shortfall, docs/clutter.md); most declarations are on it
    assert np.mean(errs_a < 3.0) > 0.85


def test_tracks_angles_match_truth(flight: Path, results: Path) -> None:
    truth = Truth.read(flight)
    tracks = [r for r in _rows(results / "tracks.csv") if r["status"] == "confirmed"]
    assert tracks
    ids = {r["track_id"] for r in tracks}
    assert len(ids) == 1, f"one target, one confirmed track id; got {ids}"
    db = []
    for r in tracks:
        m = truth.frame == int(r["frame"])
        db.append(float(r["bearing_deg"]) - truth.extra["bearing_deg"][m][0])
        assert abs(float(r["elevation_deg"]) - truth.extra["elevation_deg"][m][0]) < 0.3
    assert np.sqrt(np.mean(np.square(db))) < 0.15  # ~3 px at 320 px over 51 deg


def test_collision_course_is_warned_and_avoided(results: Path) -> None:
    alerts = _rows(results / "alerts.csv")
    assert any(a["level"] == "warning" for a in alerts), "a head-on collision course must be warned"
    cmds = [c for c in _rows(results / "commands.csv") if c["active"] == "1"]
    assert cmds, "a warning must lead to an avoidance command"
    assert all(abs(float(c["heading_cmd_deg"])) <= 90 for c in cmds)
