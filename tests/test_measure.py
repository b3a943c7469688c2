"""Photometry of detections: contrast and size, both polarities, growth with range."""

from __future__ import annotations

import numpy as np
import pytest

from saa.measure import blob_photometry


def _sky(rng: np.random.Generator, shape=(64, 64)) -> np.ndarray:
    return 150.0 + rng.normal(0, 1.0, shape)


@pytest.mark.parametrize("sign", [-1, 1])
def test_point_target_contrast_and_small_size(rng: np.random.Generator, sign: int) -> None:
    img = _sky(rng)
    yy, xx = np.mgrid[0:64, 0:64]
    img += sign * 20 * np.exp(-((xx - 30) ** 2 + (yy - 32) ** 2) / (2 * 0.7 ** 2))
    a, s = blob_photometry(np.clip(img, 0, 255).astype(np.uint8), [[30.0, 32.0]])
    assert a[0] == pytest.approx(20, abs=3)
    assert 1.0 <= s[0] <= 2.5


def test_size_grows_with_a_resolved_silhouette(rng: np.random.Generator) -> None:
    sizes = []
    for half in (2, 4, 7, 10):
        img = _sky(rng)
        img[32 - half // 2:32 + half // 2 + 1, 32 - half:32 + half + 1] -= 40
        _, s = blob_photometry(np.clip(img, 0, 255).astype(np.uint8), [[32.0, 32.0]])
        sizes.append(s[0])
        assert s[0] ** 2 == pytest.approx((half // 2 * 2 + 1) * (2 * half + 1), rel=0.1)
    assert sizes == sorted(sizes)


def test_edges_and_flat_sky() -> None:
    img = np.full((40, 40), 120, np.uint8)
    a, s = blob_photometry(img, [[20.0, 20.0], [1.0, 1.0]])
    assert a[0] == 0 and s[0] == 0
    assert np.isnan(a[1]) and np.isnan(s[1])
    a, s = blob_photometry(img, np.zeros((0, 2)))
    assert a.shape == (0,) and s.shape == (0,)
