"""Own-ship point-mass dynamics for closed-loop simulation (outside the flight core).

The own-ship is a point mass flying coordinated turns at constant airspeed.
It follows a heading command and a climb-rate command through first-order
lags, within the limits of a bank angle, a bank rate and a climb rate.

Notes
-----
Per integration sub-step ``h`` (at most :attr:`OwnShip.max_substep_s`):

Heading loop (first-order response with time constant ``tau_heading_s``)::

    r_des   = wrap(psi_cmd - psi) / tau_heading_s              desired turn rate (rad/s)
    phi_des = clip(atan(r_des * V / g), -phi_max, phi_max)     coordinated turn, r = g tan(phi) / V
    phi    += clip(phi_des - phi, -p_max h, p_max h)           bank-rate limit p_max
    psi    += g tan(phi) / V * h

Climb loop (first-order, ``tau_climb_s``, limited to ``climb_limit_mps``)::

    hdot += (clip(hdot_cmd, -c_max, c_max) - hdot) * (1 - exp(-h / tau_climb_s))

Kinematics (NED; flight-path angle ``gamma = asin(hdot / V)``)::

    v = (V cos(gamma) cos(psi), V cos(gamma) sin(psi), -hdot)

The attitude is ``roll = phi``, ``pitch = gamma + pitch_trim``, ``yaw = psi``
(angle of attack and sideslip are neglected: a coordinated turn has none).
``None`` for a command holds the previous command (initially the starting
heading and level flight): the autopilot holds course.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.validate import check_range

G_MPS2 = 9.80665


@dataclass(frozen=True)
class OwnShipLimits:
    """Performance limits and response times of the own-ship autopilot.

    Attributes
    ----------
    bank_limit_deg : float
        Largest bank angle (turn rate ``g tan(phi_max) / V``).
    bank_rate_limit_dps : float
        Largest roll rate.
    climb_limit_mps : float
        Largest climb or descent rate.
    tau_heading_s, tau_climb_s : float
        Time constants of the heading and climb-rate responses.
    """

    bank_limit_deg: float = 30.0
    bank_rate_limit_dps: float = 20.0
    climb_limit_mps: float = 4.0
    tau_heading_s: float = 2.0
    tau_climb_s: float = 1.5

    def __post_init__(self) -> None:
        check_range("ownship.bank_limit_deg", self.bank_limit_deg, 0, 80, lo_open=True)
        check_range("ownship.bank_rate_limit_dps", self.bank_rate_limit_dps, 0, None, lo_open=True)
        check_range("ownship.climb_limit_mps", self.climb_limit_mps, 0, None)
        check_range("ownship.tau_heading_s", self.tau_heading_s, 0, None, lo_open=True)
        check_range("ownship.tau_climb_s", self.tau_climb_s, 0, None, lo_open=True)


class OwnShip:
    """Coordinated-turn point mass following heading and climb commands.

    Parameters
    ----------
    position_ned : (3,) array_like
        Start position (m); ``-position_ned[2]`` is the altitude.
    speed_mps : float
        Airspeed (constant).
    heading_rad : float
        Start heading (rad, from north, positive east).
    climb_mps : float
        Start altitude rate (positive up).
    limits : OwnShipLimits
        Bank, bank-rate and climb limits and response times.
    pitch_trim_rad : float
        Constant pitch added to the flight-path angle.

    Examples
    --------
    >>> s = OwnShip([0.0, 0.0, -300.0], 25.0, 0.0)
    >>> for _ in range(100):
    ...     s.step(0.1, None, None)
    >>> [round(float(v), 6) for v in s.position]
    [250.0, 0.0, -300.0]
    """

    max_substep_s = 0.02

    def __init__(
        self,
        position_ned: ArrayLike,
        speed_mps: float,
        heading_rad: float,
        climb_mps: float = 0.0,
        *,
        limits: OwnShipLimits = OwnShipLimits(),
        pitch_trim_rad: float = 0.0,
    ) -> None:
        check_range("ownship.speed_mps", speed_mps, 0, None, lo_open=True)
        self.limits = limits
        self.speed = float(speed_mps)
        self.position: NDArray[np.float64] = np.asarray(position_ned, dtype=float).reshape(3).copy()
        self.heading = float(heading_rad)
        self.bank = 0.0
        self.climb_rate = float(np.clip(climb_mps, -limits.climb_limit_mps, limits.climb_limit_mps))
        self.pitch_trim = float(pitch_trim_rad)
        self.heading_cmd = self.heading
        self.climb_cmd = self.climb_rate
        self.time_s = 0.0

    # ------------------------------------------------------------------ state
    @property
    def flight_path_angle(self) -> float:
        return math.asin(max(-1.0, min(1.0, self.climb_rate / self.speed)))

    @property
    def velocity(self) -> NDArray[np.float64]:
        """NED velocity (m/s)."""
        vh = self.speed * math.cos(self.flight_path_angle)
        return np.array([vh * math.cos(self.heading), vh * math.sin(self.heading), -self.climb_rate])

    @property
    def turn_rate(self) -> float:
        """Current turn rate ``g tan(phi) / V`` (rad/s)."""
        return G_MPS2 * math.tan(self.bank) / self.speed

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in radians of the airframe (yaw wrapped as :func:`wrap_pi`, on a float)."""
        return self.bank, self.flight_path_angle + self.pitch_trim, (self.heading + math.pi) % (2.0 * math.pi) - math.pi

    def copy(self) -> "OwnShip":
        other = OwnShip.__new__(OwnShip)
        other.__dict__.update(self.__dict__)
        other.position = self.position.copy()
        return other

    # ------------------------------------------------------------------ dynamics
    def step(self, dt: float, heading_cmd_rad: float | None = None, climb_cmd_mps: float | None = None) -> None:
        """Advance ``dt`` seconds under a heading command (rad) and a climb-rate command (m/s).

        ``None`` keeps the previous command (hold course / hold climb rate).
        """
        if dt < 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        if heading_cmd_rad is not None:
            self.heading_cmd = float(heading_cmd_rad)
        if climb_cmd_mps is not None:
            self.climb_cmd = float(climb_cmd_mps)
        lim = self.limits
        phi_max = math.radians(lim.bank_limit_deg)
        p_max = math.radians(lim.bank_rate_limit_dps)
        c_cmd = max(-lim.climb_limit_mps, min(lim.climb_limit_mps, self.climb_cmd))
        n = max(1, math.ceil(dt / self.max_substep_s - 1e-9))
        h = dt / n
        a_climb = 1.0 - math.exp(-h / lim.tau_climb_s)
        # the loop below is the Notes' equations on scalars (wrap as wrap_pi, velocity as the property);
        # the clips are written as comparisons, and the horizontal speed and the heading's cosine
        # and sine of one sub-step's end are those of the next one's start (the same floats)
        V, cmd, two_pi, pi = self.speed, self.heading_cmd, 2.0 * math.pi, math.pi
        tau_h, ph = lim.tau_heading_s, p_max * h
        psi, phi, c = self.heading, self.bank, self.climb_rate
        n_, e_, d_ = self.position.tolist()
        level = c == 0.0 and c_cmd == 0.0 and d_ != 0.0  # c stays +-0: |v| horizontal = V, d unchanged
        vh0 = V * math.cos(math.asin(max(-1.0, min(1.0, c / V))))
        cos0, sin0 = math.cos(psi), math.sin(psi)
        for _ in range(n):
            err = (cmd - psi + pi) % two_pi - pi
            a = math.atan(err / tau_h * V / G_MPS2)
            dphi = (-phi_max if a < -phi_max else (phi_max if a > phi_max else a)) - phi  # noqa: FURB136 (no call)
            phi += -ph if dphi < -ph else (ph if dphi > ph else dphi)  # noqa: FURB136 (no call)
            psi += G_MPS2 * math.tan(phi) / V * h
            cos1, sin1 = math.cos(psi), math.sin(psi)
            if level:
                c += (c_cmd - c) * a_climb
                n_ += 0.5 * (vh0 * cos0 + vh0 * cos1) * h
                e_ += 0.5 * (vh0 * sin0 + vh0 * sin1) * h
            else:
                c0 = c
                c += (c_cmd - c) * a_climb
                q = c / V
                vh1 = V * math.cos(math.asin(-1.0 if q < -1.0 else (1.0 if q > 1.0 else q)))  # noqa: FURB136 (no call)
                n_ += 0.5 * (vh0 * cos0 + vh1 * cos1) * h
                e_ += 0.5 * (vh0 * sin0 + vh1 * sin1) * h
                d_ += 0.5 * (-c0 + -c) * h
                vh0 = vh1
            cos0, sin0 = cos1, sin1
            self.time_s += h
        self.heading, self.bank, self.climb_rate = psi, phi, c
        self.position = np.array([n_, e_, d_])
