"""The flight recorder: lossless, a valid SOURCE, the same results to the bit, kill-safe."""

import json
import os
import signal
import subprocess
import sys
import time
import csv
from pathlib import Path

import numpy as np
import pytest

from saa.cli import main
from saa.core.errors import InputError
from saa.core.frame import Attitude, Frame
from saa.io.source import RecordingSource, open_source
from saa.onboard.recorder import FlightRecorder

RESULTS = ("detections.csv", "candidates.csv", "tracks.csv", "alerts.csv", "commands.csv")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "fl"
    assert main(["simulate", "--out", str(out), "--size", "320x240", "--duration", "3", "--seed", "3",
                 "--snr", "5"]) == 0
    return out


def _rows(path: Path, drop_ms: bool = False) -> list[str]:
    """The CSV's lines; ``drop_ms``: without the ``ms`` column (wall-clock time)."""
    lines = path.read_text().splitlines()
    if not drop_ms:
        return lines
    rows = list(csv.reader(lines))
    i = rows[0].index("ms")
    return [",".join(r[:i] + r[i + 1:]) for r in rows]


def test_run_on_a_recording_gives_the_live_results_to_the_bit(flight, tmp_path, capsys):
    rc = main(["run", str(flight), "--out", str(tmp_path / "live"), "--record", str(tmp_path / "rec"),
               "--video", "none", "--no-report", "--quiet"])
    assert rc == 0
    assert "recorder: 45 frames, 0 dropped" in capsys.readouterr().out
    assert isinstance(open_source(tmp_path / "rec"), RecordingSource)
    assert main(["run", str(tmp_path / "rec"), "--out", str(tmp_path / "replay"), "--video", "none",
                 "--no-report", "--quiet"]) == 0
    live, replay = tmp_path / "live", tmp_path / "replay"
    assert len(_rows(live / "tracks.csv")) > 1 and len(_rows(live / "detections.csv")) > 1
    for name in RESULTS:
        assert _rows(live / name) == _rows(replay / name), name
    assert _rows(live / "frames.csv", True) == _rows(replay / "frames.csv", True)   # all but the ms column
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["recorder"]["frames"] == 45 and meta["recorder"]["dropped"] == 0 and meta["recorder"]["complete"]
    assert meta["recorder"]["state_log"] is True and meta["camera"] == json.loads((flight / "meta.json").read_text())["camera"]


@pytest.mark.parametrize("codec", ["png", "ffv1"])
def test_record_is_lossless_and_keeps_index_time_and_attitude(flight, tmp_path, capsys, codec):
    assert main(["record", str(flight), "--out", str(tmp_path / "rec"), "--codec", codec]) == 0
    assert "recorded 45 frames" in capsys.readouterr().out
    a, b = list(open_source(flight)), list(open_source(tmp_path / "rec"))
    assert len(a) == len(b) == 45
    for fa, fb in zip(a, b):
        assert fa.index == fb.index and fa.time_s == fb.time_s and fa.attitude == fb.attitude
        np.testing.assert_array_equal(fa.image, fb.image)
    seg = tmp_path / "rec" / "video" / "000000"
    assert (seg / "000000.png").is_file() if codec == "png" else seg.with_suffix(".mkv").is_file()
    assert json.loads((tmp_path / "rec" / "meta.json").read_text())["recorder"]["codec"] == codec.upper()


def test_a_png_segment_reads_up_to_its_first_missing_or_broken_frame(tmp_path):
    rng = np.random.default_rng(4)
    rec = FlightRecorder(tmp_path / "r", (64, 48), 10.0, segment_frames=4, block=True)
    for k in range(10):
        rec(Frame(k, k / 10, rng.integers(0, 256, (48, 64), dtype=np.uint8)))
    rec.close()
    assert sorted(p.name for p in (tmp_path / "r" / "video").iterdir()) == [
        "000000", "000000.csv", "000001", "000001.csv", "000002", "000002.csv"]
    assert [f.index for f in open_source(tmp_path / "r")] == list(range(10))
    png = tmp_path / "r" / "video" / "000001" / "000002.png"
    png.write_bytes(png.read_bytes()[:100])              # a frame cut short: the recording ends before it
    assert [f.index for f in open_source(tmp_path / "r")] == [0, 1, 2, 3, 4, 5]
    png.unlink()
    assert [f.index for f in open_source(tmp_path / "r")] == [0, 1, 2, 3, 4, 5]


