"""Procedural sky: brightness gradient toward the horizon, seeded clouds, optional ground.

The sky is rendered once per flight onto a *canvas*: the image of a virtual
level pinhole camera (same focal length, scaled down only when the canvas
would be too large) looking along a reference heading, much wider than the
real field of view. Each frame is one perspective warp of the canvas, the
homography of a pure rotation (the sky and clouds are at infinity)::

    p_canvas ~ K_c  R_ref<-cam  K^-1  p_image

so roll, pitch, jitter and turns move the background exactly as the camera
model says. Clouds drift by a slow rotation of the reference about the vertical.

Notes
-----
Sky luminance as a function of the elevation above the visible horizon
``e = el + dip`` (dip = ``acos(R_E / (R_E + h))``)::

    L(e) = L_z + (L_h - L_z) exp(-e / e0)                 e >= 0, e0 = 10 deg

Below the horizon, with ground, aerial perspective blends the ground texture
``G`` into the horizon haze with a step of a quarter of the contrast at the horizon,
``L = L_h + (G - L_h) (1/4 + 3/4 (1 - exp(e / e_g)))``, ``e_g = 1 deg``; without ground
the haze continues, slightly darker.

Clouds: multi-octave value noise ``n`` (random grids up-sampled bicubically,
amplitude halving per octave, cells twice as wide as tall), threshold ``t`` the
``1 - coverage`` quantile of ``n``, opacity ``alpha = smoothstep(clip((n - t) / w + 1/2, 0, 1))``
(1/2 at ``n = t``, so the covered fraction, ``alpha > 1/2``, equals the coverage). The edge width ``w`` varies over the sky with another noise
field, giving hard edges in some places and soft ones in others. The layer lies
``cloud_base_m`` above the own-ship and the noise lives on that plane, so clouds
shrink toward the horizon; their contrast fades with the slant distance ``d``
by Koschmieder's law, ``L = L_sky + alpha tau (L_cloud - L_sky)``,
``tau = exp(-3.912 d / (8 V_met))`` (the slant path is taken to be eight times
clearer than the horizontal one). ``alpha`` itself (the occlusion mask) is not faded.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.geometry import R_BODY_FROM_CAM, rot_z
from .encounter import Scenario

EARTH_RADIUS_M = 6_371_000.0
#: Slant visibility toward the cloud base, in units of the (horizontal) meteorological visibility.
SLANT_VIS = 8.0
#: Largest canvas (pixels) before the canvas resolution is reduced.
MAX_CANVAS_PX = 5_000_000


class PlaneNoise:
    """Tileable multi-octave value noise on a horizontal plane (metres), band-limited per pixel.

    Octave ``k`` has cells of ``cell_m / 2^k`` metres (random tileable grids,
    bicubic interpolation, each octave turned and shifted at random) and
    amplitude ``persistence^k``. Seen in perspective, an octave whose cells are
    smaller than the pixel footprint would alias; its weight
    ``clip(cell / footprint - 1, 0, 1)`` fades it out, so the clouds and the
    ground grow smooth toward the horizon as real ones do.
    """

    def __init__(self, rng: np.random.Generator, cell_m: float, octaves: int, *,
                 persistence: float = 0.5, grid: int = 128) -> None:
        self.grid = grid
        self.grids = [rng.random((grid, grid), dtype=np.float32) - np.float32(0.5) for _ in range(octaves)]
        self.cells = [cell_m / 2.0**k for k in range(octaves)]
        self.amps = [persistence**k for k in range(octaves)]
        self.turn = rng.uniform(0, 2 * math.pi, octaves)
        self.shift = rng.uniform(0, grid, (octaves, 2))

    def sample(self, X: NDArray[np.float32], Y: NDArray[np.float32], footprint_m: NDArray[np.float32]) -> NDArray[np.float32]:
        """Noise at plane points ``(X, Y)`` (metres, float32) seen with a pixel footprint (metres)."""
        out = np.zeros(X.shape, np.float32)
        n = np.float32(self.grid)
        for G, c, a, th, sh in zip(self.grids, self.cells, self.amps, self.turn, self.shift):
            w = cv2.subtract(cv2.divide(np.float32(c), footprint_m), 1.0)
            np.clip(w, 0.0, 1.0, out=w)
            if not w.any():
                continue
            u = cv2.addWeighted(X, math.cos(th) / c, Y, -math.sin(th) / c, float(sh[0]))
            v = cv2.addWeighted(X, math.sin(th) / c, Y, math.cos(th) / c, float(sh[1]))
            np.fmod(u, n, out=u)
            np.fmod(v, n, out=v)
            u += n  # fmod keeps the sign: shift into [0, 2n), BORDER_WRAP does the rest
            v += n
            val = cv2.remap(G, u, v, cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)
            cv2.multiply(val, w, dst=val)
            cv2.scaleAdd(val, a, out, dst=out)
        return out


def _smoothstep(x: NDArray[np.float32]) -> NDArray[np.float32]:
    np.clip(x, 0.0, 1.0, out=x)
    return x * x * (np.float32(3.0) - np.float32(2.0) * x)


class SkyCanvas:
    """The flight's sky, rendered once; :meth:`render` warps it for one camera attitude.

    Parameters
    ----------
    scn : Scenario
        Sky settings (``clouds``, ``horizon``, ``sky_*_grey``, ``ground_grey``, ``cloud_drift_dps``).
    camera : Camera
        The real camera (its focal length sets the canvas resolution).
    rng : numpy.random.Generator
        Seeded generator (clouds and ground texture).
    yaw_ref : float
        Reference heading of the canvas (rad).
    """

    def __init__(self, scn: Scenario, camera: Camera, rng: np.random.Generator, yaw_ref: float) -> None:
        self.scn = scn
        self.camera = camera
        self.rng = rng
        self.drift = math.radians(scn.cloud_drift_dps)
        f = camera.fx
        self.half_w = min(math.radians(camera.hfov_deg / 2 + 25.0), math.radians(72.0))
        self.half_h = min(math.radians(camera.vfov_deg / 2 + 15.0), math.radians(65.0))
        need_w = 2 * f * math.tan(self.half_w)
        need_h = 2 * f * math.tan(self.half_h)
        self.scale = max(1.0, math.sqrt(need_w * need_h / MAX_CANVAS_PX))
        self.q = 2  # noise fields are computed at 1/q resolution (then up-sampled before thresholding)
        self.wc = int(math.ceil(need_w / self.scale / self.q)) * self.q
        self.hc = int(math.ceil(need_h / self.scale / self.q)) * self.q
        self.fc = f / self.scale
        self.K_c = np.array([[self.fc, 0, (self.wc - 1) / 2], [0, self.fc, (self.hc - 1) / 2], [0, 0, 1.0]])
        self.K_inv = np.linalg.inv(camera.K)
        self.regenerations = 0
        self._cloud_stats: tuple[float, float, float] | None = None
        # noise fields live on world planes, so a re-centred canvas shows the same clouds
        self.cloud_noise = PlaneNoise(rng, 2400.0, 8)
        self.edge_noise = PlaneNoise(rng, 5000.0, 2)
        self.detail_noise = PlaneNoise(rng, 150.0, 3)
        self.ground_noise = PlaneNoise(rng, 600.0, 7, persistence=0.6)
        self._build(yaw_ref)

    # ------------------------------------------------------------------ build
    def _plane(self, el: NDArray[np.float32], az: NDArray[np.float32], height_m: float,
               el_min: float, px_rad: float) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
        """Plane coordinates (m) seen at elevation ``el`` (or depression) from ``height_m``; footprint.

        The footprint is the radial extent of a pixel of ``px_rad`` radians: ``h px / sin(e)^2``.
        """
        e = np.maximum(el, np.float32(el_min))
        r = (height_m / np.tan(e)).astype(np.float32)
        a = az + np.float32(self.yaw_ref)
        fp = (np.float32(height_m * px_rad) / (np.sin(e) ** 2)).astype(np.float32)
        return r * np.cos(a), r * np.sin(a), fp

    def _build(self, yaw_ref: float) -> None:
        scn = self.scn
        self.yaw_ref = float(yaw_ref)
        hc, wc, fc, q = self.hc, self.wc, self.fc, self.q
        cx, cy = self.K_c[0, 2], self.K_c[1, 2]
        dip = math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + scn.own_alt_m))
        # full resolution only for the sharp horizon: el = 0 on the row v_h(u) of each column
        xn = (np.arange(wc) - cx) / fc
        v_h = cy + fc * math.tan(dip) * np.sqrt(1.0 + xn * xn)
        above = np.arange(hc, dtype=np.float32)[:, None] < v_h.astype(np.float32)[None, :]
        # smooth fields on a grid q times coarser, aligned with cv2.resize's pixel centres
        xq = ((np.arange(wc // q, dtype=np.float32) * q + (q - 1) / 2 - cx) / fc)[None, :]
        yq = ((np.arange(hc // q, dtype=np.float32) * q + (q - 1) / 2 - cy) / fc)[:, None]
        elq = np.arctan(-yq / np.sqrt(1.0 + xq * xq)) + np.float32(dip)
        azq = np.broadcast_to(np.arctan(xq), elq.shape).astype(np.float32)
        px = q / fc

        def up(a: NDArray[np.float32]) -> NDArray[np.float32]:
            return cv2.resize(np.asarray(a, np.float32), (wc, hc), interpolation=cv2.INTER_CUBIC)

        e0 = np.float32(math.radians(10.0))
        lh, lz = np.float32(scn.sky_horizon_grey), np.float32(scn.sky_zenith_grey)
        el_hi = np.maximum(elq, 0)
        el_lo = np.minimum(elq, 0)
        sky = up(lz + (lh - lz) * np.exp(-el_hi / e0))
        if scn.horizon:
            X, Y, fp = self._plane(-elq, azq, max(scn.own_alt_m, 10.0), math.radians(0.05), px)
            ground = np.float32(scn.ground_grey) * (1.0 + 0.9 * self.ground_noise.sample(X, Y, fp))
            low = lh + (ground - lh) * (0.25 + 0.75 * (1 - np.exp(el_lo / np.float32(math.radians(1.0)))))
        else:
            low = lh - 0.3 * (lh - lz) * (1 - np.exp(el_lo / e0))
        np.copyto(sky, up(low), where=~above)
        alpha = np.zeros((hc, wc), np.float32)
        if scn.clouds > 0 and above.any():
            X, Y, fp = self._plane(elq, azq, scn.cloud_base_m, math.radians(0.2), px)
            nq = self.cloud_noise.sample(X, Y, fp)
            sq = self.edge_noise.sample(X, Y, fp)
            if self._cloud_stats is None:  # fixed at the first build: a re-centred canvas keeps the clouds
                sel = nq[elq >= 0]
                sub = sel.ravel()[:: max(1, sel.size // 400_000)]
                sd = float(np.std(sub)) or 1.0
                t = float(np.quantile(sub, 1.0 - scn.clouds)) if scn.clouds < 1 else float(sub.min()) - sd
                self._cloud_stats = (sd, t, float(np.std(sq)) or 1.0)
            sd, t, s_sd = self._cloud_stats
            sq = np.clip(sq / (2.5 * s_sd) + 0.5, 0, 1)
            inv_w = up(1.0 / (sd * (0.01 + 0.8 * sq**3)))  # edge width: hard where s is small, soft where large
            thick = np.clip((nq - t) / (1.5 * sd), 0, 1)
            lc = min(250.0, float(lh) + 35.0)
            cloud = up(lc - 55.0 * thick * (0.5 + sq) + 25.0 * self.detail_noise.sample(X, Y, fp))
            fade = up(_smoothstep((elq / np.float32(math.radians(0.3))).astype(np.float32)))
            # aerial perspective: distant clouds fade into the haze (slant visibility SLANT_VIS x horizontal)
            d = scn.cloud_base_m / np.sin(np.maximum(elq, np.float32(math.radians(0.2))))
            tau = up(np.exp(-3.912 * d / (SLANT_VIS * scn.visibility_m)))
            n = up(nq)
            cv2.subtract(n, t, dst=n)
            cv2.multiply(n, inv_w, dst=n)
            cv2.add(n, 0.5, dst=n)
            alpha = _smoothstep(n)
            cv2.multiply(alpha, np.clip(fade, 0, 1), dst=alpha)
            alpha[~above] = 0.0
            cv2.subtract(cloud, sky, dst=cloud)
            cv2.multiply(cloud, alpha, dst=cloud)
            cv2.multiply(cloud, tau, dst=cloud)
            cv2.add(sky, cloud, dst=sky)
        self.luminance = np.ascontiguousarray(sky, dtype=np.float32)
        self.alpha = np.ascontiguousarray(alpha, dtype=np.float32)

    # ------------------------------------------------------------------ per frame
    def homography(self, R_ned_from_cam: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        """Image pixel -> canvas pixel homography for a camera attitude at time ``t``."""
        R_ned_from_ref = rot_z(self.yaw_ref + self.drift * t) @ R_BODY_FROM_CAM
        return self.K_c @ (R_ned_from_ref.T @ R_ned_from_cam) @ self.K_inv

    def ensure_in_view(self, R_ned_from_cam: NDArray[np.float64], t: float) -> bool:
        """Re-centre the canvas when the view has turned near its edge (same clouds). True if rebuilt."""
        axis = (rot_z(self.yaw_ref + self.drift * t) @ R_BODY_FROM_CAM).T @ R_ned_from_cam[:, 2]
        off = abs(math.atan2(axis[0], axis[2]))
        if off > self.half_w - math.radians(self.camera.hfov_deg / 2 + 3.0) or axis[2] <= 0:
            fwd = R_ned_from_cam[:, 2]
            self.regenerations += 1
            self._build(math.atan2(fwd[1], fwd[0]) - self.drift * t)  # same world clouds, new centre
            return True
        return False

    def render(self, R_ned_from_cam: NDArray[np.float64], t: float, out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """The background image (H, W) float32 grey levels for this attitude."""
        H = self.homography(R_ned_from_cam, t)
        cam = self.camera
        return cv2.warpPerspective(self.luminance, H, (cam.width, cam.height), dst=out,
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REFLECT101)

    def alpha_patch(self, R_ned_from_cam: NDArray[np.float64], t: float, x0: int, y0: int, w: int, h: int) -> NDArray[np.float32]:
        """Cloud opacity (h, w) over an image patch whose top-left pixel is (x0, y0)."""
        H = self.homography(R_ned_from_cam, t) @ np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])
        return cv2.warpPerspective(self.alpha, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REFLECT101)
