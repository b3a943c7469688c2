"""saa.io.decode: a file source's frames decoded in a worker process, as the source gives them."""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.errors import InputError
from saa.io.decode import DecodedAhead, chosen, decode_cost_ms, decoded_ahead, decodes_ahead
from saa.io.source import open_source
from saa.pipeline.config import PipelineConfig
from saa.pipeline.forked import Forked
from saa.pipeline.pipeline import Pipeline
from saa.runner.warnlog import collecting
from _flights import dot_flight


def _flight(root: Path, n: int, shape: tuple[int, int] = (24, 32), seed: int = 3) -> Path:
    """A flight folder: ``n`` noisy PNG frames, a state log and meta.json."""
    rng = np.random.default_rng(seed)
    (root / "frames").mkdir(parents=True)
    for k in range(n):
        cv2.imwrite(str(root / "frames" / f"{k:06d}.png"), rng.integers(0, 256, shape, dtype=np.uint8))
    rows = "".join(f"{k},{k / 10},{0.01 * k},{-0.02 * k},{0.03 * k}\n" for k in range(n))
    (root / "state.csv").write_text("frame,time_s,roll_rad,pitch_rad,yaw_rad\n" + rows)
    (root / "meta.json").write_text('{"fps": 10.0}')
    return root


def _children() -> list[str]:
    return [p.name for p in mp.active_children()]


def test_frames_are_the_sources_to_the_bit(tmp_path: Path) -> None:
    d = _flight(tmp_path / "f", 9)
    want = list(open_source(d))
    got = list(decoded_ahead(open_source(d), depth=2))
    assert len(got) == len(want) == 9
    for a, b in zip(got, want):
        assert (a.index, a.time_s, a.attitude, a.name) == (b.index, b.time_s, b.attitude, b.name)
        assert a.image.dtype == np.uint8 and np.array_equal(a.image, b.image)
        assert a.image.base is None                   # its own copy, not the shared slot
    assert len({id(f.image) for f in got}) == 9 and len({f.image.ctypes.data for f in got}) == 9
    assert "saa-decode" not in _children()


def test_a_video_decodes_the_same(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / "v.mkv"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (32, 24), isColor=False)
    for _ in range(7):
        vw.write(rng.integers(0, 256, (24, 32), dtype=np.uint8))
    vw.release()
    want = [f.image for f in open_source(path)]
    got = [f.image for f in decoded_ahead(open_source(path))]
    assert len(got) == 7 and all(np.array_equal(a, b) for a, b in zip(got, want))


def test_an_error_comes_in_its_turn_after_the_frames_before_it(tmp_path: Path) -> None:
    d = _flight(tmp_path / "f", 6)
    (d / "frames" / "000003.png").write_bytes(b"not a png")
    got = []
    with pytest.raises(InputError, match=r"000003\.png: cannot decode image"):
        for f in decoded_ahead(open_source(d)):
            got.append(f.index)
    assert got == [0, 1, 2]
    assert "saa-decode" not in _children()


def test_skipped_frames_warn_once_here_and_are_counted_on_the_source(tmp_path: Path, caplog) -> None:
    d = _flight(tmp_path / "f", 6)
    (d / "frames" / "000002.png").write_bytes(b"")
    src = open_source(d, skip_bad_frames=True)
    with collecting() as warnings, caplog.at_level(logging.WARNING, logger="saa"):
        got = [f.index for f in decoded_ahead(src)]
    assert got == [0, 1, 3, 4, 5]
    assert src.skipped == ["000002.png"]
    assert warnings.count == 1 and "000002.png: cannot decode image" in warnings.messages[0]


def test_leaving_early_ends_the_worker_quietly(tmp_path: Path, capfd) -> None:
    d = _flight(tmp_path / "f", 30)
    with decoded_ahead(open_source(d), depth=3) as dec:
        it = iter(dec)
        assert [next(it).index for _ in range(4)] == [0, 1, 2, 3]
        assert "saa-decode" in _children()
    t0 = time.perf_counter()
    while "saa-decode" in _children() and time.perf_counter() - t0 < 5:
        time.sleep(0.01)
    assert "saa-decode" not in _children()
    assert "Traceback" not in capfd.readouterr().err      # the child's reply to a closed pipe


