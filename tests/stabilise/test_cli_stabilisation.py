"""``saa stabilisation``: the residual table, its files, bad input."""

from __future__ import annotations

import json

import pytest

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


def test_fault_study_checks_with_the_image_method_asked_for(tmp_path, capsys, monkeypatch):
    import saa.bench.stabilise as bs

    seen = []

    def fake(n_frames, seed, *, auto_image=None):
        seen.append((n_frames, seed, auto_image))
        return [{"fault": "none", "state": "verified", "warnings": [], "rms_px": 0.03, "methods": {"flow+imu": 5},
                 "reasons": {}, "frames": n_frames, "image_frames": n_frames}]

    monkeypatch.setattr(bs, "fault_study", fake)
    out = tmp_path / "f"
    assert main(["stabilisation", "--faults", "--frames", "6", "--seeds", "2", "--auto-image", "flow",
                 "--out", str(out)]) == 0
    assert seen == [(6, 0, "flow"), (6, 1, "flow")]
    assert "method auto (flow)" in capsys.readouterr().out
    assert json.loads((out / "faults.json").read_text())["auto_image"] == "flow"
    with pytest.raises(SystemExit) as e:
        main(["stabilisation", "--faults", "--frames", "6", "--auto-image", "sift"])
    assert e.value.code == 2
