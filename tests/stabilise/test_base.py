"""Shared geometry of the stage: rigid maps, inverses, warp convention, texture measure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.stabilise.base import (compose, invert, motion_from_raw_to_ref, noise_sigma, rigid_raw_to_ref,
                                rigid_ref_to_raw, texture_snr, warp_to_reference)
from saa.core.types import Transform


def test_rigid_maps_are_inverse_and_recoverable():
    c = (100.0, 80.0)
    A = rigid_ref_to_raw(3.0, -2.0, math.radians(1.5), c)
    M = rigid_raw_to_ref(3.0, -2.0, math.radians(1.5), c)
    np.testing.assert_allclose(compose(A, M), np.eye(2, 3), atol=1e-12)
    np.testing.assert_allclose(invert(M), A, atol=1e-12)
    tx, ty, th = motion_from_raw_to_ref(M, c)
    assert (tx, ty, th) == pytest.approx((3.0, -2.0, math.radians(1.5)), abs=1e-12)
    # the centre moves by exactly t
    np.testing.assert_allclose(A @ [c[0], c[1], 1.0], [c[0] + 3.0, c[1] - 2.0])


def test_warp_follows_opencv_forward_convention():
    """out(M p) = image(p): a bright pixel at raw (10, 5) lands at M (10, 5)."""
    img = np.zeros((20, 30), np.uint8)
    img[5, 10] = 200
    M = rigid_raw_to_ref(-3.0, 2.0, 0.0, (14.5, 9.5))  # scene moved by (-3, 2): ref = raw + (3, -2)
    out = warp_to_reference(img, M)
    assert out[3, 13] == 200
    assert Transform(M).to_ref([[10.0, 5.0]])[0].tolist() == pytest.approx([13.0, 3.0])
    same = warp_to_reference(img, np.eye(2, 3))
    assert np.array_equal(same, img) and same is not img


def test_noise_and_texture_measures(rng):
    flat = np.full((96, 128), 120.0) + rng.normal(0, 3.0, (96, 128))
    assert noise_sigma(flat) == pytest.approx(3.0, rel=0.1)
    yy, xx = np.mgrid[0:96, 0:128]
    gradient = flat + 0.3 * yy                       # a sky gradient is no structure
    blobs = gradient + 40.0 * (np.sin(xx / 9.0) * np.sin(yy / 7.0) > 0.3)
    u8 = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    assert texture_snr(u8(gradient)) < 1.5
    assert texture_snr(u8(blobs)) > 5.0     # well above the featureless limit (min_texture_snr 2)
