"""Codec block-grid suppression and balanced polarity on synthetic images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from saa.enhance.conditioning import (
    ArtefactConfig,
    ArtefactSuppressor,
    ConditionedEnhancer,
    PolarityBalancer,
    balanced_polarity,
    normalise_phase,
    phase_scale,
)
from saa.enhance.enhancer import EnhanceConfig, Enhancer
from saa.enhance.morphology import bottom_hat, top_hat


def blocky_sky(rng: np.random.Generator, *, quality: int = 50, noise: float = 4.0,
               shape: tuple[int, int] = (192, 256)) -> np.ndarray:
    """A smooth sky with sensor noise, JPEG-compressed (8x8 DCT blocks: real block artefacts)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    img = 140 + 0.08 * yy + 6 * np.sin(xx / 37.0) * np.cos(yy / 23.0) + rng.normal(0, noise, shape)
    ok, buf = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def on_block_edge_fraction(Y: np.ndarray, k: int = 40) -> float:
    """Fraction of the k strongest responses on an 8x8 block's border row/column."""
    idx = np.argsort(Y.ravel())[::-1][:k]
    r, c = np.unravel_index(idx, Y.shape)
    return float(((r % 8 == 7) | (r % 8 == 0) | (c % 8 == 7) | (c % 8 == 0)).mean())


def test_block_edges_stop_being_the_strongest_points(rng: np.random.Generator) -> None:
    sup = ArtefactSuppressor(ArtefactConfig(period_px=8, memory=0.5))
    before, after = [], []
    for _ in range(8):
        Y = bottom_hat(blocky_sky(rng))
        Z = sup.step(Y)
        before.append(on_block_edge_fraction(Y))
        after.append(on_block_edge_fraction(Z))
    uniform = 1 - (6 / 8) ** 2           # 0.44: border rows/columns of a block, by area
    assert np.mean(before[2:]) > 0.7     # the codec grid dominates the strongest responses
    assert np.mean(after[2:]) < uniform + 0.05


def test_target_off_grid_survives(rng: np.random.Generator) -> None:
    sup = ArtefactSuppressor(ArtefactConfig(period_px=8, memory=0.5))
    for _ in range(4):
        img = blocky_sky(rng).astype(np.int16)
        img[91:93, 53:55] -= 30                      # a dim 2x2 dark target, off the block edges
        Z = sup.step(bottom_hat(np.clip(img, 0, 255).astype(np.uint8)))
    r, c = np.unravel_index(np.argmax(Z), Z.shape)
    assert abs(r - 91.5) <= 2 and abs(c - 53.5) <= 2


def test_phase_scale_against_loop(rng: np.random.Generator) -> None:
    Y = rng.gamma(2.0, 1.0, (40, 36)).astype(np.float32)
    mask = rng.random((40, 36)) > 0.3
    s = phase_scale(Y, period_px=4, mask=mask)
    ref = np.zeros((4, 4))
    for p in range(4):
        for q in range(4):
            ref[p, q] = Y[p:40:4, q:36:4][mask[p:40:4, q:36:4]].mean()
    np.testing.assert_allclose(s, ref / ref.mean(), rtol=1e-6)
    Z = normalise_phase(Y, s, floor=1e-3)
    z = phase_scale(Z, period_px=4, mask=mask)
    np.testing.assert_allclose(z, 1.0, rtol=1e-5)   # every phase has the same mean afterwards
    assert Z.dtype == np.float32 and Z is not Y
    # sizes that are not a multiple of P use the tiled path: same definition
    Y2 = rng.random((37, 42)).astype(np.float32)
    ref2 = Y2 / np.maximum(np.tile(s, (10, 11))[:37, :42], 0.25)
    np.testing.assert_allclose(normalise_phase(Y2, s), ref2, rtol=1e-6)


def test_flat_and_empty_inputs() -> None:
    assert np.all(phase_scale(np.zeros((32, 32), np.float32)) == 1.0)
    assert np.all(phase_scale(np.ones((8, 8), np.float32), period_px=16) == 1.0)  # smaller than P
    with pytest.raises(ValueError, match="2-D"):
        phase_scale(np.zeros((2, 2, 2), np.float32))
    with pytest.raises(ValueError, match="kind"):
        ArtefactConfig(kind="median")


