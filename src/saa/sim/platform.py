"""Platform motion: attitude jitter (vibration and gusts) and the IMU that records it.

Notes
-----
Jitter is closed form in time, so it can be evaluated at any instant (the
IMU samples it at shifted times). Per axis ``j`` (roll, pitch, yaw)::

    d_j(t) = sum_k a_jk sin(2 pi f_jk t + phi_jk)

with gust components (``f`` log-spaced over 0.05..2 Hz, amplitudes of a
first-order low-pass spectrum with a 0.5 Hz corner) carrying 70 % of the
variance and three vibration lines (4..12 Hz) 30 %. Amplitudes are scaled
so that the RMS of ``d_j`` (``sqrt(sum a^2 / 2)``) is exactly
``jitter_px / f`` rad for pitch and yaw, and half that for roll: an RMS image
motion of ``jitter_px`` pixels at the principal point.

IMU record for frame ``k`` at time ``t_k`` (time offset ``d``: the record lags
the image by ``d`` seconds; negative leads)::

    a_imu(t_k) = a_true(t_k - d) + b + e_k,   b ~ N(0, s_b^2) once,  e_k ~ N(0, s_e^2)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class Jitter:
    """Closed-form attitude jitter (rad) about roll, pitch and yaw.

    Examples
    --------
    >>> j = Jitter(1e-3, np.random.default_rng(0))
    >>> t = np.arange(0, 200, 0.01)
    >>> d = j.at(t)
    >>> [round(float(np.sqrt(np.mean(d[i] ** 2))) * 1e3, 1) for i in range(3)]
    [0.5, 1.0, 1.0]
    """

    def __init__(self, rms_rad: float, rng: np.random.Generator, *, roll_ratio: float = 0.5,
                 n_gust: int = 24, n_vib: int = 3, gust_share: float = 0.7) -> None:
        self.rms = float(rms_rad)
        freqs, amps, phases = [], [], []
        for j, target in enumerate((roll_ratio * self.rms, self.rms, self.rms)):
            fg = np.exp(np.linspace(math.log(0.05), math.log(2.0), n_gust)) * rng.uniform(0.9, 1.1, n_gust)
            ag = 1.0 / np.sqrt(1.0 + (fg / 0.5) ** 2) * np.sqrt(fg)  # equal log bins: a^2 ~ S(f) f
            fv = rng.uniform(4.0, 12.0, n_vib)
            av = np.ones(n_vib)
            ag *= math.sqrt(gust_share * 2.0 / np.sum(ag**2)) * target
            av *= math.sqrt((1.0 - gust_share) * 2.0 / np.sum(av**2)) * target
            freqs.append(np.concatenate([fg, fv]))
            amps.append(np.concatenate([ag, av]))
            phases.append(rng.uniform(0, 2 * math.pi, n_gust + n_vib))
        self.freq = np.array(freqs)
        self.amp = np.array(amps)
        self.phase = np.array(phases)

    def at(self, t: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """(3,) or (3, N) jitter (roll, pitch, yaw) in radians at time(s) ``t``."""
        tt = np.asarray(t, dtype=float)
        arg = 2 * math.pi * self.freq[..., None] * tt.reshape(-1)[None, None, :] + self.phase[..., None]
        d = np.sum(self.amp[..., None] * np.sin(arg), axis=1)
        return d[:, 0] if tt.ndim == 0 else d.reshape((3,) + tt.shape)


class Imu:
    """Attitude sensor: bias (drawn once), white noise, time offset.

    Parameters
    ----------
    noise_rad, bias_rad : float
        Standard deviations of the white noise and of the constant bias per axis.
    offset_s : float
        The record lags the image by this much (negative: leads).
    rng : numpy.random.Generator
    """

    def __init__(self, noise_rad: float, bias_rad: float, offset_s: float, rng: np.random.Generator) -> None:
        self.noise = float(noise_rad)
        self.offset_s = float(offset_s)
        self.rng = rng
        self.bias = rng.normal(0.0, 1.0, 3) * float(bias_rad)

    def measure(self, true_attitude: NDArray[np.float64]) -> NDArray[np.float64]:
        """``true + bias + noise`` (3,) radians (the caller samples ``true`` at ``t - offset``)."""
        return np.asarray(true_attitude, dtype=float) + self.bias + self.rng.normal(0.0, 1.0, 3) * self.noise
