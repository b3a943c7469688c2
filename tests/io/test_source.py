"""Sources, state logs and atomic flight folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.core.errors import InputError
from saa.io.atomic import AtomicFile, CsvSink
from saa.io.flight import FlightWriter, Truth
from saa.io.source import ImageFolderSource, StateLog, open_source


def test_colour_and_16_bit_frames_become_grey(tmp_path: Path) -> None:
    d = tmp_path / "imgs"
    d.mkdir()
    cv2.imwrite(str(d / "a.png"), np.dstack([np.full((6, 8), v, np.uint8) for v in (10, 100, 200)]))
    cv2.imwrite(str(d / "b.png"), np.full((6, 8), 40000, np.uint16))
    frames = list(open_source(d, fps=10))
    assert [f.image.dtype for f in frames] == [np.uint8, np.uint8]
    assert frames[0].image[0, 0] == round(0.114 * 10 + 0.587 * 100 + 0.299 * 200)
    assert frames[1].image[0, 0] == 40000 >> 8
    assert frames[1].time_s == pytest.approx(0.1)


def test_state_log_interpolates_and_unwraps(tmp_path: Path) -> None:
    p = tmp_path / "state.csv"
    p.write_text("frame,time_s,roll_rad,pitch_rad,yaw_rad\n0,0,0,0,3.1\n1,1,0.2,0.1,-3.1\n")
    s = StateLog.read(p)
    a = s.at_time(0.5)
    assert a.roll == pytest.approx(0.1) and a.pitch == pytest.approx(0.05)
    assert a.yaw == pytest.approx(np.pi, abs=1e-3)  # through +-pi, not through 0
    assert s.at_frame(1).roll == pytest.approx(0.2) and s.at_frame(5) is None


@pytest.mark.parametrize("body, words", [
    ("frame,time_s,roll_rad,pitch_rad\n0,0,0,0\n", ["missing column", "yaw_rad"]),
    ("frame,time_s,roll_rad,pitch_rad,yaw_rad\n0,0,0,x,0\n", ["line 2", "pitch_rad", "not a number"]),
    ("frame,time_s,roll_rad,pitch_rad,yaw_rad\n0,0,0,inf,0\n", ["line 2", "not a finite"]),
    ("frame,time_s,roll_rad,pitch_rad,yaw_rad\n1,0,0,0,0\n0,0,0,0,0\n", ["strictly increasing"]),
])
def test_bad_state_logs(tmp_path: Path, body: str, words: list[str]) -> None:
    p = tmp_path / "state.csv"
    p.write_text(body)
    with pytest.raises(InputError) as ei:
        StateLog.read(p)
    for w in words:
        assert w in str(ei.value)


def test_flight_writer_is_atomic(tmp_path: Path) -> None:
    out = tmp_path / "f"
    with pytest.raises(RuntimeError):
        with FlightWriter(out, meta={"fps": 5.0}, with_truth=True) as fw:
            fw.add_frame(np.zeros((4, 4), np.uint8))
            raise RuntimeError("interrupted")
    assert not out.exists() and not list(tmp_path.iterdir())
    with FlightWriter(out, meta={"fps": 5.0}, with_truth=True, truth_extra=("snr",)) as fw:
        fw.add_frame(np.zeros((4, 4), np.uint8))
        fw.add_truth([0, 0.0, 1, "", "", 900.0, 3.0])
    t = Truth.read(out)
    assert len(t) == 1 and np.isnan(t.x[0]) and np.isnan(t.y[0]) and t.extra["snr"][0] == 3.0
    src = ImageFolderSource(out)
    assert src.fps == 5.0 and src.meta["n_frames"] == 1


def test_atomic_file_and_sink_leave_nothing_on_failure(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        with AtomicFile(tmp_path / "x.txt") as f:
            f.write("half")
            raise ValueError
    with pytest.raises(ValueError):
        with CsvSink(tmp_path / "y.csv", ["a"]) as s:
            s.write([1])
            raise ValueError
    assert list(tmp_path.iterdir()) == []


def test_unknown_source_kinds(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="not a folder of frames nor a video"):
        open_source(tmp_path / "notes.txt")
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="bad.mp4"):
        open_source(tmp_path / "bad.mp4")
