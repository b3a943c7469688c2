"""Fault injection: read-only and full targets, signals at random points, broken videos, odd paths.

After every fault: exit 2 (130/143 for signals) with one line on stderr, the previous
output byte for byte as it was, no final-named partial file, and the next run into the
same place cleans the debris.
"""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from saa.cli import main
from saa.io import atomic, outdir
from _flights import dot_flight
from _media import corrupt_middle, cut, index_first, write_mp4

ROOT = Path(__file__).resolve().parents[2]
SAA = [sys.executable, "-c", "import sys; from saa.cli import main; sys.exit(main())"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _err_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def _debris(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.rglob("*") if "partial" in p.name or "saa-staging" in p.name
                  or "saa-old" in p.name)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dot_flight(tmp_path_factory.mktemp("faults") / "flight", n=20, shape=(48, 64))


@pytest.fixture
def previous(flight: Path, tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    """A results folder of an earlier run, and its bytes."""
    out = tmp_path / "out"
    assert main(["detect", str(flight), "--out", str(out), "--quiet"]) == 0
    return out, _snapshot(out)


# ---------------------------------------------------------------------------- injected faults
@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EIO])
def test_write_fault_mid_run_keeps_previous_output(flight: Path, previous, monkeypatch, capsys, err) -> None:
    out, before = previous
    capsys.readouterr()
    real = atomic.CsvSink.write
    calls = {"n": 0}

    def failing(self, row):  # the disk fills (or turns read-only) after some rows
        calls["n"] += 1
        if calls["n"] > 25:
            raise OSError(err, os.strerror(err), str(self._af.tmp))
        return real(self, row)

    monkeypatch.setattr(atomic.CsvSink, "write", failing)
    assert main(["run", str(flight), "--out", str(out), "--quiet"]) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("saa run: ") and os.strerror(err) in lines[0]
    assert _snapshot(out) == before
    assert _debris(out.parent) == []


def test_read_only_target_refused_before_work(flight: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, m, **k: False if Path(p) == ro else real_access(p, m, **k))
    assert main(["detect", str(flight), "--out", str(ro / "out"), "--quiet"]) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and "cannot write" in lines[0]
    assert list(ro.iterdir()) == []


def _try_mount(where: Path, opts: str) -> bool:
    where.mkdir(exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True)
    return r.returncode == 0


def test_real_full_and_read_only_filesystem(flight: Path, tmp_path: Path, capsys) -> None:
    """A 512 KiB tmpfs (where this machine lets root mount one; else the injected faults above)."""
    mnt = tmp_path / "mnt"
    if not _try_mount(mnt, "size=512k"):
        pytest.skip("mount not permitted here; the injected ENOSPC/EROFS tests cover the same paths")
    try:
        small = mnt / "out"
        assert main(["detect", str(flight), "--out", str(small), "--quiet", "--no-track"]) in (0, 2)
        before = _snapshot(small) if small.exists() else None
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)    # fill the disk, then free 24 KiB
        try:
            while os.write(fd, b"\0" * 4096) > 0:
                pass
        except OSError:
            pass
        finally:
            os.close(fd)
        os.truncate(mnt / "filler", max(0, (mnt / "filler").stat().st_size - 24 * 1024))
        capsys.readouterr()
        assert main(["run", str(flight), "--out", str(small), "--quiet"]) == 2
        lines = _err_lines(capsys)
        assert len(lines) == 1 and "No space left" in lines[0]
        assert (_snapshot(small) if small.exists() else None) == before
        assert _debris(mnt) == []
        (mnt / "filler").unlink()
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
        assert main(["detect", str(flight), "--out", str(mnt / "new"), "--quiet"]) == 2
        lines = _err_lines(capsys)
        assert len(lines) == 1 and ("read-only" in lines[0].lower() or "cannot write" in lines[0])
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


# ---------------------------------------------------------------------------- signals
def test_signals_at_random_points_then_rerun(tmp_path: Path) -> None:
    """SIGINT, SIGTERM and SIGKILL at random moments of ``saa run``; then a clean re-run."""
    f = dot_flight(tmp_path / "f", n=40, shape=(48, 64))
    out = tmp_path / "out"
    args = ["run", str(f), "--out", str(out), "--quiet", "--no-report"]
    cmd = [*SAA, *args]
    assert main(args) == 0
    before = _snapshot(out)
    rng = random.Random(22)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        time.sleep(rng.uniform(1.0, 2.5))          # from set-up (main() has begun) to commit
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        lines = [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]
        if p.returncode == 0:          # finished before the signal: a complete new output
            assert lines == []
            before = _snapshot(out)
            continue
        assert "Traceback" not in err.decode(errors="replace")
        if sig == signal.SIGKILL or (p.returncode == -sig and not lines):   # killed (or before main())
            assert p.returncode == -sig
        else:
            assert p.returncode in (130, 143) and len(lines) == 1, lines
        now = _snapshot(out)
        if now != before:      # the signal came after the commit: a complete new output, said so
            assert sig == signal.SIGKILL or "after committing" in lines[0], lines
            assert now.keys() == before.keys() and json.loads(now["run.json"])["frames"] == 40
            before = now
        assert _snapshot(out) == before                  # the earlier output, byte for byte
        assert not any(n.endswith(".partial") for n in os.listdir(out))
    assert main(args) == 0
    assert _debris(tmp_path) == []                       # the re-run cleaned the killed runs' debris
    assert json.loads((out / "run.json").read_text())["frames"] == 40


