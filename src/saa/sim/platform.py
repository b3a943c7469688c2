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

    a_imu(t_k) = F(a_true(t_k - d), t_k) + b + e_k,   b ~ N(0, s_b^2) once,  e_k ~ N(0, s_e^2)

Random walk (:class:`Walk`): pitch and yaw take independent Gaussian steps of
``step_px / f`` rad RMS per frame, linearly interpolated between 4 knots per
frame, plus a roll oscillation ``A sin(2 pi f_r t + phi)``.

IMU faults ``F`` (``IMU_FAULTS``): ``sign-roll``, ``sign-pitch``,
``sign-roll-pitch`` (angles reported with the wrong sign), ``mount-90``
(the unit mounted turned 90 deg about yaw: ``R_reported = R_true Rz(90 deg)``),
``boresight-D`` (turned by D deg about the roll axis: ``R_true Rx(D)``),
``offset-S`` (an extra record lag of S seconds, e.g. ``offset-0.08``),
``bias`` (an uncompensated gyro bias: the attitude drifts by
``(0.3, -0.4, 0.5)`` deg/s), ``dropout`` (25 % of records missing, NaN, in
bursts of 3 frames) and ``frozen`` (the record stuck for 2 s in every 4 s).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from ..core.geometry import euler_from_matrix, ned_from_body, rot_x, rot_z

IMU_FAULTS = ("sign-roll", "sign-pitch", "sign-roll-pitch", "mount-90", "boresight-D", "offset-S", "bias", "dropout",
              "frozen")
BIAS_DPS = (0.3, -0.4, 0.5)


def check_fault(name: str, fault: str) -> None:
    """Raise ConfigError unless ``fault`` is "" or one of :data:`IMU_FAULTS` (``offset-S``: a number)."""
    if fault == "" or fault in IMU_FAULTS and fault not in ("offset-S", "boresight-D"):
        return
    for head, lim in (("offset-", 1.0), ("boresight-", 20.0)):
        if fault.startswith(head):
            try:
                v = float(fault[len(head):])
            except ValueError:
                v = math.nan
            if math.isfinite(v) and abs(v) <= lim:
                return
    raise ConfigError(f"{name}: must be one of {', '.join(IMU_FAULTS)} (offset-S with |S| <= 1 s, boresight-D "
                      f"with |D| <= 20 deg), got {fault!r}")


def fault_offset_s(fault: str) -> float:
    """The extra record lag of an ``offset-S`` fault (0 otherwise)."""
    return float(fault[len("offset-"):]) if fault.startswith("offset-") else 0.0


def apply_fault(fault: str, att: NDArray[np.float64], t: float, k: int) -> NDArray[np.float64]:
    """The attitude (roll, pitch, yaw) rad the faulty IMU reports for true ``att`` at time ``t``, frame ``k``.

    ``frozen`` is applied by :class:`Imu` (it needs the last record); NaN marks a dropped record.
    """
    a = np.asarray(att, dtype=float).copy()
    if fault == "sign-roll":
        a[0] = -a[0]
    elif fault == "sign-pitch":
        a[1] = -a[1]
    elif fault == "sign-roll-pitch":
        a[:2] = -a[:2]
    elif fault == "mount-90":
        a = np.array(euler_from_matrix(ned_from_body(*a) @ rot_z(math.pi / 2)))
    elif fault.startswith("boresight-"):
        d = math.radians(float(fault[len("boresight-"):]))
        a = np.array(euler_from_matrix(ned_from_body(*a) @ rot_x(d)))
    elif fault == "bias":
        a = a + np.radians(BIAS_DPS) * t
    elif fault == "dropout" and (k // 3) % 4 == 3:
        a[:] = np.nan
    return a


class Walk:
    """Random walk of pitch and yaw plus a roll oscillation (rad), see the module docstring.

    Examples
    --------
    >>> w = Walk(2e-3, 0.01, 0.3, 15.0, 10.0, np.random.default_rng(0))
    >>> w.at(np.array([0.0])).shape
    (3, 1)
    """

    def __init__(self, step_rad: float, roll_amp_rad: float, roll_hz: float, fps: float, duration_s: float,
                 rng: np.random.Generator) -> None:
        dt = 0.25 / fps
        n = int(math.ceil((duration_s + 4.0) / dt)) + 2
        self.t = np.arange(n) * dt - 2.0  # from 2 s before the start
        steps = rng.standard_normal((2, n)) * step_rad * 0.5  # 4 knots per frame: sqrt(4) * 0.5 = 1 step
        self.walk = np.cumsum(steps, axis=1)
        self.walk -= self.walk[:, [int(2.0 / dt)]]
        self.roll_amp = roll_amp_rad
        self.roll_hz = roll_hz
        self.roll_phase = float(rng.uniform(0, 2 * math.pi))

    def at(self, t: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """(3,) or (3, N) (roll, pitch, yaw) offsets at time(s) ``t``."""
        tt = np.asarray(t, dtype=float)
        flat = tt.reshape(-1)
        out = np.empty((3, flat.size))
        out[0] = self.roll_amp * np.sin(2 * math.pi * self.roll_hz * flat + self.roll_phase)
        out[1] = np.interp(flat, self.t, self.walk[0])
        out[2] = np.interp(flat, self.t, self.walk[1])
        return out[:, 0] if tt.ndim == 0 else out.reshape((3,) + tt.shape)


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

    def __init__(self, noise_rad: float, bias_rad: float, offset_s: float, rng: np.random.Generator,
                 fault: str = "") -> None:
        check_fault("imu fault", fault)
        self.noise = float(noise_rad)
        self.fault = fault
        self.offset_s = float(offset_s) + fault_offset_s(fault)
        self.rng = rng
        self.bias = rng.normal(0.0, 1.0, 3) * float(bias_rad)
        self._last: NDArray[np.float64] | None = None

    def measure(self, true_attitude: NDArray[np.float64], t: float = 0.0, k: int = 0) -> NDArray[np.float64]:
        """``F(true) + bias + noise`` (3,) radians (the caller samples ``true`` at ``t - offset``)."""
        e = self.bias + self.rng.normal(0.0, 1.0, 3) * self.noise
        a = apply_fault(self.fault, np.asarray(true_attitude, dtype=float), t, k) + e
        if self.fault == "frozen" and t % 4.0 >= 2.0 and self._last is not None:
            return self._last.copy()
        self._last = a.copy()
        return a
