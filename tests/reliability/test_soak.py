"""``saa soak`` on a few frames: the command runs, samples memory and checks every value."""

from __future__ import annotations

import json
from pathlib import Path

from saa.cli import main


def test_soak_short(tmp_path: Path, capsys) -> None:
    out = tmp_path / "soak"
    assert main(["soak", "--out", str(out), "--frames", "40", "--size", "64x48", "--sample-every", "10",
                 "--quiet"]) == 0
    r = json.loads((out / "soak.json").read_text())
    assert r["passed"] and r["frames"] == 40 and r["non_finite_frames"] == 0
    assert [s["frame"] for s in r["samples"]][:5] == [1, 10, 20, 30, 40]
    assert all(s["rss_mib"] > 0 for s in r["samples"])
    assert json.loads((out / "run.json").read_text())["frames"] == 40
    assert "passed" in capsys.readouterr().out
