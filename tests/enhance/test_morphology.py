"""Morphology stage: equality with scipy.ndimage / loops, invariants, target survival."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi

from saa.enhance.enhancer import EnhanceConfig, Enhancer
from saa.enhance.morphology import bottom_hat, close_minus_open, enhance, top_hat
from saa.core.errors import ConfigError


def _loop_erode(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Flat erosion by an h x w centred window, edge pixels replicated (plain loops)."""
    H, W = img.shape
    out = np.empty((H, W), np.float64)
    for i in range(H):
        for j in range(W):
            best = np.inf
            for a in range(-(h // 2), h // 2 + 1):
                for b in range(-(w // 2), w // 2 + 1):
                    ii = min(max(i + a, 0), H - 1)
                    jj = min(max(j + b, 0), W - 1)
                    best = min(best, float(img[ii, jj]))
            out[i, j] = best
    return out


def _loop_dilate(img: np.ndarray, h: int, w: int) -> np.ndarray:
    return -_loop_erode(-np.asarray(img, np.float64), h, w)


def _ref(img: np.ndarray, se: str, n: int, kind: str) -> np.ndarray:
    """scipy.ndimage reference (mode='nearest'), combined by the pixel-wise minimum."""
    x = np.asarray(img, np.float64)
    sizes = [(n, n)] if se == "square" else [(1, n), (n, 1)]
    parts = []
    for s in sizes:
        c = ndi.grey_closing(x, size=s, mode="nearest")
        o = ndi.grey_opening(x, size=s, mode="nearest")
        parts.append({"bh": c - x, "th": x - o, "cmo": c - o}[kind])
    return np.minimum.reduce(parts)


FUNCS = {"bh": bottom_hat, "th": top_hat, "cmo": close_minus_open}


@pytest.mark.parametrize("kind", ["bh", "th", "cmo"])
@pytest.mark.parametrize("se", ["lines", "square"])
@pytest.mark.parametrize("n", [3, 5, 7])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
def test_equals_scipy_reference(rng, kind, se, n, dtype):
    img = rng.integers(0, 256, size=(23, 31))
    img = img.astype(dtype) if dtype == np.uint8 else (img + rng.random(img.shape)).astype(dtype)
    got = FUNCS[kind](img, se=se, size_px=n)
    assert got.dtype == np.float32 and got.shape == img.shape
    np.testing.assert_allclose(got, _ref(img, se, n, kind), rtol=0, atol=1e-4)


@pytest.mark.parametrize("shape", [(5, 5), (1, 5), (3, 1)])
def test_scipy_reference_equals_loops(rng, shape):
    """The scipy reference itself agrees with plain loops, borders included."""
    img = rng.random((9, 11))
    h, w = shape
    closing = _loop_erode(_loop_dilate(img, h, w), h, w)
    np.testing.assert_allclose(ndi.grey_closing(img, size=shape, mode="nearest"), closing)
    opening = _loop_dilate(_loop_erode(img, h, w), h, w)
    np.testing.assert_allclose(ndi.grey_opening(img, size=shape, mode="nearest"), opening)


def test_lines_bottom_hat_equals_loops(rng):
    img = rng.integers(0, 256, size=(10, 13)).astype(np.uint8)
    x = img.astype(np.float64)
    bh_h = _loop_erode(_loop_dilate(x, 1, 5), 1, 5) - x
    bh_v = _loop_erode(_loop_dilate(x, 5, 1), 5, 1) - x
    np.testing.assert_array_equal(bottom_hat(img), np.minimum(bh_h, bh_v).astype(np.float32))


@pytest.mark.parametrize("se", ["lines", "square"])
def test_invariants(rng, se):
    """Closing extensive, opening anti-extensive: all outputs >= 0; CMO = BH + TH per element."""
    img = rng.random((40, 50)).astype(np.float32) * 255
    for fn in FUNCS.values():
        assert (fn(img, se=se) >= 0).all()
    if se == "square":
        np.testing.assert_allclose(close_minus_open(img, se=se),
                                   bottom_hat(img, se=se) + top_hat(img, se=se), atol=1e-3)
    else:  # min of sums >= sum of mins
        assert (close_minus_open(img) + 1e-3 >= bottom_hat(img) + top_hat(img)).all()


def test_does_not_mutate_input(rng):
    img = rng.integers(0, 256, size=(20, 20)).astype(np.uint8)
    before = img.copy()
    close_minus_open(img)
    np.testing.assert_array_equal(img, before)


def test_single_dark_pixel_survives_bottom_hat():
    img = np.full((31, 31), 120, np.uint8)
    img[15, 15] = 100
    for se in ("lines", "square"):
        out = bottom_hat(img, se=se)
        assert out[15, 15] == 20.0
        assert out.sum() == 20.0
        assert top_hat(img, se=se).max() == 0.0


def test_wide_dark_band_and_edges_suppressed():
    img = np.full((40, 60), 120, np.uint8)
    img[10:30, 20:40] = 100               # 20 px wide dark block
    img[35, :] = 90                       # a thin dark horizontal line (horizon-like)
    img[:, 50] = 95                       # a thin dark vertical line
    out = bottom_hat(img, se="lines")
    assert out.max() == 0.0               # neither the band nor the lines survive
    # a square element keeps the thin lines (they fit inside it): the line pair is needed
    assert bottom_hat(img, se="square").max() > 0.0


def test_dot_on_horizon_edge_survives():
    img = np.full((30, 30), 150, np.uint8)
    img[15:, :] = 60                      # ground below the horizon
    img[10, 12] = 130                     # dark dot in the sky
    out = bottom_hat(img)
    assert out[10, 12] == 20.0
    assert np.count_nonzero(out) == 1


def test_enhancer_and_config(rng):
    img = rng.integers(0, 256, size=(16, 16)).astype(np.uint8)
    for method, fn in (("bottom_hat", bottom_hat), ("top_hat", top_hat), ("cmo", close_minus_open)):
        cfg = EnhanceConfig(method=method, se="square", size_px=3)
        np.testing.assert_array_equal(Enhancer(cfg).step(img), fn(img, se="square", size_px=3))
        np.testing.assert_array_equal(enhance(img, method=method, se="square", size_px=3),
                                      fn(img, se="square", size_px=3))


@pytest.mark.parametrize("kwargs", [{"method": "median"}, {"se": "disk"}, {"size_px": 4},
                                    {"size_px": 0}, {"size_px": 2.5}])
def test_bad_config_raises(kwargs):
    with pytest.raises(ConfigError):
        EnhanceConfig(**kwargs)


@pytest.mark.parametrize("bad", [np.zeros((3, 4, 3), np.uint8), np.zeros(5), np.zeros((0, 4)),
                                 np.array([["a"]]), np.full((4, 4), np.nan)])
def test_bad_image_raises(bad):
    with pytest.raises(ValueError):
        bottom_hat(bad)


def test_bad_size_raises():
    with pytest.raises(ConfigError, match="size_px"):
        bottom_hat(np.zeros((5, 5), np.uint8), size_px=4)


@pytest.mark.parametrize("kind", ["bh", "th"])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_one_subtraction_equals_the_per_element_differences_to_the_bit(rng, kind, dtype):
    """``min_i (C_i - Y) = min_i C_i - Y`` (and ``min_i (Y - O_i) = Y - max_i O_i``) exactly:
    the per-element differences in the image's own dtype, from scipy's closings and openings."""
    img = rng.integers(0, 256, size=(40, 52)).astype(dtype)
    if dtype == np.float32:
        img = (img + rng.random(img.shape, dtype=np.float32) * np.float32(0.999)).astype(np.float32)
    parts = []
    for size in ((1, 5), (5, 1)):
        if kind == "bh":
            parts.append(ndi.grey_closing(img, size=size, mode="nearest") - img)
        else:
            parts.append(img - ndi.grey_opening(img, size=size, mode="nearest"))
    want = np.minimum(parts[0], parts[1]).astype(np.float32)
    np.testing.assert_array_equal(FUNCS[kind](img), want)
