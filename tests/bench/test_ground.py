"""``saa bench --only ground``: frames with ground, the filter with empty tile rows held or propagated."""

from __future__ import annotations

import math

import numpy as np

from saa.bench import ground


def test_ground_frames_have_ground_below_the_horizon():
    f = ground.ground_frames(2, (96, 128))
    top = int(round(96 * (1 - ground.GROUND)))
    img = f[0].image
    assert img.shape == (96, 128) and img.dtype == np.uint8
    assert img[top:].mean() < 100 < img[:top].mean()          # dark ground, bright sky


def test_run_reports_the_held_filter_against_the_propagated_one(monkeypatch):
    monkeypatch.setattr(ground, "SHAPE", (192, 256))
    (row,) = ground.run(quick=True)
    assert row.group == "ground" and "256x192" in row.name
    assert math.isfinite(row.baseline_ms) and row.ms_per_frame > 0
    assert "sky fraction" in row.note and "largest statistic difference" in row.note
