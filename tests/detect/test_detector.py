"""Detector: threshold, peaks, separation, sub-pixel refinement, candidates."""

from __future__ import annotations

import numpy as np
import pytest

from saa.detect.detector import Detector, DetectorConfig
from saa.tbd.base import FILTERS
from saa.detect.peaks import find_peaks, refine_peak
from saa.core.errors import ConfigError
from saa.tbd import TBDOutput
from saa.core.types import Detections


def _blob(shape, centres, amps, sigma=0.8):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    P = np.full(shape, 1e-9)
    for (x, y), a in zip(centres, amps):
        P += a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma ** 2))
    return (P / P.sum()).astype(np.float32)


def _out(P, stat=10.0, branch=2):
    iy, ix = np.unravel_index(np.argmax(P), P.shape)
    return TBDOutput(stat, P, (float(ix), float(iy)), branch, 0.0)


def test_below_threshold_gives_no_detections():
    P = _blob((40, 50), [(10, 10)], [1.0])
    det = Detector(DetectorConfig(threshold=5.0)).step(_out(P, stat=4.9))
    assert isinstance(det, Detections) and len(det) == 0 and det.xy.shape == (0, 2)
    assert det.statistic == 4.9
    nan = Detector(DetectorConfig(threshold=5.0)).step(_out(P, stat=float("nan")))
    assert len(nan) == 0


def test_single_target_subpixel_location():
    P = _blob((40, 50), [(20.3, 11.7)], [1.0])
    det = Detector(DetectorConfig(threshold=1.0)).step(_out(P))
    assert len(det) == 1
    np.testing.assert_allclose(det.xy[0], [20.3, 11.7], atol=1e-3)
    assert det.branch.tolist() == [2] and det.statistic == 10.0
    assert det.score[0] == pytest.approx(float(P[12, 20]))


@pytest.mark.parametrize("method,tol", [("gaussian", 1e-3), ("parabola", 0.1), ("centroid", 0.15)])
def test_refinement_methods_recover_a_known_shift(method, tol):
    for cx, cy in [(10.0, 10.0), (10.4, 9.6), (9.75, 10.2)]:
        P = _blob((21, 21), [(cx, cy)], [1.0])
        x, y = refine_peak(P, int(round(cx)), int(round(cy)), method=method)
        assert abs(x - cx) < tol and abs(y - cy) < tol


def test_refinement_at_the_border_stays_finite():
    P = _blob((10, 10), [(0.0, 9.0)], [1.0])
    assert refine_peak(P, 0, 9) == (0.0, 9.0)


def test_two_separated_targets_each_declared():
    P = _blob((60, 80), [(15.2, 20.0), (60.0, 40.6)], [1.0, 0.7])
    det = Detector(DetectorConfig(threshold=1.0, relative_score=0.5)).step(_out(P))
    assert len(det) == 2
    np.testing.assert_allclose(det.xy, [[15.2, 20.0], [60.0, 40.6]], atol=1e-2)
    assert det.score[0] > det.score[1]


def test_weak_second_peak_fails_the_per_peak_test():
    P = _blob((60, 80), [(15, 20), (60, 40)], [1.0, 0.2])
    det = Detector(DetectorConfig(threshold=1.0, relative_score=0.5)).step(_out(P))
    assert len(det) == 1


def test_close_peaks_are_merged_by_min_separation():
    P = _blob((60, 80), [(30, 30), (34, 30)], [1.0, 0.9], sigma=0.6)
    assert len(Detector(DetectorConfig(threshold=1.0, min_separation_px=8)).step(_out(P))) == 1
    assert len(Detector(DetectorConfig(threshold=1.0, min_separation_px=3)).step(_out(P))) == 2


def test_max_targets_caps_the_count():
    P = _blob((60, 80), [(10, 10), (40, 10), (70, 10), (10, 50)], [1.0, 1.0, 1.0, 1.0])
    det = Detector(DetectorConfig(threshold=1.0, max_targets=3)).step(_out(P))
    assert len(det) == 3


def test_candidates_ignore_threshold_and_are_sorted():
    P = _blob((60, 80), [(10, 10), (40, 30), (70, 50)], [0.5, 1.0, 0.8])
    det = Detector(DetectorConfig(threshold=1e6, n_candidates=3))
    xy, score = det.candidates(_out(P, stat=0.0))
    assert xy.shape == (3, 2) and score.shape == (3,)
    np.testing.assert_allclose(xy, [[40, 30], [70, 50], [10, 10]], atol=1e-2)
    assert (np.diff(score) <= 0).all()
    assert len(det.step(_out(P, stat=0.0))) == 0


