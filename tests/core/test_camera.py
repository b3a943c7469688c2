"""Camera model: round trips, the optical axis at the principal point, FOV at the edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.errors import ConfigError


@pytest.fixture(params=["hfov", "distorted"])
def cam(request: pytest.FixtureRequest) -> Camera:
    if request.param == "hfov":
        return Camera.from_hfov(51.0, 1024, 768)
    return Camera(1024, 768, 1000.0, 1010.0, 500.3, 390.7, (-0.12, 0.03, 0.0005, -0.0003, 0.0))


def test_principal_point_is_optical_axis(cam: Camera) -> None:
    lam, dl = cam.pixel_to_los([cam.cx], [cam.cy])
    assert abs(lam[0]) < 1e-12 and abs(dl[0]) < 1e-12
    x, y = cam.los_to_pixel(0.0, 0.0)
    assert x == pytest.approx(cam.cx, abs=1e-9) and y == pytest.approx(cam.cy, abs=1e-9)


def test_pixel_los_round_trip(cam: Camera, rng: np.random.Generator) -> None:
    x = rng.uniform(-0.5, 1023.5, 500)
    y = rng.uniform(-0.5, 767.5, 500)
    lam, dl = cam.pixel_to_los(x, y)
    x2, y2 = cam.los_to_pixel(lam, dl)
    np.testing.assert_allclose(x2, x, atol=1e-6)
    np.testing.assert_allclose(y2, y, atol=1e-6)


def test_eq_10_4_written_out() -> None:
    cam = Camera.from_hfov(17.0, 1024, 768)
    u, v = 700.25, 100.5
    lam, dl = cam.pixel_to_los([u], [v])
    assert lam[0] == pytest.approx(math.atan((u - cam.cx) / cam.fx))
    assert dl[0] == pytest.approx(math.atan(-(v - cam.cy) / cam.fy))
    assert lam[0] > 0 and dl[0] > 0  # right of and above the centre


def test_fov_at_image_edges() -> None:
    cam = Camera.from_hfov(51.0, 1024, 768)
    lam, _ = cam.pixel_to_los([-0.5, 1023.5], [cam.cy, cam.cy])
    np.testing.assert_allclose(np.degrees(lam), [-25.5, 25.5], atol=1e-9)
    assert cam.hfov_deg == pytest.approx(51.0)
    # vertical FOV follows from square pixels: 2 atan(384 / f)
    assert cam.vfov_deg == pytest.approx(math.degrees(2 * math.atan(384 / cam.fx)))


def test_project_matches_los(cam: Camera, rng: np.random.Generator) -> None:
    pts = np.column_stack([rng.uniform(-300, 300, 50), rng.uniform(-200, 200, 50), rng.uniform(500, 3000, 50)])
    x, y, vis = cam.project(pts)
    lam, dl = cam.pixel_to_los(x, y)
    np.testing.assert_allclose(lam, np.arctan2(pts[:, 0], pts[:, 2]), atol=1e-7)
    np.testing.assert_allclose(dl, np.arctan2(-pts[:, 1], pts[:, 2]), atol=1e-7)
    # behind the camera: not visible
    _, _, vis_back = cam.project([[0.0, 0.0, -10.0]])
    assert not vis_back[0]


def test_los_vector_is_unit_and_points_right(cam: Camera) -> None:
    v = cam.los_vector([cam.cx + 100], [cam.cy])
    assert np.linalg.norm(v[0]) == pytest.approx(1.0)
    assert v[0, 0] > 0 and abs(v[0, 1]) < 1e-3


@pytest.mark.parametrize("hfov", [0.0, -5.0, 180.0, float("nan")])
def test_bad_fov_rejected(hfov: float) -> None:
    with pytest.raises(ConfigError, match="hfov_deg"):
        Camera.from_hfov(hfov, 640, 480)
