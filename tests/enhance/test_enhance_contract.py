"""One contract for every enhancer (:class:`saa.enhance.EnhancerProtocol`): the plain
morphology, the clutter front end behind it, and the compressed-video conditioning (with
each polarity rule): output shape and type, bad input, reset, determinism, the two-thread
mode giving the same output, inputs left unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from saa.enhance import (ArtefactConfig, ClutterConfig, ConditionedEnhancer, EnhanceConfig, Enhancer,
                         EnhancerProtocol)

SHAPE = (96, 128)
CLUTTER = EnhanceConfig(clutter=ClutterConfig(enabled=True))
MAKERS = {
    "morphology": lambda: Enhancer(EnhanceConfig()),
    "cmo_square": lambda: Enhancer(EnhanceConfig(method="cmo", se="square")),
    "clutter": lambda: Enhancer(CLUTTER),
    "conditioned": lambda: ConditionedEnhancer(EnhanceConfig(), ArtefactConfig()),
    "conditioned_auto": lambda: ConditionedEnhancer(EnhanceConfig(), ArtefactConfig(polarity="auto")),
    "conditioned_clutter": lambda: ConditionedEnhancer(CLUTTER, ArtefactConfig(polarity="config")),
}


def _frames(n: int = 6, seed: int = 0) -> list[np.ndarray]:
    """Sky with a gradient, a cloud bank, noise and a dark dot moving right."""
    r = np.random.default_rng(seed)
    H, W = SHAPE
    yy, xx = np.mgrid[0:H, 0:W]
    base = 150.0 + 20.0 * yy / H + 40.0 * np.exp(-((xx - 90) ** 2 + (yy - 30) ** 2) / 300.0)
    out = []
    for k in range(n):
        img = base + r.normal(0, 2.0, SHAPE)
        img[60, 20 + 2 * k] -= 25.0
        out.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return out


@pytest.fixture(params=sorted(MAKERS))
def make(request):
    return MAKERS[request.param]


def test_output_shape_type_and_sign(make):
    e = make()
    assert isinstance(e, EnhancerProtocol)
    for img in _frames():
        Y = e.step(img)
        assert Y.shape == SHAPE and Y.dtype == np.float32 and np.isfinite(Y).all() and Y.min() >= 0
        assert not np.shares_memory(Y, img)


def test_the_dot_is_the_brightest_feature(make):
    e = make()
    for k, img in enumerate(_frames()):
        Y = e.step(img, refresh=k == 0)
    r, c = np.unravel_index(int(np.argmax(Y)), SHAPE)
    assert (r, c) == (60, 30)


@pytest.mark.parametrize("bad,match", [
    (np.zeros(SHAPE + (3,), np.uint8), "2-D"),
    (np.zeros(5, np.uint8), "2-D"),
    (np.full(SHAPE, "x"), "uint8 or float|real-valued"),
])
def test_bad_input_raises_clearly_and_keeps_state(make, bad, match):
    a, b = make(), make()
    fr = _frames()
    a.step(fr[0]), b.step(fr[0])
    with pytest.raises(ValueError, match=match):
        a.step(bad)
    np.testing.assert_array_equal(a.step(fr[1]), b.step(fr[1]))


def test_reset_restores_initial_behaviour(make):
    e = make()
    fr = _frames()
    first = [e.step(img) for img in fr]
    e.reset()
    for img, want in zip(fr, first):
        np.testing.assert_array_equal(e.step(img), want)


def test_same_input_same_output_and_input_untouched(make):
    fr = _frames(seed=3)
    copies = [f.copy() for f in fr]
    a, b = make(), make()
    for img, c in zip(fr, copies):
        np.testing.assert_array_equal(a.step(img), b.step(img))
        np.testing.assert_array_equal(img, c)


def test_two_threads_give_the_same_output(make):
    seq, par = make(), make()
    par.parallel = True
    assert seq.parallel is False
    for k, img in enumerate(_frames(seed=4)):
        np.testing.assert_array_equal(seq.step(img, refresh=k == 2), par.step(img, refresh=k == 2))