def test_a_worker_forked_beside_another_still_ends_when_its_pipe_closes() -> None:
    """The second worker's child must not hold the first one's pipe end: the first child then
    sees the end of its pipe at once (else ``_end`` waits 10 s and kills it)."""
    first = Forked(lambda m, a, o: (m, []), [], [], name="saa-first")
    second = Forked(lambda m, a, o: (m, []), [], [], name="saa-second")
    try:
        first.submit(1)
        assert first.result()[0] == 1
        t0 = time.perf_counter()
        first.__exit__(None, None, None)
        assert time.perf_counter() - t0 < 3.0
    finally:
        second.__exit__(None, None, None)


def test_only_file_sources_decode_ahead(tmp_path: Path) -> None:
    d = _flight(tmp_path / "f", 2)
    assert decodes_ahead(open_source(d))
    assert not decodes_ahead([1, 2])


def test_the_pipeline_gives_the_same_results(tmp_path: Path) -> None:
    """Pipeline.run on the frames decoded ahead (three processes) == on the source itself."""
    rng = np.random.default_rng(11)
    h, w = 256, 256
    (tmp_path / "f" / "frames").mkdir(parents=True)
    sky = (150 + 40 * np.linspace(0, 1, h)[:, None] + np.zeros((1, w))).astype(np.float32)
    for k in range(8):
        img = sky + rng.normal(0, 2, (h, w))
        img[100 + k, 60 + 2 * k] -= 30
        cv2.imwrite(str(tmp_path / "f" / "frames" / f"{k:06d}.png"), np.clip(img, 0, 255).astype(np.uint8))
    cam = Camera.from_hfov(51.0, w, h)

    def results(frames):
        p = Pipeline(PipelineConfig(), cam, threads=True)
        assert p.pipelined
        return [(r.index, r.statistic, r.detections.xy.tolist(), r.candidates.xy.tolist(),
                 r.candidates.score.tolist()) for r in p.run(frames)]

    d = tmp_path / "f"
    assert results(decoded_ahead(open_source(d))) == results(open_source(d))


# ---------------------------------------------------------------------------- the choice
def test_the_decode_cost_is_measured_and_leaves_the_source_as_it_was(tmp_path: Path, caplog) -> None:
    d = _flight(tmp_path / "f", 6)
    (d / "frames" / "000002.png").write_bytes(b"\x89PNG truncated")
    src = open_source(d, skip_bad_frames=True)
    with caplog.at_level(logging.WARNING, logger="saa"):
        cost = decode_cost_ms(src)
        assert cost is not None and 0 <= cost < 1e3
        assert src.skipped == [] and not caplog.records          # the probe's skip: not counted, not logged
        frames = [f.index for f in src]
    assert frames == [0, 1, 3, 4, 5] and src.skipped == ["000002.png"]
    assert len([r for r in caplog.records if "000002.png" in r.getMessage()]) == 1


def test_the_decode_cost_needs_two_frames_and_a_failure_is_left_to_the_run(tmp_path: Path) -> None:
    assert decode_cost_ms(open_source(_flight(tmp_path / "one", 1))) is None
    d = _flight(tmp_path / "bad", 4)
    (d / "frames" / "000001.png").write_bytes(b"\x89PNG truncated")
    src = open_source(d)
    assert decode_cost_ms(src) is None                            # frame 1 raises: swallowed here
    with pytest.raises(InputError, match="000001.png"):
        list(src)


def test_the_worker_is_chosen_from_the_least_cost_up(tmp_path: Path) -> None:
    d = _flight(tmp_path / "f", 5)
    frames, cost = chosen(open_source(d), min_ms=0.0)
    assert isinstance(frames, DecodedAhead) and cost is not None
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    src = open_source(d)
    frames, cost = chosen(src, min_ms=float("inf"))
    assert frames is src and cost is not None
    listed = [np.zeros((4, 4), np.uint8)]
    assert chosen(listed, min_ms=0.0) == (listed, None)             # type: ignore[arg-type]


# ---------------------------------------------------------------------------- in the runner
@pytest.fixture(scope="module")
def big_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flight large enough for the front ahead (256 x 256), so the runner decodes ahead."""
    return dot_flight(tmp_path_factory.mktemp("decode") / "flight", n=16, shape=(256, 256),
                      start=(120.0, 100.0))


def _tables(out: Path) -> dict[str, str]:
    """The results' CSV files without the wall-clock column (``ms``)."""
    got = {}
    for p in sorted(out.glob("*.csv")):
        rows = p.read_text().splitlines()
        col = rows[0].split(",").index("ms") if "ms" in rows[0].split(",") else None
        got[p.name] = "\n".join(",".join(c for i, c in enumerate(r.split(",")) if i != col) for r in rows)
    return got


