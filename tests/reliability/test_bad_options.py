"""Bad options and unreachable places, checked before any work: exit 2, one line naming the
option or file, and no output folder or file left behind."""

from __future__ import annotations

import json
import shutil
import socket
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from saa.cli import main
from _errors import one_line
from _flights import dot_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dot_flight(tmp_path_factory.mktemp("opts") / "flight", n=8, shape=(48, 64))


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


FAST = ["closedloop", "--model", "cor", "--fidelity", "fast", "--n", "3", "--no-plots"]


@pytest.mark.parametrize("extra, needle", [
    (["--seed", "-1"], "--seed"),
    (["--hmd-max-ft", "-1"], "--hmd-max-ft"),
    (["--vmd-max-ft", "nan"], "--vmd-max-ft"),
    (["--chunk", "-2"], "--chunk"),
    (["--compare", "nowhere"], "table.csv"),
    (["--scheduler", "tcp://127.0.0.1:PORT"], "no Dask scheduler answers"),
    (["--scheduler", "tcp://127.0.0.1"], "tcp://HOST:PORT"),
])
def test_closedloop_model_options_fail_before_the_folder(tmp_path, capsys, extra, needle) -> None:
    extra = [a.replace("PORT", str(_closed_port())) for a in extra]
    out = tmp_path / "c"
    assert main([*FAST, "--out", str(out), *extra]) == 2
    one_line(capsys, "closedloop", needle)
    assert not out.exists()


def test_closedloop_sets_seed(tmp_path, capsys) -> None:
    assert main(["closedloop", "--set", "crossing", "--n", "1", "--seed", "-3", "--out", str(tmp_path / "c")]) == 2
    one_line(capsys, "closedloop", "--seed")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("extra, needle", [
    (["--workers", "0"], "--workers"),
    (["--seed", "-1"], "--seed"),
    (["--scheduler", "tcp://127.0.0.1:PORT"], "no Dask scheduler answers"),
    (["--out", "NODIR/s.json"], "no folder"),
])
def test_sensor_model_options(tmp_path, capsys, extra, needle) -> None:
    extra = [a.replace("PORT", str(_closed_port())).replace("NODIR", str(tmp_path / "nodir")) for a in extra]
    args = ["sensor-model", "--n", "2", "--out", str(tmp_path / "s.json"), *extra]
    assert main(args) == 2
    one_line(capsys, "sensor-model", needle)
    assert list(tmp_path.iterdir()) == []


def test_bench_json_folder_refused_before_the_bench(tmp_path, capsys) -> None:
    (tmp_path / "d").mkdir()
    assert main(["bench", "--only", "core", "--json", str(tmp_path / "d")]) == 2
    err = one_line(capsys, "bench", "is a folder")
    assert "partial" not in err
    assert list((tmp_path / "d").iterdir()) == []


@pytest.mark.parametrize("truth, needle", [("missing.csv", "no truth file"), ("bad.csv", "missing column")])
def test_run_truth_checked_first(flight, tmp_path, capsys, truth, needle) -> None:
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    out = tmp_path / "o"
    assert main(["run", str(flight), "--out", str(out), "--quiet", "--video", "none",
                 "--truth", str(tmp_path / truth)]) == 2
    one_line(capsys, "run", needle)
    assert not out.exists()


def test_detect_has_no_truth_option(flight, tmp_path, capsys) -> None:
    """detect writes no report, so a truth it would ignore is refused by the parser."""
    with pytest.raises(SystemExit) as e:
        main(["detect", str(flight), "--out", str(tmp_path / "o"), "--truth", str(flight)])
    assert e.value.code == 2
    assert "--truth" in capsys.readouterr().err


def test_meta_size_of_another_recording(flight, tmp_path, capsys) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    meta = json.loads((f / "meta.json").read_text())
    meta.update(width=640, height=480)
    (f / "meta.json").write_text(json.dumps(meta))
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", "meta.json", "width: 640", "64x48")
    assert not (tmp_path / "o").exists()


