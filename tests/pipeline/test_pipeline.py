"""Pipeline contract: raw-frame coordinates, reset, determinism, re-basing the belief."""

from __future__ import annotations

import multiprocessing
import time

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.pipeline.config import PipelineConfig
from saa.pipeline.forked import available
from saa.core.frame import Frame
from saa.pipeline.pipeline import STAGES, TUNE_FRAMES, Pipeline
from saa.pipeline.stages import Stages
from saa.tbd import TBDConfig
from saa.tbd.local import LocalHMMFilter
from saa.stabilise.base import warp_to_reference
from saa.core.types import Transform


def _frames(n: int, rng: np.random.Generator, shape=(96, 128), xy=(60.0, 40.0), t0: int = 0
            ) -> list[Frame]:
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for k in range(t0, t0 + n):
        img = 150 + rng.normal(0, 2, shape) - 14 * np.exp(-((xx - xy[0]) ** 2 + (yy - xy[1]) ** 2) / (2 * 0.7 ** 2))
        out.append(Frame(k, k / 15, np.clip(np.round(img), 0, 255).astype(np.uint8)))
    return out


class ShiftStabiliser:
    """A stand-in stabiliser that reports a fixed raw -> reference translation."""

    def __init__(self, dx: float, dy: float) -> None:
        self.M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
        self.calls = 0

    def step(self, frame: Frame) -> tuple[np.ndarray, Transform]:
        self.calls += 1
        rebase = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) if self.calls == 10 else None
        return warp_to_reference(frame.image, self.M), Transform(self.M, True, 1.0, "test", rebase)

    def reset(self) -> None:
        self.calls = 0


def test_positions_are_reported_in_raw_frame_coordinates(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 128, 96)
    p = Pipeline(PipelineConfig(), cam, stages=Stages(stabiliser=ShiftStabiliser(7.0, -5.0)))
    results = [p.step(f) for f in _frames(25, rng)]
    det = [r for r in results if len(r.detections)]
    assert det, "the SNR-7 dot must be declared"
    xy = det[-1].detections.xy[0]
    assert xy == pytest.approx([60.0, 40.0], abs=0.6)  # raw, not the shifted (67, 35)
    cxy = det[-1].candidates.xy[0]
    assert cxy == pytest.approx([60.0, 40.0], abs=0.6)


class CountingFilter(LocalHMMFilter):
    """The tile-local filter, counting the re-basings it is moved by."""

    def __init__(self, cfg: TBDConfig, shape: tuple[int, int]) -> None:
        super().__init__(cfg, shape)
        self.shifts: list[np.ndarray] = []

    def shift(self, matrix_2x3: np.ndarray) -> None:
        self.shifts.append(matrix_2x3)
        super().shift(matrix_2x3)


def test_rebase_moves_the_belief_instead_of_restarting(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 128, 96)
    cfg = PipelineConfig()
    given = CountingFilter(cfg.tbd, cam.shape)
    p = Pipeline(cfg, cam, stages=Stages(stabiliser=ShiftStabiliser(0.0, 0.0), filter=given))
    plain = Pipeline(cfg, cam, stages=Stages(stabiliser=ShiftStabiliser(0.0, 0.0)))
    for f in _frames(12, rng):
        assert p.step(f).statistic == plain.step(f).statistic
    assert p.tbd is given and len(given.shifts) == 1


def test_stages_must_play_their_role() -> None:
    with pytest.raises(TypeError, match="Stages.detector: ShiftStabiliser is not a DetectorProtocol"):
        Stages(detector=ShiftStabiliser(0.0, 0.0))  # type: ignore[arg-type]


def test_reset_restores_initial_behaviour_and_is_deterministic(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 128, 96)
    frames = _frames(15, rng)
    p = Pipeline(PipelineConfig(), cam)
    a = [p.step(f) for f in frames]
    p.reset()
    b = [p.step(f) for f in frames]
    c = [Pipeline(PipelineConfig(), cam).step(f) for f in frames[:1]]
    assert [r.statistic for r in a] == [r.statistic for r in b]
    assert c[0].statistic == a[0].statistic
    assert [len(r.tracks) for r in a] == [len(r.tracks) for r in b]


