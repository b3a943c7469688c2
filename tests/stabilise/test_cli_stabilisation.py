"""``saa stabilisation``: the residual table, its files, bad input."""

from __future__ import annotations

import json

from saa.cli import main


def test_table_and_files(tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(["stabilisation", "--frames", "6", "--source", "builtin", "--out", str(out)])
    text = capsys.readouterr().out
    assert "cloudy  prc" in text and "blue    auto" in text and "chooses imu" in text
    data = json.loads((out / "residuals.json").read_text())
    rows = {(r["sky"], r["method"]): r for r in data["rows"]}
    assert rows[("blue", "auto")]["methods"] == {"imu": 5}
    assert rows[("cloudy", "none")]["rms_px"] > rows[("cloudy", "flow")]["rms_px"]
    assert (out / "residuals.csv").read_text().startswith("sky,method,rms_px")
    assert rc in (0, 1) and rc == (0 if all(r["passed"] is not False for r in data["rows"]) else 1)


def test_bad_frames_is_one_line_exit_2(capsys):
    assert main(["stabilisation", "--frames", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--frames" in err[0]