def test_unreachable_stream(tmp_path, capsys) -> None:
    url = f"rtsp://127.0.0.1:{_closed_port()}/cam"
    assert main(["detect", url, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", f"stream {url}", "cannot open")
    assert not (tmp_path / "o").exists()


def test_stream_url_is_read(tmp_path) -> None:
    """A URL is a live stream read through OpenCV's FFmpeg: a Matroska file served over loopback HTTP."""
    rec = tmp_path / "rec"
    assert main(["record", str(dot_flight(tmp_path / "f", n=6, shape=(48, 64))), "--out", str(rec),
                 "--codec", "ffv1"]) == 0
    mkv = next((rec / "video").glob("*.mkv"))
    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), partial(Quiet, directory=str(mkv.parent)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/{mkv.name}"
        out = tmp_path / "o"
        assert main(["detect", url, "--out", str(out), "--quiet"]) == 0
    finally:
        server.shutdown()
    run = json.loads((out / "run.json").read_text())
    assert run["source"] == url and run["frames"] >= 1
    # a live source: what the pipeline could not take is counted (of the 6, the first is read when
    # the stream opens, for its size)
    assert run["frames"] + run["dropped_frames"] == 5


@pytest.mark.parametrize("content, needle", [
    ("garbage,\x00\n1,2,3\n", "columns differ"),
    (None, "not an encounter index"),
])
def test_closedloop_journal_of_something_else(tmp_path, capsys, content, needle) -> None:
    from saa.sim.closedloop_model import COLUMNS

    out = tmp_path / "c"
    out.mkdir()
    text = content if content is not None else ",".join(COLUMNS) + "\n" + ",".join(["x"] * len(COLUMNS)) + "\n"
    (out / "encounters.csv").write_text(text)
    assert main([*FAST, "--out", str(out)]) == 2
    one_line(capsys, "closedloop", "encounters.csv", needle)
    assert sorted(p.name for p in out.iterdir()) == ["encounters.csv"]
    assert (out / "encounters.csv").read_text() == text


def test_closedloop_options_not_json(tmp_path, capsys) -> None:
    out = tmp_path / "c"
    out.mkdir()
    (out / "options.json").write_text("{")
    assert main([*FAST, "--out", str(out)]) == 2
    one_line(capsys, "closedloop", "options.json", "not valid JSON")
    assert sorted(p.name for p in out.iterdir()) == ["options.json"]


def test_closedloop_miss_distance_bound(tmp_path, capsys) -> None:
    assert main([*FAST, "--model", "uncor", "--hmd-max-ft", "1e12", "--out", str(tmp_path / "c")]) == 2
    one_line(capsys, "closedloop", "--hmd-max-ft", "(0, 100000]")


@pytest.mark.parametrize("args, cmd, needle", [
    (["train", "score", "--cache", "CACHE"], "train", "no extracted clips"),
    (["train", "separate", "--cache", "CACHE"], "train", "no extracted clips"),
    (["soak", "--out", "OUT", "--frames", "5", "--max-growth", "-1"], "soak", "--max-growth"),
    (["calibrate", "--snr", "-1"], "calibrate", "--snr"),
    (["calibrate", "--runs", "0"], "calibrate", "--runs"),
    (["clutter-study", "--out", "OUT", "--duration", "0", "--free-duration", "0"], "clutter-study", "both 0"),
    (["clutter-study", "--out", "OUT", "--free-duration", "-5"], "clutter-study", "--free-duration"),
])
def test_option_checked_before_work(tmp_path, capsys, args, cmd, needle) -> None:
    args = [a.replace("CACHE", str(tmp_path / "nocache")).replace("OUT", str(tmp_path / "o")) for a in args]
    assert main(args) == 2
    one_line(capsys, cmd, needle)
    assert list(tmp_path.iterdir()) == []


def test_dataset_docs_folder_refused_first(tmp_path, capsys) -> None:
    (tmp_path / "x").mkdir()
    assert main(["dataset", str(tmp_path / "nodata"), "--out", str(tmp_path / "d"), "--docs", str(tmp_path / "x")]) == 2
    one_line(capsys, "dataset", "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]


def test_calibrate_imu_keeps_an_existing_fragment(flight, tmp_path, capsys) -> None:
    frag = tmp_path / "m.toml"
    frag.write_text("mine")
    assert main(["calibrate-imu", str(flight), "--out", str(frag)]) == 2
    one_line(capsys, "calibrate-imu", "m.toml", "--force")
    assert frag.read_text() == "mine"


def test_frame_lost_from_a_flight_keeps_the_numbers(flight, tmp_path, capsys) -> None:
    """frames/000003.png gone: frame 4 stays frame 4 (its attitude row and time), and run.json
    counts the gap with a warning."""
    f = shutil.copytree(flight, tmp_path / "f")
    (f / "frames" / "000003.png").unlink()
    out = tmp_path / "o"
    assert main(["detect", str(f), "--out", str(out), "--quiet"]) == 0
    rows = (out / "frames.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [0, 1, 2, 4, 5, 6, 7]
    assert float(rows[3].split(",")[1]) == pytest.approx(4 / 15.0, abs=1e-5)
    run = json.loads((out / "run.json").read_text())
    assert run["missing_frames"] == 1 and any("000002.png" in w for w in run["warnings"])
    assert "1 frame(s) missing" in capsys.readouterr().err


def test_two_files_with_one_frame_number(flight, tmp_path, capsys) -> None:
    f = shutil.copytree(flight, tmp_path / "f")
    shutil.copy(f / "frames" / "000002.png", f / "frames" / "2.png")
    assert main(["detect", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys, "detect", "numbered as frame 2")
