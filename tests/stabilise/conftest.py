"""Fixtures for the stabilisation tests: a float cloud texture."""

from __future__ import annotations

import numpy as np
import pytest

from saa.bench.stabilise import cloud_sky


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    """A 400x480 float32 cloudy sky (seeded)."""
    return cloud_sky(400, 480, np.random.default_rng(7), coverage=0.5)
