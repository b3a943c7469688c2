"""One contract for every stabiliser (:class:`saa.stabilise.StabiliserProtocol`): each method
of :class:`saa.stabilise.Stabiliser` (image, inertial, both, none), output shape and type,
bad input, reset, determinism, inputs left unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.frame import Attitude, Frame
from saa.core.types import Transform
from saa.stabilise import METHODS, StabiliseConfig, Stabiliser, StabiliserProtocol

from _stab_helpers import render

SIZE = (160, 120)


def _frames(texture: np.ndarray, n: int = 8) -> list[Frame]:
    """A drifting, slowly rolling view of the cloud texture, with the matching attitude."""
    out = []
    for k in range(n):
        tx, ty, th = 1.5 * k, -0.7 * k, math.radians(0.1 * k)
        img = render(texture, tx, ty, th, size=SIZE, seed=k)
        out.append(Frame(k, k / 15, img, Attitude(th, 0.0, 0.0), name=f"f{k}"))
    return out


@pytest.fixture(params=METHODS)
def make(request):
    cam = Camera.from_hfov(51.0, *SIZE)
    return lambda: Stabiliser(StabiliseConfig(method=request.param), cam)


def _run(st, frames):
    return [st.step(f) for f in frames]


def test_is_a_stabiliser_with_images_and_transforms(make, texture):
    st = make()
    assert isinstance(st, StabiliserProtocol)
    for f, (img, tf) in zip(_frames(texture), _run(st, _frames(texture))):
        assert img.shape == f.image.shape and img.dtype == np.uint8
        assert isinstance(tf, Transform) and tf.matrix.shape in ((2, 3), (3, 3)) and np.isfinite(tf.matrix).all()
        assert 0.0 <= tf.confidence <= 1.0


@pytest.mark.parametrize("bad,match", [
    (np.zeros((120, 160, 3), np.uint8), "2-D uint8"),
    (np.zeros((120, 160), np.float32), "2-D uint8"),
    (np.zeros((100, 160), np.uint8), "camera is 160x120"),
])
def test_bad_frames_raise_clearly_and_keep_state(make, texture, bad, match):
    frames = _frames(texture)
    st, ref = make(), make()
    _run(st, frames[:3]), _run(ref, frames[:3])
    with pytest.raises(ValueError, match=match):
        st.step(Frame(3, 0.2, bad, name="bad"))
    a, b = st.step(frames[3]), ref.step(frames[3])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1].matrix, b[1].matrix)


def test_reset_restores_initial_behaviour(make, texture):
    st = make()
    frames = _frames(texture)
    first = _run(st, frames)
    st.reset()
    again = _run(st, frames)
    for (ia, ta), (ib, tb) in zip(first, again):
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(ta.matrix, tb.matrix)
        assert (ta.ok, ta.method, ta.rebase is None) == (tb.ok, tb.method, tb.rebase is None)


def test_same_input_same_output_and_input_untouched(make, texture):
    frames = _frames(texture)
    copies = [f.image.copy() for f in frames]
    a, b = _run(make(), frames), _run(make(), frames)
    for (ia, ta), (ib, tb), f, c in zip(a, b, frames, copies):
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(ta.matrix, tb.matrix)
        np.testing.assert_array_equal(f.image, c)


def test_first_frame_is_the_reference(make, texture):
    img, tf = make().step(_frames(texture)[0])
    np.testing.assert_array_equal(tf.matrix, np.eye(*tf.matrix.shape))
    assert tf.ok and tf.rebase is None
