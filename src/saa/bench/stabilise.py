"""Stabilisation benchmarks, and a small jittered-sky generator with exact truth.

The generator (:func:`jitter_flight`) is self-contained so that the
stabilisation proof and tests do not depend on the simulator: a procedural
cloud (or blue) sky lies on the image plane of a fixed reference attitude,
far away; each frame is that sky seen at a jittered attitude, through the
project's camera model (homography ``K R_cn(a_k) R_cn(a_ref)^T K^-1``), with
sensor noise and 8-bit quantisation. The IMU record is the true attitude plus
white noise, a constant bias and an optional time offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import Camera
from ..frame import Attitude, Frame
from . import BenchRow, time_ms


# ---------------------------------------------------------------------- sky
def cloud_sky(height: int, width: int, rng: np.random.Generator, *, coverage: float = 0.5,
              sky_dn: float = 140.0, gradient_dn: float = 30.0, cloud_dn: float = 70.0) -> NDArray[np.float32]:
    """A float32 sky: vertical brightness gradient plus fractal clouds (``coverage`` 0: blue sky)."""
    y = np.linspace(-1.0, 1.0, height, dtype=np.float32)[:, None]
    sky = sky_dn + gradient_dn * y + np.zeros((1, width), np.float32)
    if coverage <= 0:
        return sky.astype(np.float32)
    field_ = np.zeros((height, width), np.float32)
    amp = 1.0
    for octave in range(6):
        cells = 3 * 2 ** octave
        gh, gw = max(2, cells * height // max(height, width)), max(2, cells * width // max(height, width))
        g = rng.standard_normal((gh + 1, gw + 1)).astype(np.float32)
        field_ += amp * cv2.resize(g, (width, height), interpolation=cv2.INTER_CUBIC)
        amp *= 0.55
    field_ = (field_ - field_.mean()) / (field_.std() + 1e-9)
    thr = float(np.quantile(field_, 1.0 - coverage))
    dens = np.clip((field_ - thr) / 1.0, 0.0, 1.0)
    dens = dens * dens * (3.0 - 2.0 * dens)  # smoothstep: soft and hard edges
    return (sky + cloud_dn * dens).astype(np.float32)


def cam_from_ned(att: Attitude) -> NDArray[np.float64]:
    from ..stabilise.imu import cam_from_ned as _c
    return _c(att)


@dataclass
class JitterFlight:
    """A jittered sky flight: frames, true and measured attitudes."""

    camera: Camera
    frames: list[Frame]
    true_att: list[Attitude]
    ref_att: Attitude
    meta: dict[str, object] = field(default_factory=dict)

    def true_raw_to_frame(self, k: int, j: int) -> NDArray[np.float64]:
        """Homography raw frame ``k`` pixels -> frame ``j`` pixels."""
        from ..stabilise.imu import homography_between
        return homography_between(self.camera, self.true_att[k], self.true_att[j])


def jitter_attitudes(n: int, fps: float, rng: np.random.Generator, *, jitter_deg: float,
                     roll_jitter_deg: float, turn_dps: float = 0.0,
                     base: Attitude = Attitude(0.0, 0.0, 0.0), dt_offset_s: float = 0.0) -> list[Attitude]:
    """Attitudes: sums of sinusoids (0.4-6 Hz, random phases) with the given RMS per axis."""
    freqs = np.array([0.4, 1.3, 2.9, 6.1])
    ph = rng.uniform(0, 2 * np.pi, (3, len(freqs)))
    amp = np.array([1.0, 0.6, 0.35, 0.2])
    norm = math.sqrt(0.5 * float(np.sum(amp ** 2)))
    t = np.arange(n) / fps + dt_offset_s
    out = []
    rms = np.radians([roll_jitter_deg, jitter_deg, jitter_deg])
    for tk in t:
        v = (amp[None, :] * np.sin(2 * np.pi * freqs[None, :] * tk + ph)).sum(axis=1) / norm * rms
        out.append(Attitude(base.roll + v[0], base.pitch + v[1], base.yaw + v[2] + math.radians(turn_dps) * tk))
    return out


def jitter_flight(n_frames: int = 60, *, seed: int = 0, sky: str = "cloudy", width: int = 1024,
                  height: int = 768, hfov_deg: float = 51.0, fps: float = 15.0, jitter_deg: float = 0.1,
                  roll_jitter_deg: float = 0.05, turn_dps: float = 0.0, noise_dn: float = 2.0,
                  imu_noise_deg: float = 0.01, imu_bias_deg: float = 0.05, imu_offset_s: float = 0.0,
                  coverage: float = 0.5) -> JitterFlight:
    """A flight of ``n_frames`` jittered frames with exact truth (see the module docstring).

    ``sky`` is "cloudy" or "blue". ``imu_offset_s`` delays the IMU record: the
    attitude written for frame k is the true one at ``t_k - imu_offset_s``.
    """
    rng = np.random.default_rng(seed)
    cam = Camera.from_hfov(hfov_deg, width, height)
    att = jitter_attitudes(n_frames, fps, rng, jitter_deg=jitter_deg, roll_jitter_deg=roll_jitter_deg,
                           turn_dps=turn_dps)
    att_imu = jitter_attitudes(n_frames, fps, np.random.default_rng(seed), jitter_deg=jitter_deg,
                               roll_jitter_deg=roll_jitter_deg, turn_dps=turn_dps, dt_offset_s=-imu_offset_s)
    rng_rest = np.random.default_rng(seed + 1)
    max_ang = math.radians(4 * max(jitter_deg, roll_jitter_deg) + abs(turn_dps) * n_frames / fps)
    margin = int(math.ceil(cam.fx * math.tan(max_ang) + 0.5 * max_ang * math.hypot(width, height))) + 8
    tw, th = width + 2 * margin, height + 2 * margin
    tex = cloud_sky(th, tw, rng_rest, coverage=coverage if sky == "cloudy" else 0.0)
    ref = Attitude(0.0, 0.0, 0.0)
    K_tex = cam.K.copy()
    K_tex[0, 2] += margin
    K_tex[1, 2] += margin
    Kinv = np.linalg.inv(cam.K)
    bias = np.radians(imu_bias_deg) * rng_rest.standard_normal(3)
    frames = []
    for k, (a, ai) in enumerate(zip(att, att_imu)):
        H_tex_from_raw = K_tex @ cam_from_ned(ref) @ cam_from_ned(a).T @ Kinv
        img = cv2.warpPerspective(tex, H_tex_from_raw, (width, height),
                                  flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        img = img + rng_rest.normal(0.0, noise_dn, img.shape).astype(np.float32)
        u8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        e = np.radians(imu_noise_deg) * rng_rest.standard_normal(3) + bias
        meas = Attitude(ai.roll + e[0], ai.pitch + e[1], ai.yaw + e[2])
        frames.append(Frame(k, k / fps, u8, meas, f"jitter#{k}"))
    return JitterFlight(cam, frames, att, ref, {"sky": sky, "seed": seed, "jitter_deg": jitter_deg})


# ---------------------------------------------------------------------- bench
def run(quick: bool) -> list[BenchRow]:
    """Per-frame time of each stabiliser (estimate + warp) on a jittered cloudy 1024x768 flight."""
    from ..stabilise import StabiliseConfig, Stabiliser

    fl = jitter_flight(8, seed=3, sky="cloudy")
    rows = []
    repeat = 10 if quick else 60
    for label, cfg in (
        ("prc (translation) + warp", StabiliseConfig(method="prc", prc_rotation=False)),
        ("prc (translation + rotation) + warp", StabiliseConfig(method="prc")),
        ("flow (LK level 1) + warp", StabiliseConfig(method="flow")),
        ("imu + warp", StabiliseConfig(method="imu")),
        ("auto (prc+imu) + warp", StabiliseConfig(method="auto")),
    ):
        st = Stabiliser(cfg, fl.camera)
        st.step(fl.frames[0])
        i = [1]

        def one() -> None:
            st.step(fl.frames[i[0]])
            i[0] = 1 + i[0] % (len(fl.frames) - 1)

        ms = time_ms(one, repeat=repeat, warmup=3)
        goal = {"prc": "goal >= 500 fps", "flow": "goal >= 100 fps"}.get(cfg.method, "")
        rows.append(BenchRow("stabilise", label, ms, note=goal))
    img = fl.frames[1].image
    M = np.array([[1.0, 0.001, 2.3], [-0.001, 1.0, 1.7]])
    rows.append(BenchRow("stabilise", "warpAffine alone (bilinear, replicate)",
                         time_ms(lambda: cv2.warpAffine(img, M, (img.shape[1], img.shape[0]),
                                                        flags=cv2.INTER_LINEAR,
                                                        borderMode=cv2.BORDER_REPLICATE), repeat=repeat)))
    return rows


def frames_iter(fl: JitterFlight) -> Iterator[Frame]:
    """The flight's frames (convenience)."""
    return iter(fl.frames)
