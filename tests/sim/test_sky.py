"""Sky canvas: cloud coverage, horizon where the camera model puts it, consistent re-centring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.geometry import R_BODY_FROM_CAM, ned_from_body
from saa.sim import make_scenario
from saa.sim.sky import EARTH_RADIUS_M, SkyCanvas


def canvas(rng: np.random.Generator, **kw) -> SkyCanvas:
    scn = make_scenario("no-intruder", width=320, height=240, **kw)
    return SkyCanvas(scn, scn.camera(), rng, 0.0)


@pytest.mark.parametrize("coverage", [0.1, 0.5, 0.9])
def test_coverage_fraction(rng: np.random.Generator, coverage: float) -> None:
    sky = canvas(rng, clouds=coverage)
    rows = np.arange(sky.hc) < sky.K_c[1, 2] - 2  # the sky part of the canvas, above the horizon
    frac = float(np.mean(sky.alpha[rows] > 0.5))
    assert frac == pytest.approx(coverage, abs=0.04)


def test_horizon_is_where_the_camera_model_puts_it(rng: np.random.Generator) -> None:
    sky = canvas(rng, clouds=0.0, horizon=True, ground_grey=60.0, own_alt_m=1000.0)
    cam = sky.camera
    pitch = math.radians(3.0)  # nose up: the horizon moves down the image
    R = ned_from_body(0.0, pitch, 0.0) @ R_BODY_FROM_CAM
    img = sky.render(R, 0.0)
    col = img[:, cam.width // 2].astype(float)
    edge = int(np.argmax(np.abs(np.diff(col))))  # the sharp sky/ground boundary
    dip = math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + 1000.0))
    expected = cam.cy + cam.fy * math.tan(pitch + dip)
    assert edge + 0.5 == pytest.approx(expected, abs=1.0)
    assert col[: edge - 5].min() > col[edge + 40:].max()  # sky brighter than ground


def test_recentred_canvas_shows_the_same_clouds(rng: np.random.Generator) -> None:
    sky = canvas(rng, clouds=0.5, cloud_drift_dps=0.0)
    R = ned_from_body(0.0, 0.05, math.radians(12.0)) @ R_BODY_FROM_CAM
    before = sky.render(R, 0.0).astype(float)
    sky._build(math.radians(12.0))
    after = sky.render(R, 0.0).astype(float)
    assert np.mean(np.abs(after - before)) < 1.5
    assert np.std(before) > 5  # there is texture to compare