def test_debris_of_killed_runs_is_cleaned(flight: Path, previous, capsys) -> None:
    out, _ = previous
    dead = 2 ** 22 + 12345                              # above the kernel's pid_max default: never alive
    stale = out.with_name(f".{out.name}.{dead}.saa-staging")
    stale.mkdir()
    (stale / "detections.csv.partial").write_text("half")
    assert main(["detect", str(flight), "--out", str(out), "--quiet"]) == 0
    assert not stale.exists() and _debris(out.parent) == []


def test_output_set_aside_by_a_kill_is_restored(flight: Path, previous) -> None:
    """Killed between the two renames of a swap: the old output is put back, then replaced."""
    out, before = previous
    old = out.with_name(f".{out.name}.{2 ** 22 + 7}.saa-old")
    os.replace(out, old)
    outdir.clean_debris(out)
    assert _snapshot(out) == before and not old.exists()


# ---------------------------------------------------------------------------- videos
@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("videos")
    v = write_mp4(d / "whole.mp4", n=30)
    fs = index_first(v, d / "faststart.mp4")
    return {"whole": v, "faststart": fs,
            "faststart_cut": cut(fs, d / "faststart_cut.mp4", 0.5),
            "index_last_cut": cut(v, d / "index_last_cut.mp4", 0.5),
            "corrupt": corrupt_middle(v, d / "corrupt.mp4"),
            "faststart_corrupt": corrupt_middle(fs, d / "faststart_corrupt.mp4")}


@pytest.mark.parametrize("name", ["faststart_cut", "index_last_cut", "corrupt", "faststart_corrupt"])
def test_broken_video_is_an_error_or_counted(videos, name, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["detect", str(videos[name]), "--out", str(out), "--quiet"]) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and str(videos[name]) in lines[0]
    assert not out.exists()
    rc = main(["detect", str(videos[name]), "--out", str(out), "--quiet", "--skip-bad-frames"])
    if name == "index_last_cut":                          # no index: nothing can be decoded
        assert rc == 2
        return
    assert rc == 0
    run = json.loads((out / "run.json").read_text())
    assert run["frames"] + run["skipped_frames"] + run["missing_frames"] == run["frames_announced"] == 30
    assert run["frames"] < 30 and run["warnings"]
    warned = [ln for ln in _err_lines(capsys) if ": warning: " in ln]
    assert len(warned) == len(run["warnings"])


def test_whole_videos_read_completely(videos, tmp_path) -> None:
    for name in ("whole", "faststart"):
        out = tmp_path / name
        assert main(["detect", str(videos[name]), "--out", str(out), "--quiet"]) == 0
        run = json.loads((out / "run.json").read_text())
        assert run["frames"] == 30 and run["missing_frames"] == 0 and run["warnings"] == []


def test_no_ffmpeg_noise_before_our_line(videos, tmp_path) -> None:
    env = {k: v for k, v in ENV.items() if not k.startswith("OPENCV_")}
    r = subprocess.run([*SAA, "detect", str(videos["corrupt"]), "--out",
                        str(tmp_path / "o"), "--quiet"], env=env, capture_output=True)
    lines = [ln for ln in r.stderr.decode().splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("saa detect: "), lines


# ---------------------------------------------------------------------------- paths
def test_unusual_paths_with_video_output(flight: Path, tmp_path: Path) -> None:
    """Not UTF-8, a space, non-ASCII letters, a newline and a leading dash in one name."""
    name = "-sp ace \u00e9\u6f22".encode() + b"\xff\nx"
    base = os.fsdecode(bytes(tmp_path).rstrip(b"/") + b"/" + name)
    src = Path(base + "_flight")
    os.symlink(flight, src)
    out = Path(base + "_out")
    r = subprocess.run([*SAA, "run", str(src), "--out", str(out), "--quiet",
                        "--no-report"], env=ENV, capture_output=True)
    assert r.returncode == 0, r.stderr
    assert (out / "annotated.mkv").stat().st_size > 0
    json.loads((out / "run.json").read_text(encoding="utf-8"))


def test_unusual_path_video_source(videos, tmp_path: Path) -> None:
    src = Path(os.fsdecode(bytes(tmp_path) + b"/v\xff.mp4"))
    os.symlink(videos["whole"], src)
    assert main(["detect", str(src), "--out", str(tmp_path / "o"), "--quiet"]) == 0
