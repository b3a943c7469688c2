"""Sensor: noise standard deviation, quantisation, vignetting, SNR in decibels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.sim.sensor import Sensor, snr_db, vignetting_map


def test_snr_db() -> None:
    assert snr_db(4.0) == pytest.approx(12.0412, abs=1e-4)
    assert snr_db(2.0) == pytest.approx(6.0206, abs=1e-4)
    assert snr_db(0.0) == -math.inf


def test_noise_matches_model(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 256, 192)
    s = Sensor(cam, 2.0, 0.05, 0.0, rng)
    clean = np.full(cam.shape, 120.3, np.float32)
    img = s.expose(clean.copy()).astype(float)
    sd = math.sqrt(4.0 + 0.05 * 120.3)
    assert img.std() == pytest.approx(math.sqrt(sd**2 + 1 / 12), rel=0.03)  # plus quantisation
    assert img.mean() == pytest.approx(120.3, abs=0.05)
    assert s.noise_sd(120.3) == pytest.approx(sd)


def test_noise_free_is_rounding_and_saturation(rng: np.random.Generator) -> None:
    cam = Camera.from_hfov(51.0, 4, 2)
    s = Sensor(cam, 0.0, 0.0, 0.0, rng)
    clean = np.array([[0.4, 0.6, 254.6, 300.0], [-5.0, 10.49, 10.51, 128.0]], np.float32)
    assert s.expose(clean).tolist() == [[0, 1, 255, 255], [0, 10, 11, 128]]


def test_vignetting() -> None:
    cam = Camera.from_hfov(51.0, 1024, 768)
    v = vignetting_map(cam, 1.0)
    corner = math.atan(math.hypot(cam.cx / cam.fx, cam.cy / cam.fy))
    assert v[0, 0] == pytest.approx(math.cos(corner) ** 4, rel=1e-4)
    assert v[384, 512] == pytest.approx(1.0, abs=1e-6)
    assert vignetting_map(cam, 0.5)[0, 0] == pytest.approx(0.5 + 0.5 * math.cos(corner) ** 4, rel=1e-4)


def test_normals_are_standard_and_reproducible() -> None:
    cam = Camera.from_hfov(51.0, 512, 384)
    a = Sensor(cam, 1.0, 0.0, 0.0, np.random.default_rng(5))
    b = Sensor(cam, 1.0, 0.0, 0.0, np.random.default_rng(5))
    z1 = a.draw_normals(np.empty(cam.shape, np.float32)).copy()
    z2 = a.draw_normals(np.empty(cam.shape, np.float32)).copy()
    assert np.array_equal(z1, b.draw_normals(np.empty(cam.shape, np.float32)))
    assert not np.array_equal(z1, z2)
    z = z1.astype(float).ravel()
    assert abs(z.mean()) < 0.01 and z.std() == pytest.approx(1.0, abs=0.01)
    assert np.mean(np.abs(z) > 3) == pytest.approx(2.7e-3, rel=0.15)  # Gaussian tails
    assert abs(np.corrcoef(z1[:, :-1].ravel(), z1[:, 1:].ravel())[0, 1]) < 0.01  # white
