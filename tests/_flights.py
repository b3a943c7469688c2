"""Tiny synthetic flight folders for CLI and pipeline tests (no simulator needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from saa.io.flight import FlightWriter


def dot_flight(path: Path, *, n: int = 24, shape: tuple[int, int] = (120, 160), snr: float = 6.0,
               seed: int = 0, target: bool = True, fps: float = 15.0, velocity=(0.2, 0.05),
               start=(80.0, 50.0)) -> Path:
    """A flat noisy sky with (optionally) one dark Gaussian dot drifting slowly; truth included."""
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    sigma = 2.0
    with FlightWriter(path, meta={"fps": fps, "hfov_deg": 51.0}, with_truth=True) as fw:
        for k in range(n):
            img = 140.0 + rng.normal(0.0, sigma, shape)
            x, y = start[0] + velocity[0] * k, start[1] + velocity[1] * k
            if target:
                img -= snr * sigma * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 0.7 ** 2))
                fw.add_truth([k, k / fps, 1, x, y, 1500.0 - 10 * k])
            fw.add_frame(np.clip(np.round(img), 0, 255).astype(np.uint8))
    return path
