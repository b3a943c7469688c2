"""Declaration persistence (saa.confirm): k-of-n confirmation of new points, hysteresis after."""

from __future__ import annotations

import numpy as np
import pytest

from saa.confirm import Persistence
from saa.declare import DeclarationGate, DeclareConfig
from saa.detect import Detector, DetectorConfig
from saa.errors import ConfigError
from saa.tbd.base import TBDOutput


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
        DeclareConfig(confirm_frames=3, confirm_window_frames=2)


def test_gate_declares_a_target_from_its_second_frame() -> None:
    img = np.full((120, 160), 150, np.uint8)
    img[79:82, 39:42] = 120                   # an isolated target at (40, 80)
    P = np.zeros(img.shape, np.float32)
    P[80, 40] = 0.9
    out = TBDOutput(9.0, P, (40.0, 80.0))
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    gate = DeclarationGate(DeclareConfig(enabled=True, confirm_frames=2, confirm_window_frames=3))
    got = [len(gate.step(out, img, det, det.step(out))) for _ in range(3)]
    assert got == [0, 1, 1]
    gate.forget()                             # a re-based reference: confirm again
    assert len(gate.step(out, img, det, det.step(out))) == 0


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


def test_gate_maps_its_memory_when_the_reference_is_rebased() -> None:
    img = np.full((120, 160), 150, np.uint8)
    img[79:82, 39:42] = 120
    P = np.zeros(img.shape, np.float32)
    P[80, 40] = 0.9
    det = Detector(DetectorConfig(threshold=5.0), filter="bank")
    gate = DeclarationGate(DeclareConfig(enabled=True, confirm_frames=2, confirm_window_frames=3))
    out = TBDOutput(9.0, P, (40.0, 80.0))
    assert len(gate.step(out, img, det, det.step(out))) == 0
    # the reference is re-based 20 px to the right: the same target, now at (60, 80)
    gate.rebase(np.array([[1.0, 0.0, 20.0], [0.0, 1.0, 0.0]]))
    img2, P2 = np.roll(img, 20, axis=1), np.roll(P, 20, axis=1)
    out2 = TBDOutput(9.0, P2, (60.0, 80.0))
    assert len(gate.step(out2, img2, det, det.step(out2))) == 1
    # a remembered structure moves with the reference too
    g2 = DeclarationGate(DeclareConfig(enabled=True, suppress_px=2))
    g2._structures = [(100, 31, 5)]
    g2.rebase(np.array([[1.0, 0.0, 10.0], [0.0, 1.0, -3.0]]))
    Y = np.ones(img.shape, np.float32)
    g2.suppress(Y)
    assert Y[26:31, 108:113].max() == 0.0 and Y.sum() == Y.size - 25