def test_wrong_frame_size_is_a_clear_error() -> None:
    p = Pipeline(PipelineConfig(), Camera.from_hfov(51.0, 128, 96))
    with pytest.raises(ValueError, match="differs from the camera"):
        p.step(Frame(0, 0.0, np.zeros((10, 10), np.uint8), name="x.png"))


def test_timings_cover_every_stage(rng: np.random.Generator) -> None:
    p = Pipeline(PipelineConfig(), Camera.from_hfov(51.0, 128, 96))
    for f in _frames(3, rng):
        p.step(f)
    t = p.timings()
    assert {"stabilise", "enhance", "tbd", "detect", "track", "assess", "avoid", "total", "wall"} <= set(t)
    assert t["total"]["ms_per_frame"] > 0
    assert t["wall"]["ms_per_frame"] >= t["total"]["ms_per_frame"]   # step(): the stages in turn


def test_worker_threads_give_the_sequential_results(rng: np.random.Generator) -> None:
    """Worker threads (sky mask, row bands, second tiling) change nothing but the timing;
    ``threads="auto"`` settles on one of the two after TUNE_FRAMES frames."""
    cam = Camera.from_hfov(51.0, 320, 256)
    frames = _frames(TUNE_FRAMES + 3, rng, shape=(256, 320), xy=(150.0, 60.0))
    for f in frames:                                   # textured ground below row 200: a real mask
        f.image[200:] = rng.integers(0, 120, (56, 320), dtype=np.uint8)
    seq = Pipeline(PipelineConfig(), cam, threads=False)
    par = Pipeline(PipelineConfig(), cam, threads=True)
    auto = Pipeline(PipelineConfig(), cam)
    assert par.threads_on and not seq.threads_on and not auto.threads_on
    modes = []
    for f in frames:
        a, b, c = seq.step(f), par.step(f), auto.step(f)
        modes.append(auto.threads_on)
        for r in (b, c):
            assert r.statistic == a.statistic and r.sky_fraction == a.sky_fraction < 0.85
            np.testing.assert_array_equal(r.detections.xy, a.detections.xy)
            np.testing.assert_array_equal(r.candidates.score, a.candidates.score)
    n = TUNE_FRAMES - 2                                                   # the trial frames
    assert modes[1:TUNE_FRAMES - 1] == [True, True, False, False] * (n // 4)
    assert auto._tune is None and len(set(modes[TUNE_FRAMES - 1:])) == 1  # then one mode stays
    assert {"skymask", "enhance"} <= set(par.timings())
    assert par.tbd.parallel and not seq.tbd.parallel    # type: ignore[union-attr]
    assert par.enhancer.parallel and not seq.enhancer.parallel
    with pytest.raises(ValueError, match="threads"):
        Pipeline(PipelineConfig(), cam, threads="yes")  # type: ignore[arg-type]


def _key(r) -> tuple:
    return (r.index, r.statistic, r.detections.xy.tolist(), r.candidates.score.tolist(),
            [(t.track_id, tuple(t.xy), t.status) for t in r.tracks], repr(r.command), r.sky_fraction)


def test_iterate_runs_the_front_ahead_with_the_step_results(rng: np.random.Generator) -> None:
    """``run`` / ``iterate`` start frame k + 1's front stages on a worker while frame k's back
    stages run: the same results, in order, as ``step`` frame by frame (a rebase included)."""
    cam = Camera.from_hfov(51.0, 320, 256)
    frames = _frames(24, rng, shape=(256, 320), xy=(150.0, 60.0))
    for f in frames:
        f.image[200:] = rng.integers(0, 120, (56, 320), dtype=np.uint8)
    seq = Pipeline(PipelineConfig(), cam, threads=False, stages=Stages(stabiliser=ShiftStabiliser(2.0, -1.0)))
    want = [_key(seq.step(f)) for f in frames]
    more = _frames(4, rng, shape=(256, 320), xy=(150.0, 60.0), t0=len(frames))
    want_more = [_key(seq.step(f)) for f in more]
    runs = [(True, "thread", 1), ("auto", "auto", 2)]
    if available():
        runs += [(True, "process", 1), (True, "process", 2)]
    for threads, ahead, lookahead in runs:
        p = Pipeline(PipelineConfig(), cam, threads=threads, ahead=ahead,
                     stages=Stages(stabiliser=ShiftStabiliser(2.0, -1.0)))
        before = p.threads_on
        got = []
        for frame, r in p.iterate(frames, lookahead=lookahead):
            assert frame.index == r.index
            # ahead from the first frame, every stage's own threads off meanwhile
            assert p.pipelined and not p.threads_on and not p.tbd.parallel  # type: ignore[union-attr]
            got.append(_key(r))
        assert got == want
        tim = p.timings()
        assert p.frames == len(frames) and tim["tbd"]["ms_per_frame"] > 0
        # wall: waiting for the front + the back, at most front + back (= total) but for the
        # worker's scheduling delays on a loaded machine
        assert 0 < tim["wall"]["ms_per_frame"] <= tim["total"]["ms_per_frame"] * 2
        assert p.threads_on is before                       # restored afterwards
        assert threads != "auto" or p._tune is not None     # the step() trial did not run
        # the front stages' state is the one they reached (in the worker process too):
        # step() goes on from there
        assert [_key(p.step(f)) for f in more] == want_more, (ahead, lookahead)
        assert not multiprocessing.active_children()        # no worker process left
    off = Pipeline(PipelineConfig(), cam, threads=False, stages=Stages(stabiliser=ShiftStabiliser(2.0, -1.0)))
    assert not off.pipelined and [_key(r) for r in off.run(frames[:5])] == want[:5]
    p = Pipeline(PipelineConfig(), cam, threads=True, stages=Stages(stabiliser=ShiftStabiliser(2.0, -1.0)))
    assert p.pipelined and [_key(r) for r in p.run(frames[:5])] == want[:5]
    assert not Pipeline(PipelineConfig(), Camera.from_hfov(51.0, 128, 96), threads=True).pipelined


def test_iterate_chapter_chain_keeps_the_sky_mask_in_the_front(rng: np.random.Generator) -> None:
    """Without the clutter front end the sky mask stays with the front stages (in the worker
    process): the same results as step(), and its state comes back with them."""
    from saa.enhance.clutter import ClutterConfig

    cam = Camera.from_hfov(51.0, 320, 256)
    frames = _frames(14, rng, shape=(256, 320), xy=(150.0, 60.0))
    for f in frames:
        f.image[200:] = rng.integers(0, 120, (56, 320), dtype=np.uint8)
    cfg = (PipelineConfig().with_stage("tbd", filter="bank")
           .with_stage("enhance", clutter=ClutterConfig(enabled=False)))
    seq = Pipeline(cfg, cam, threads=False)
    want = [_key(seq.step(f)) for f in frames]
    for ahead in ("thread", "process") if available() else ("thread",):
        p = Pipeline(cfg, cam, threads=True, ahead=ahead)
        assert not p.mask_in_back
        assert [_key(r) for r in p.run(frames[:10])] == want[:10]
        assert [_key(p.step(f)) for f in frames[10:]] == want[10:]
    assert Pipeline(PipelineConfig(), cam).mask_in_back


def test_iterate_raises_a_frame_error_in_its_turn(rng: np.random.Generator) -> None:
    """A bad frame (or a source error) is raised after the frames before it were yielded,
    and stopping early leaves no front job running."""
    cam = Camera.from_hfov(51.0, 320, 256)
    frames = _frames(6, rng, shape=(256, 320))
    bad = frames[:3] + [Frame(3, 0.2, np.zeros((10, 10), np.uint8), name="bad.png")] + frames[4:]
    for ahead in ("thread", "process") if available() else ("thread",):
        for lookahead in (1, 2):
            p = Pipeline(PipelineConfig(), cam, threads=True, ahead=ahead)
            got = []
            with pytest.raises(ValueError, match="bad.png"):
                for _, r in p.iterate(bad, lookahead=lookahead):
                    got.append(r.index)
            assert got == [0, 1, 2]
            assert p.threads_on and p.tbd.parallel and not p._ahead  # type: ignore[union-attr]

            def source():
                yield from frames[:2]
                raise OSError("decode failed")

            p = Pipeline(PipelineConfig(), cam, threads=True, ahead=ahead)
            got = []
            with pytest.raises(OSError, match="decode failed"):
                for _, r in p.iterate(source(), lookahead=lookahead):
                    got.append(r.index)
            assert got == [0, 1]
            p = Pipeline(PipelineConfig(), cam, threads=True, ahead=ahead)
            it = p.iterate(frames, lookahead=lookahead)
            next(it)
            it.close()                       # stopping early: no worker process left behind
            assert not multiprocessing.active_children() and not p._ahead
    with pytest.raises(ValueError, match="lookahead"):
        next(Pipeline(PipelineConfig(), cam).iterate(frames, lookahead=3))
    with pytest.raises(ValueError, match="ahead"):
        Pipeline(PipelineConfig(), cam, ahead="gpu")
    p = Pipeline(PipelineConfig(), cam, threads=True, ahead="thread")
    calls = {"start": 0, "end": 0}
    front = p._front

    def slow_front(frame):
        calls["start"] += 1
        time.sleep(0.05)
        try:
            return front(frame)
        finally:
            calls["end"] += 1

    p._front = slow_front  # type: ignore[method-assign]
    it = p.iterate(frames)
    next(it)
    it.close()                       # the look-ahead frame's job is cancelled or waited for
    assert calls["start"] == calls["end"] >= 1


def test_every_stage_is_timed_in_data_flow_order(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 128, 96)
    for threads in (False, True):                        # True: the sky mask beside the enhancer
        p = Pipeline(PipelineConfig(), cam, threads=threads)
        for f in _frames(3, rng):
            r = p.step(f)
            assert list(r.ms) == list(STAGES) and all(v >= 0 for v in r.ms.values())
        assert set(p.timings()) == set(STAGES) | {"total", "wall"}
        assert p.timings()["total"]["ms_per_frame"] == pytest.approx(sum(p.total_ms.values()) / 3)


def test_ground_zeroing_follows_each_mask(rng: np.random.Generator) -> None:
    """``Y`` is zeroed outside each frame's sky mask: the kept sky fraction and ground serve a
    read-only mask handed out again, a new or writeable mask (changed in place) is read anew."""
    p = Pipeline(PipelineConfig(), Camera.from_hfov(51.0, 64, 48))
    Y = rng.random((48, 64)).astype(np.float32) + 0.5
    top = np.zeros((48, 64), bool)
    top[:12] = True
    top.flags.writeable = False
    for mask, frac in ((top, 0.25), (top, 0.25), (np.ones((48, 64), bool), 1.0)):
        z, sky = p._mask_ground(Y.copy(), mask)
        assert sky == frac
        np.testing.assert_array_equal(z, np.where(mask, Y, 0.0))
    live = np.ones((48, 64), bool)                  # writeable: changed in place between frames
    for rows in (48, 30, 10):
        live[rows:] = False
        z, sky = p._mask_ground(Y.copy(), live)
        assert sky == rows / 48
        np.testing.assert_array_equal(z, np.where(live, Y, 0.0))


@pytest.mark.skipif(not available(), reason="needs fork")
def test_iterate_shares_opencv_threads_between_its_processes_and_restores_them(rng: np.random.Generator) -> None:
    """With the front in a forked process each process runs OpenCV on its share of the CPUs,
    the same results as step(), and OpenCV's pool is as it was afterwards (also after an error)."""
    import cv2

    from saa.pipeline.ahead import cpus, opencv_threads_per_process

    cam = Camera.from_hfov(51.0, 320, 256)
    frames = _frames(8, rng, shape=(256, 320), xy=(150.0, 60.0))
    seq = Pipeline(PipelineConfig(), cam, threads=False)
    want = [_key(seq.step(f)) for f in frames]
    before = cv2.getNumThreads()
    p = Pipeline(PipelineConfig(), cam, threads=True, ahead="process")
    seen, got = set(), []
    for r in p.run(frames):
        seen.add(cv2.getNumThreads())
        got.append(_key(r))
    assert got == want
    assert seen == {opencv_threads_per_process(cpus())}
    assert cv2.getNumThreads() == before
    p.opencv_threads = 3                     # a chosen count instead of the share
    p.reset()
    it = p.run(frames)
    next(it)
    assert cv2.getNumThreads() == 3
    it.close()
    assert cv2.getNumThreads() == before
