"""Declaration persistence (saa.detect.persistence): k-of-n confirmation of new points, hysteresis after."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.pipeline.config import PipelineConfig
from saa.detect.persistence import Persistence
from saa.detect.declare import DeclarationGate, DeclareConfig
from saa.detect.detector import Detector, DetectorConfig
from saa.core.errors import ConfigError
from saa.core.frame import Frame
from saa.pipeline.pipeline import Pipeline
from saa.pipeline.stages import Stages
from saa.stabilise.base import warp_to_reference
from saa.tbd.base import TBDOutput
from saa.core.types import Detections, Transform


def _reference(frames: list[list[tuple[float, float]]], k: int, n: int, R: float, g: int) -> list[list[bool]]:
    """The module docstring's rule, written out with plain lists."""
    objects: list[list[float]] = []          # [x, y, last frame]
    out = []
    for t, pts in enumerate(frames):
        objects = [o for o in objects if t - o[2] <= g]
        flags = []
        for (x, y) in pts:
            if k == 1:
                flags.append(True)
                continue
            d = [((o[0] - x) ** 2 + (o[1] - y) ** 2) ** 0.5 for o in objects]
            if d and min(d) <= R:
                o = objects[d.index(min(d))]
                o[0], o[1], o[2] = x, y, t
                flags.append(True)
                continue
            seen = 1
            for s in range(max(t - n + 1, 0), t):
                if any(((qx - x) ** 2 + (qy - y) ** 2) ** 0.5 <= R for qx, qy in frames[s]):
                    seen += 1
            if seen >= k:
                objects.append([x, y, t])
            flags.append(seen >= k)
        out.append(flags)
    return out


def test_matches_the_written_out_rule_on_random_sightings() -> None:
    rng = np.random.default_rng(5)
    for trial in range(30):
        k = int(rng.integers(1, 5))
        n = k + int(rng.integers(0, 3))
        R, g = float(rng.uniform(2, 10)), int(rng.integers(0, 6))
        # a few slowly moving points seen on a random subset of frames, plus flashes
        frames = []
        tracks = rng.uniform(0, 60, (3, 2))
        for t in range(40):
            tracks += rng.normal(0, 1.5, tracks.shape)
            pts = [tuple(p) for p in tracks if rng.random() < 0.7]
            pts += [tuple(rng.uniform(0, 60, 2)) for _ in range(int(rng.integers(0, 3)))]
            frames.append(pts)
        p = Persistence(k, n, R, g)
        got = [p.step(np.array(f).reshape(-1, 2)).tolist() for f in frames]
        assert got == _reference(frames, k, n, R, g), (trial, k, n, R, g)


def test_a_flash_is_never_declared_a_flickering_target_pays_once() -> None:
    p = Persistence(2, 3, 5.0, 3)
    seen = [[(20, 20)], [(80, 10)], [(21, 20)], [], [(22, 21)], [], [], [(23, 21)]]
    flags = [p.step(np.array(f).reshape(-1, 2)).tolist() for f in seen]
    # (20,20), then again two frames later: confirmed on its second sighting in the
    # window of 3; the flash at (80,10) never; the object continues over gaps of 2 and 3 frames
    assert flags == [[False], [False], [True], [], [True], [], [], [True]]
    assert p.step(np.empty((0, 2))).tolist() == []
    for _ in range(4):
        p.step(np.empty((0, 2)))
    assert p.step([[23, 21]]).tolist() == [False]      # unseen for more than g frames: new again
    p.reset()
    assert p.step([[23, 21]]).tolist() == [False]      # reset forgets the sightings too


def test_off_and_validation() -> None:
    assert Persistence(1, 1, 0.0, 0).step([[1, 2], [3, 4]]).tolist() == [True, True]
    for bad in [(0, 1, 1.0, 1), (3, 2, 1.0, 1), (2, 3, -1.0, 1), (2, 3, 1.0, -1)]:
        with pytest.raises(ConfigError):
            Persistence(*bad)
    with pytest.raises(ConfigError, match="confirm_window_frames"):
        DetectorConfig(confirm_frames=3, confirm_window_frames=2)


class _Declares(Detector):
    """A stand-in detector stage: declares the listed points on each call, in turn."""

    def __init__(self, cfg: DetectorConfig, frames: list[list[tuple[float, float]]]) -> None:
        super().__init__(cfg, filter="local")
        self.frames, self.k = frames, 0

    def reset(self) -> None:
        super().reset()
        self.k = 0

    def step(self, out: TBDOutput, image: np.ndarray | None = None) -> Detections:
        pts = self.frames[min(self.k, len(self.frames) - 1)]
        self.k += 1
        return Detections(np.array(pts, np.float64).reshape(-1, 2), np.full(len(pts), 9.0), 9.0)