def test_find_peaks_small_and_flat_images():
    xy, s = find_peaks(np.zeros((3, 4), np.float32), k=5, min_separation_px=2)
    assert 1 <= len(s) <= 5 and xy.shape == (len(s), 2)
    with pytest.raises(ValueError):
        find_peaks(np.zeros((3, 4, 2), np.float32))


def test_does_not_modify_the_posterior():
    P = _blob((40, 40), [(20, 20)], [1.0])
    keep = P.copy()
    Detector(DetectorConfig(threshold=0.0)).step(_out(P))
    np.testing.assert_array_equal(P, keep)


def test_default_threshold_per_filter():
    expected = {"hmm": 4.76, "viterbi": 6.95, "bank": 4.81, "local": 4.0}   # saa calibrate
    assert {name: FILTERS.get(name).threshold for name in FILTERS.builtin} == expected
    for name, thr in expected.items():
        assert Detector(filter=name).threshold == thr
    assert Detector(DetectorConfig(threshold=2.5), filter="hmm").threshold == 2.5
    with pytest.raises(ConfigError):
        Detector(filter="kalman")


@pytest.mark.parametrize("kwargs", [{"min_separation_px": 0}, {"max_targets": 0},
                                    {"relative_score": 1.5}, {"refine": "spline"},
                                    {"threshold": float("nan")}, {"n_candidates": 2.5}])
def test_bad_config_raises(kwargs):
    with pytest.raises(ConfigError):
        DetectorConfig(**kwargs)


def test_bad_input_raises():
    with pytest.raises(TypeError):
        Detector().step(np.zeros((4, 4)))


def _dots(shape, dots):
    img = np.full(shape, 150.0) + np.random.default_rng(3).normal(0, 1.0, shape)
    for (x, y), c in dots:
        img[y - 1:y + 2, x - 1:x + 2] -= c
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_close_pairs_keeps_a_comparable_neighbour_and_drops_a_faint_one():
    from saa.detect.detector import close_pairs

    img = _dots((120, 200), [((50, 60), 40.0), ((80, 60), 30.0), ((50, 100), 6.0), ((150, 60), 5.0)])
    det = Detections(np.array([[50.0, 60.0], [80.0, 60.0], [50.0, 100.0], [150.0, 60.0]]),
                     np.array([9.0, 8.0, 7.0, 6.0]), 9.0)
    out = close_pairs(det, img, tile_px=64.0, fraction=0.5, max_targets=5)
    # (80, 60): 30 px off, 30 vs 40 grey: kept; (50, 100): 40 px off, 6 vs 40: dropped;
    # (150, 60): 100 px from the strong one, 70 from the second (beyond a tile): kept though faint
    assert out.xy.tolist() == [[50.0, 60.0], [80.0, 60.0], [150.0, 60.0]]
    assert close_pairs(det, img, tile_px=64.0, fraction=0.5, max_targets=2).xy.tolist() == \
        [[50.0, 60.0], [80.0, 60.0]]
    everything = close_pairs(det, img, tile_px=64.0, fraction=0.0, max_targets=5)
    assert len(everything) == 4


def test_detector_with_the_image_declares_a_close_pair_once_per_target(rng):
    """Two dots 30 px apart (one 64 px tile): without the image one declaration, with it both."""
    from saa.tbd import TBDConfig, make_filter

    shape = (96, 160)
    f = make_filter(TBDConfig(filter="local", tile_px=64), shape)
    img = _dots(shape, [((60, 40), 30.0), ((90, 44), 25.0)])
    for _ in range(15):
        Y = np.abs(rng.normal(0, 1, shape)).astype(np.float32)
        Y[40, 60] += 6.0
        Y[44, 90] += 5.5
        out = f.step(Y)
    d = Detector(DetectorConfig(threshold=4.0), filter="local")
    assert len(d.step(out)) == 1
    both = d.step(out, img)
    assert sorted(np.round(both.xy).tolist()) == [[60.0, 40.0], [90.0, 44.0]]
    off = Detector(DetectorConfig(threshold=4.0, close_pair_px=0.0), filter="local")
    assert len(off.step(out, img)) == 1