def test_the_runner_decodes_ahead_with_the_same_results(big_flight: Path, tmp_path: Path) -> None:
    import json

    from saa.runner import job

    a = job.run(big_flight, tmp_path / "ahead", decode_ahead=True)
    info = json.loads((tmp_path / "ahead" / "run.json").read_text())
    assert info["decoding"] == "worker process" and info["frames"] == 16
    b = job.run(big_flight, tmp_path / "turn", decode_ahead=False)
    assert json.loads((tmp_path / "turn" / "run.json").read_text())["decoding"] == "in turn"
    assert a.detections == b.detections > 0
    assert _tables(tmp_path / "ahead") == _tables(tmp_path / "turn")


def test_the_runner_chooses_by_the_decode_cost(big_flight: Path, tmp_path: Path, monkeypatch) -> None:
    import json

    from saa.io import decode
    from saa.runner import job

    job.run(big_flight, tmp_path / "cheap")                 # 256 x 256 PNG: far below the least cost
    info = json.loads((tmp_path / "cheap" / "run.json").read_text())
    assert info["decoding"] == "in turn" and 0 <= info["decode_cost_ms"] < decode.DECODE_AHEAD_MIN_MS
    monkeypatch.setattr(decode, "DECODE_AHEAD_MIN_MS", 0.0)
    job.run(big_flight, tmp_path / "costly")
    info = json.loads((tmp_path / "costly" / "run.json").read_text())
    assert info["decoding"] == "worker process" and info["frames"] == 16
    assert _tables(tmp_path / "cheap") == _tables(tmp_path / "costly")


def test_a_bad_frame_is_one_line_and_exit_2(big_flight: Path, tmp_path: Path, capfd) -> None:
    import shutil

    from saa.cli import main

    bad = tmp_path / "bad"
    shutil.copytree(big_flight, bad)
    (bad / "frames" / "000009.png").write_bytes(b"\x89PNG truncated")
    assert main(["detect", str(bad), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    lines = [ln for ln in capfd.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "000009.png: cannot decode image" in lines[0], lines
    assert not (tmp_path / "out").exists()
    assert "saa-decode" not in _children() and "saa-front" not in _children()


def test_an_interrupt_commits_nothing_and_leaves_no_worker(big_flight: Path, tmp_path: Path, capfd) -> None:
    from saa.runner import job

    out = tmp_path / "out"
    job.run(big_flight, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def interrupt(frame, result) -> None:
        if frame.index == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        job.run(big_flight, out, observers=[interrupt])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert "saa-decode" not in _children() and "saa-front" not in _children()
    assert "Traceback" not in capfd.readouterr().err


def test_a_grey_video_decodes_to_one_channel_with_the_values_of_bgr_and_back(tmp_path: Path) -> None:
    """FFV1 grey (Y800) without the BGR round trip: the same values as decoding to BGR and
    converting back (VideoSource._open)."""
    rng = np.random.default_rng(8)
    path = tmp_path / "g.mkv"
    imgs = [rng.integers(0, 256, (24, 32), dtype=np.uint8) for _ in range(5)]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (32, 24), isColor=False)
    for im in imgs:
        vw.write(im)
    vw.release()
    cap = cv2.VideoCapture(str(path))
    bgr = []
    while True:
        ok, im = cap.read()
        if not ok:
            break
        assert im.ndim == 3
        bgr.append(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY))
    cap.release()
    got = [f.image for f in open_source(path)]
    assert len(got) == len(bgr) == 5
    for a, b, im in zip(got, bgr, imgs):
        assert a.shape == (24, 32) and np.array_equal(a, b) and np.array_equal(a, im)


def test_an_error_that_does_not_pickle_comes_as_its_text(tmp_path: Path) -> None:
    d = _flight(tmp_path / "f", 3)

    class Local(Exception):                          # a local class: it does not pickle
        pass

    class Failing(type(open_source(d))):
        def __iter__(self):
            yield from list(super().__iter__())[:1]
            raise Local("frame 1: the camera went away")

    got = []
    with pytest.raises(RuntimeError, match="Local: frame 1: the camera went away"):
        for f in decoded_ahead(Failing(d)):
            got.append(f.index)
    assert got == [0]