class _Shift:
    """A stand-in stabiliser: raw -> reference translation ``(dx, dy)``; re-bases on call ``at``."""

    def __init__(self, dx: float, at: int, new_dx: float) -> None:
        self.dx, self.at, self.new_dx, self.calls = dx, at, new_dx, 0

    def step(self, frame: Frame) -> tuple[np.ndarray, Transform]:
        self.calls += 1
        rebase = None
        if self.calls == self.at:           # old reference -> new reference: the new one is shifted
            rebase = np.array([[1.0, 0.0, self.new_dx - self.dx], [0.0, 1.0, 0.0]])
            self.dx = self.new_dx
        M = np.array([[1.0, 0.0, self.dx], [0.0, 1.0, 0.0]])
        return warp_to_reference(frame.image, M), Transform(M, True, 1.0, "test", rebase)

    def reset(self) -> None:
        self.calls = 0


def _pipeline(cfg: PipelineConfig, points: list[list[tuple[float, float]]],
              stabiliser: _Shift | None = None) -> Pipeline:
    return Pipeline(cfg.replace(track_enabled=False).with_stage("skymask", enabled=False),
                    Camera.from_hfov(51.0, 160, 120),
                    stages=Stages(detector=_Declares(cfg.detect, points), stabiliser=stabiliser))


def _frame(k: int) -> Frame:
    return Frame(k, k / 15, np.full((120, 160), 150, np.uint8))


def test_pipeline_declares_a_new_point_from_its_second_frame() -> None:
    """The flight default (2 of 3): a point declared on one frame only never is; a steady
    one from its second frame on; ``confirm_frames = 1`` declares everything."""
    pts = [[(40.0, 80.0)], [(40.5, 80.0), (120.0, 20.0)], [(41.0, 80.5)], [], [(41.5, 81.0)]]
    p = _pipeline(PipelineConfig(), pts)
    got = [p.step(_frame(k)).detections.xy.round(1).tolist() for k in range(5)]
    assert got == [[], [[40.5, 80.0]], [[41.0, 80.5]], [], [[41.5, 81.0]]]
    off = _pipeline(PipelineConfig().with_stage("detect", confirm_frames=1), pts)
    assert [len(off.step(_frame(k)).detections) for k in range(5)] == [1, 2, 1, 0, 1]
    p.reset()                                  # reset forgets the objects: confirm again
    p.detector.frames = pts[2:]                # type: ignore[attr-defined]
    assert len(p.step(_frame(0)).detections) == 0


def test_pipeline_maps_the_persistence_memory_when_the_reference_is_rebased() -> None:
    """A target steady in the raw frame while the stabiliser re-bases its reference (the
    declared points are reference px): seen once before the re-base, it is confirmed on the
    first frame after it, at its new reference position; reported in raw px throughout."""
    raw = (50.0, 60.0)
    pts = [[(raw[0] + 0.0, raw[1])], [(raw[0] + 20.0, raw[1])], [(raw[0] + 20.0, raw[1])]]
    p = _pipeline(PipelineConfig(), pts, _Shift(0.0, 2, 20.0))
    got = [p.step(_frame(k)).detections.xy.round(1).tolist() for k in range(3)]
    assert got == [[], [[50.0, 60.0]], [[50.0, 60.0]]]
    # without the mapping the point would be 20 px from its earlier sighting: not confirmed
    q = _pipeline(PipelineConfig(), pts, _Shift(0.0, 2, 20.0))
    q.confirm.shift = lambda M: None           # type: ignore[method-assign]
    assert [len(q.step(_frame(k)).detections) for k in range(3)] == [0, 0, 1]


def test_shift_carries_sightings_and_objects_into_the_new_reference() -> None:
    M = np.array([[1.0, 0.0, 30.0], [0.0, 1.0, -4.0]])      # old -> new reference: +30, -4 px
    p = Persistence(2, 3, 3.0, 5)
    assert p.step([[10, 10]]).tolist() == [False]
    p.shift(M)
    assert p.step([[40, 6], [10, 10]]).tolist() == [True, False]  # the sighting moved with the frame
    q = Persistence(2, 3, 3.0, 5)
    q.step([[10, 10]]), q.step([[10, 10]])
    q.shift(M)
    assert q.step([[40.5, 6]]).tolist() == [True]                 # an object continues, not confirms again


def test_gate_maps_its_structures_when_the_reference_is_rebased() -> None:
    g2 = DeclarationGate(DeclareConfig(enabled=True, suppress_px=2))
    g2._structures = [(100, 31, 5)]
    g2.rebase(np.array([[1.0, 0.0, 10.0], [0.0, 1.0, -3.0]]))
    Y = np.ones((120, 160), np.float32)
    g2.suppress(Y)
    assert Y[26:31, 108:113].max() == 0.0 and Y.sum() == Y.size - 25