def test_balanced_polarity_sees_both_signs(rng: np.random.Generator) -> None:
    img = np.clip(rng.normal(120, 3, (64, 80)), 0, 255)
    img[20:22, 20:22] = 150          # bright
    img[40:42, 60:62] = 90           # dark
    img = img.astype(np.uint8)
    Y, (s_t, s_b), (p_t, p_b) = balanced_polarity(img)
    assert Y.min() >= 0 and Y.dtype == np.float32
    assert Y[20:22, 20:22].max() > 5 * np.median(Y) and Y[40:42, 60:62].max() > 5 * np.median(Y)
    assert p_t > 5 and p_b > 5 and s_t > 0 and s_b > 0
    # each sign is the max of its own normalised morphology
    th, bh = top_hat(img), bottom_hat(img)
    ref = max(s_t, s_b)
    np.testing.assert_allclose(Y, np.maximum(th * ref / s_t, bh * ref / s_b), rtol=1e-5)


def test_auto_polarity_does_not_double_false_alarms(rng: np.random.Generator) -> None:
    # A dark target in every frame. The detector keeps peaks above a fraction of the
    # strongest (the target): count noise pixels above half of the target's response.
    single, plain, auto = 0, 0, 0
    pb = PolarityBalancer(EnhanceConfig(), ArtefactConfig(polarity="auto", minor_weight=0.7))
    far = np.ones((96, 96), bool)
    far[40:56, 40:56] = False

    def count(Y: np.ndarray) -> int:
        return int((Y[far] > 0.5 * Y[47:49, 47:49].max()).sum())

    for _ in range(30):
        img = np.clip(rng.normal(120, 3, (96, 96)), 0, 255)
        img[47:49, 47:49] = 104           # contrast -16 grey levels, noise 3
        img = img.astype(np.uint8)
        single += count(bottom_hat(img))
        plain += count(balanced_polarity(img)[0])
        auto += count(pb.step(img))
    assert pb.weights() == (0.7, 1.0)                 # learnt: the target is dark
    assert single > 200                               # the case is not trivial
    assert plain > 1.8 * single                       # the plain two-sign max doubles them
    assert auto < 1.15 * single                       # remembering the sign: close to one sign's
    # and the memory follows a bright target
    for _ in range(60):
        img = np.clip(rng.normal(120, 3, (96, 96)), 0, 255)
        img[47:49, 47:49] = 136
        pb.step(img.astype(np.uint8))
    assert pb.weights() == (1.0, 0.7)


def test_conditioned_enhancer_reduces_to_enhancer(rng: np.random.Generator) -> None:
    img = blocky_sky(rng)
    e = EnhanceConfig(method="cmo")
    same = ConditionedEnhancer(e, ArtefactConfig(grid=False, polarity="config", noise_floor=0.0))
    np.testing.assert_array_equal(same.step(img), Enhancer(e).step(img))
    ce = ConditionedEnhancer(e, ArtefactConfig(polarity="auto"))
    a = ce.step(img)
    ce.step(blocky_sky(rng))
    ce.reset()
    np.testing.assert_array_equal(ce.step(img), a)


def test_noise_floor_sets_the_measurement_scale(rng: np.random.Generator) -> None:
    from saa.tbd.measurement import robust_scale

    # a codec-smoothed sky: the morphology output is exactly 0 almost everywhere
    img = np.full((64, 80), 150, np.uint8)
    img[30:32, 40:42] = 120
    Y0 = ConditionedEnhancer(EnhanceConfig(), ArtefactConfig(grid=False, noise_floor=0.0)).step(img)
    assert robust_scale(Y0)[1] < 1e-3                       # the scale has collapsed
    Y1 = ConditionedEnhancer(EnhanceConfig(), ArtefactConfig(grid=False, noise_floor=1.0)).step(img)
    assert robust_scale(Y1, stride_px=1)[1] == pytest.approx(1.0, rel=0.05)   # U(0, sqrt(12)) has std 1
    assert Y1.min() >= 0 and Y1[30:32, 40:42].min() > 20   # the target stands far above the floor
