"""Sensor model: vignetting, read and shot noise, 8-bit quantisation; the SNR definition.

Notes
-----
Noise (grey levels), for the noise-free pixel value ``I`` (after vignetting)::

    sigma_n(I)^2 = sigma_read^2 + g * I          (g: shot-noise gain, grey levels per grey level)
    y = saturate_uint8(round(I + sigma_n(I) * z)),   z ~ N(0, 1) i.i.d.

Vignetting (strength ``v`` in [0, 1], off-axis angle ``theta`` of the pixel)::

    V = 1 - v + v cos^4(theta)

Signal-to-noise ratio of a target in one frame (written to ``truth.csv``)::

    snr    = max_pixels |I_with_target - I_without_target| / sigma_n(B)
    snr_db = 20 log10(snr)

the peak target contrast in grey levels (after blur, pixel integration,
atmosphere, occlusion and vignetting, before noise and quantisation) over the
noise standard deviation of the background ``B`` at the peak pixel. SNR 4 is
12 dB, SNR 2 is 6 dB (the 12 / 6 dB track-before-detect envelope of Davey et
al. 2008).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera


def snr_db(snr: float) -> float:
    """``20 log10(snr)``; ``-inf`` for zero."""
    return 20.0 * math.log10(snr) if snr > 0 else float("-inf")


def vignetting_map(camera: Camera, strength: float) -> NDArray[np.float32]:
    """``1 - v + v cos^4(theta)`` per pixel, (H, W) float32."""
    x = (np.arange(camera.width, dtype=np.float32) - camera.cx) / camera.fx
    y = (np.arange(camera.height, dtype=np.float32) - camera.cy) / camera.fy
    r2 = x[None, :] ** 2 + y[:, None] ** 2
    cos4 = 1.0 / (1.0 + r2) ** 2
    return (1.0 - strength + strength * cos4).astype(np.float32)


class Sensor:
    """Adds noise to a clean float32 image and quantises it to uint8 (fast path, cv2 kernels).

    Parameters
    ----------
    camera : Camera
    read_noise_grey, shot_gain : float
        ``sigma_read`` and ``g`` above.
    vignetting : float
        Strength ``v`` (0 disables it).
    rng : numpy.random.Generator
        Noise stream. Each frame draws one 31-bit seed from it and fills a preallocated
        float32 buffer with OpenCV's Ziggurat normals (``cv2.setRNGSeed`` + ``cv2.randn``,
        about 4x faster than numpy's generators at 1024x768); the result depends only on
        the seed, whatever else uses OpenCV's random generator.
    """

    def __init__(self, camera: Camera, read_noise_grey: float, shot_gain: float, vignetting: float,
                 rng: np.random.Generator) -> None:
        self.camera = camera
        self.read_var = float(read_noise_grey) ** 2
        self.gain = float(shot_gain)
        self.vignette = vignetting_map(camera, vignetting) if vignetting > 0 else None
        self.rng = rng
        self._z = np.empty(camera.shape, np.float32)
        self._sd = np.empty(camera.shape, np.float32)

    def noise_sd(self, level: float | NDArray[np.float32]) -> float | NDArray[np.float32]:
        """``sigma_n`` for a noise-free level (grey)."""
        return np.sqrt(self.read_var + self.gain * np.maximum(level, 0.0))

    def vignette_at(self, x0: int, y0: int, w: int, h: int) -> NDArray[np.float32] | float:
        return 1.0 if self.vignette is None else self.vignette[y0:y0 + h, x0:x0 + w]

    def draw_normals(self, out: NDArray[np.float32]) -> NDArray[np.float32]:
        """Fill ``out`` with standard normals from this sensor's stream (deterministic)."""
        cv2.setRNGSeed(int(self.rng.integers(1, 2**31 - 1)))
        cv2.randn(out, 0.0, 1.0)
        return out

    def expose(self, clean: NDArray[np.float32]) -> NDArray[np.uint8]:
        """Vignetting (in place on ``clean``), noise and quantisation -> uint8 image."""
        if self.vignette is not None:
            cv2.multiply(clean, self.vignette, dst=clean)
        if self.read_var == 0 and self.gain == 0:
            return cv2.add(clean, 0.0, dtype=cv2.CV_8U)
        z = self.draw_normals(self._z)
        if self.gain > 0:  # sd = sqrt(read^2 + g I): the clean image is >= 0 (contrast >= -1)
            sd = cv2.addWeighted(clean, self.gain, clean, 0.0, self.read_var, dst=self._sd)
            cv2.sqrt(sd, dst=sd)
            cv2.multiply(z, sd, dst=z)
        else:
            cv2.multiply(z, math.sqrt(self.read_var), dst=z)
        return cv2.add(z, clean, dtype=cv2.CV_8U)