def test_an_unknown_codec_is_refused(tmp_path):
    with pytest.raises(ValueError, match="codec"):
        FlightRecorder(tmp_path / "r", (64, 48), 10.0, codec="h264")


@pytest.mark.parametrize("codec", ["png", "ffv1"])
def test_frames_without_attitude_and_link_columns(tmp_path, codec):
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (48, 64), dtype=np.uint8) for _ in range(6)]
    rec = FlightRecorder(tmp_path / "r", (64, 48), 10.0, {"hfov_deg": 40.0}, codec=codec,
                         extras=lambda f: {"lat_deg": 56.0 + f.index * 1e-7, "utc_s": 1.7e9 + f.index / 3})
    for k, img in enumerate(imgs):
        att = Attitude(0.1 * k, -0.2, 3.1 - k / 7) if k % 2 else None
        rec(Frame(k * 2, k / 3, img, att))
    assert rec.close()["frames"] == 6
    frames = list(open_source(tmp_path / "r"))
    assert [f.index for f in frames] == [0, 2, 4, 6, 8, 10] and [f.time_s for f in frames] == [k / 3 for k in range(6)]
    assert [f.attitude is None for f in frames] == [True, False] * 3
    assert frames[3].attitude == Attitude(0.1 * 3, -0.2, 3.1 - 3 / 7)
    src = open_source(tmp_path / "r")
    assert src.state is None and src.attitude_log.extra["lat_deg"][1] == 56.0 + 6e-7
    for f, img in zip(frames, imgs):
        np.testing.assert_array_equal(f.image, img)


def test_full_disk_stops_the_recording_with_one_warning(tmp_path, capsys):
    img = np.full((48, 64), 100, np.uint8)
    rec = FlightRecorder(tmp_path / "r", (64, 48), 15.0, block=True)
    for k in range(20):
        rec(Frame(k, k / 15, img))
    t_end = time.monotonic() + 10
    while rec.frames < 20 and time.monotonic() < t_end:
        time.sleep(0.01)
    rec.min_free_bytes = 1 << 62                    # the next free-space check (frame 32) finds the disk full
    for k in range(20, 40):
        rec(Frame(k, k / 15, img))
    fig = rec.close()
    err = capsys.readouterr().err
    assert fig["frames"] == 32 and not fig["complete"] and "No space left on device" in fig["fault"]
    assert err.count("warning: recorder") == 1 and "processing goes on" in err
    assert len(list(open_source(tmp_path / "r"))) == 32


def test_recorder_never_overwrites_and_bad_sources_exit_2(flight, tmp_path, capsys):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("keep")
    with pytest.raises(InputError, match="not an empty folder"):
        FlightRecorder(tmp_path / "busy", (64, 48), 15.0)
    assert main(["record", str(flight), "--out", str(tmp_path / "busy")]) == 2
    assert main(["record", str(tmp_path / "nope"), "--out", str(tmp_path / "r2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("saa record: ") for line in err)
    assert (tmp_path / "busy" / "x").read_text() == "keep"


def _index_rows(rec: Path) -> int:
    return sum(p.read_text().count("\n") - 1 for p in (rec / "video").glob("*.csv"))


def test_a_killed_recording_reads_up_to_its_last_complete_frame(tmp_path):
    src = tmp_path / "fl"
    assert main(["simulate", "--out", str(src), "--size", "320x240", "--duration", "10", "--seed", "1",
                 "--snr", "5"]) == 0
    out = tmp_path / "rec"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-m", "saa", "record", str(src), "--out", str(out), "--realtime"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and _index_rows(out) <= 100:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    rows = _index_rows(out)
    assert 100 < rows < 150
    got = list(open_source(out))
    orig = list(open_source(src))
    assert 64 <= len(got) <= rows                  # the first segment at least is complete
    for f in got:
        np.testing.assert_array_equal(f.image, orig[f.index].image)
        assert f.attitude == orig[f.index].attitude
