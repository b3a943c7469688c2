"""``saa simulate``: a flight folder on success; one line and exit 2 on bad input, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from saa.cli import main
from saa.io.flight import Truth


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("head-on", "converging-45", "converging-90", "overtaking", "crossing", "two-intruders", "no-intruder"):
        assert name in out


def test_writes_a_flight(tmp_path: Path) -> None:
    out = tmp_path / "flight"
    rc = main(["simulate", "--scenario", "crossing", "--seed", "2", "--snr", "4", "--clouds", "0.2",
               "--jitter", "0.5", "--lens", "wide51", "--duration", "0.4", "--fps", "10", "--size", "320x240",
               "--imu-noise", "0.01", "--imu-offset", "0.02", "--out", str(out)])
    assert rc == 0
    truth = Truth.read(out)
    assert len(truth) == 4 and truth.column("snr")[0] == pytest.approx(4.0, rel=1e-4)
    assert len(list((out / "frames").iterdir())) == 4


@pytest.mark.parametrize("argv,msg", [
    (["--scenario", "nope"], "unknown name 'nope'"),
    (["--clouds", "2"], "scenario.clouds: must be in [0, 1], got 2.0"),
    (["--size", "big"], "--size: expected WxH"),
    (["--snr", "-1"], "scenario.snr"),
    (["--fps", "0"], "scenario.fps"),
    (["--seed", "abc"], "invalid int value"),
    (["--seed", "-3"], "seed: must be"),
    (["--imu-offset", "5"], "scenario.imu_offset_s"),
    (["--lens", "fisheye"], "invalid choice"),
])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], msg: str) -> None:
    out = tmp_path / "f"
    try:
        rc = main(["simulate", *argv, "--out", str(out)])
    except SystemExit as exc:  # argparse errors
        rc = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and msg in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_missing_out(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "head-on"]) == 2
    assert "--out" in capsys.readouterr().err
