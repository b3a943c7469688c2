"""Jitter amplitude and IMU noise, bias and time offset."""

from __future__ import annotations

import numpy as np
import pytest

from saa.sim.platform import Imu, Jitter


def test_jitter_rms_and_spectrum(rng: np.random.Generator) -> None:
    j = Jitter(2e-3, rng)
    t = np.arange(0.0, 400.0, 0.005)
    d = j.at(t)
    assert np.sqrt(np.mean(d**2, axis=1)) == pytest.approx([1e-3, 2e-3, 2e-3], rel=0.05)
    assert np.allclose(j.at(12.3), d[:, int(round(12.3 / 0.005))])
    assert np.all(Jitter(0.0, rng).at(t[:10]) == 0)


def test_imu_bias_and_noise(rng: np.random.Generator) -> None:
    imu = Imu(1e-3, 5e-3, 0.1, rng)
    m = np.array([imu.measure(np.array([0.1, 0.2, 0.3])) for _ in range(4000)])
    assert m.mean(axis=0) == pytest.approx(np.array([0.1, 0.2, 0.3]) + imu.bias, abs=1e-4)
    assert m.std(axis=0) == pytest.approx([1e-3] * 3, rel=0.05)
    assert imu.offset_s == 0.1
