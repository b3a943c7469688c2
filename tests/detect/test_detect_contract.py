"""One contract for every detector (:class:`saa.detect.DetectorProtocol`): the detector of
each registered filter's output (the peaks of the posterior; the tiles of the local filter):
types and shapes, the threshold, candidates, reset, determinism, inputs left unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.types import Detections
from saa.detect import DETECTORS, DetectorConfig, DetectorProtocol
from saa.enhance.morphology import bottom_hat
from saa.tbd import FILTERS, TBDConfig, make_filter

SHAPE = (96, 128)


def _run(name: str, n: int = 25, seed: int = 0):
    """(outputs, images) of filter ``name`` on a sky with a dark dot moving right."""
    r = np.random.default_rng(seed)
    f = make_filter(TBDConfig(filter=name), SHAPE)
    outs, imgs = [], []
    for k in range(n):
        img = np.clip(np.rint(150.0 + r.normal(0, 2.0, SHAPE)), 0, 255)
        img[40, 30 + k] -= 14.0
        img = img.astype(np.uint8)
        outs.append(f.step(bottom_hat(img)))
        imgs.append(img)
    return outs, imgs


@pytest.fixture(scope="module", params=[(d, f) for d in DETECTORS.builtin for f in FILTERS.builtin])
def case(request):
    detector, filt = request.param
    cls = DETECTORS.load(detector)
    outs, imgs = _run(filt)
    return (lambda **kw: cls(DetectorConfig(**kw), filter=filt)), outs, imgs


def test_is_a_detector_with_its_filters_threshold(case):
    make, outs, _ = case
    d = make()
    assert isinstance(d, DetectorProtocol) and isinstance(d.cfg, DetectorConfig)
    assert d.threshold == FILTERS.get(d.filter).threshold
    assert make(threshold=1.5).threshold == 1.5


def test_declares_above_the_threshold_only(case):
    make, outs, imgs = case
    out, img = outs[-1], imgs[-1]
    none = make(threshold=float(out.statistic)).step(out, img)
    assert isinstance(none, Detections) and len(none) == 0 and none.statistic == out.statistic
    det = make(threshold=float(out.statistic) - 1e-3, max_targets=2).step(out, img)
    assert 1 <= len(det) <= 2 and det.statistic == out.statistic
    assert det.xy.shape == (len(det), 2) and np.isfinite(det.score).all()
    assert np.abs(det.xy[0] - (30 + len(outs) - 1, 40)).max() <= 2        # the dot


def test_candidates_are_the_best_peaks_first(case):
    make, outs, _ = case
    xy, score = make().candidates(outs[-1], 4)
    assert xy.shape == (len(score), 2) and 1 <= len(score) <= 4
    assert score[0] == score.max()          # greedy order of the raw peaks; refined scores may tie
    H, W = SHAPE
    assert ((xy >= 0) & (xy <= [W - 1, H - 1])).all()


def test_reset_and_determinism_and_inputs_untouched(case):
    make, outs, imgs = case
    post = [o.posterior.copy() for o in outs]
    im = [i.copy() for i in imgs]
    a, b = make(threshold=0.0), make(threshold=0.0)
    first = [a.step(o, i) for o, i in zip(outs, imgs)]
    a.reset()
    for o, i, f in zip(outs, imgs, first):
        for d in (a.step(o, i), b.step(o, i)):
            np.testing.assert_array_equal(d.xy, f.xy)
            np.testing.assert_array_equal(d.score, f.score)
    for o, p, i, c in zip(outs, post, imgs, im):
        np.testing.assert_array_equal(o.posterior, p)
        np.testing.assert_array_equal(i, c)


def test_bad_input_raises(case):
    make, _, _ = case
    with pytest.raises(TypeError, match="TBDOutput"):
        make().step(np.zeros(SHAPE))  # type: ignore[arg-type]
