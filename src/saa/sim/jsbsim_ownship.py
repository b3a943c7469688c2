"""Own-ship flown by JSBSim (a Cessna 172, ``c172x``, and its own autopilot).

JSBSim (https://jsbsim.sourceforge.net, the ``jsbsim`` package) integrates the
six-degree-of-freedom equations of motion with the aircraft's aerodynamic,
propulsion and mass tables at 120 Hz. The ``c172x`` model ships with a heading
hold (roll PID on the heading error) and an altitude hold (pitch PID on the
altitude error); the avoidance commands drive them:

- heading command ``psi_cmd`` (rad) -> ``ap/heading_setpoint`` (deg);
- climb-rate command ``c`` (m/s): the altitude setpoint leads the current altitude
  by ``c * lead_s`` while ``c != 0``; with ``c = 0`` it holds the last setpoint
  (initially the starting altitude).

The aircraft is trimmed for straight and level flight at the starting airspeed
(``simulation/do_simple_trim``) and its engine runs with the trim throttle. The
position is the integral of JSBSim's NED velocity (flat earth about the start,
the encounter's 2-5 km make the curvature negligible). The class duck-types
:class:`saa.sim.ownship.OwnShip` (``position``, ``velocity``, ``heading``, ``bank``,
``attitude()``, ``step()``) so the closed-loop World and the Simulator fly it.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

FT = 0.3048
KT = 0.514444


def available() -> bool:
    """True when the ``jsbsim`` package imports."""
    try:
        import jsbsim  # noqa: F401
    except ImportError:
        return False
    return True


class JsbsimOwnShip:
    """A C172 in JSBSim following heading and climb-rate commands through its autopilot."""

    def __init__(self, position_ned: ArrayLike, speed_mps: float, heading_rad: float, *,
                 aircraft: str = "c172x", lead_s: float = 10.0) -> None:
        import jsbsim

        jsbsim.FGJSBBase().debug_lvl = 0  # no start-up banner
        self.fdm = fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        if not fdm.load_model(aircraft):
            raise RuntimeError(f"JSBSim: cannot load aircraft {aircraft!r}")
        fdm.set_output_filename(0, os.devnull)   # the aircraft's output directive: no CSV in the cwd
        self.position: NDArray[np.float64] = np.asarray(position_ned, float).reshape(3).copy()
        alt_ft = -self.position[2] / FT
        fdm["ic/h-sl-ft"] = alt_ft
        fdm["ic/vt-kts"] = speed_mps / KT
        fdm["ic/psi-true-deg"] = math.degrees(heading_rad)
        fdm["ic/lat-geod-deg"] = 45.0
        fdm["ic/long-gc-deg"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm["simulation/do_simple_trim"] = 1
        fdm["ap/heading_hold"] = 1
        fdm["ap/altitude_hold"] = 1
        fdm["ap/attitude_hold"] = 0
        self.alt_setpoint_ft = alt_ft
        fdm["ap/altitude_setpoint"] = alt_ft
        fdm["ap/heading_setpoint"] = math.degrees(heading_rad)
        self.lead_s = float(lead_s)
        self.dt = float(fdm.get_delta_t())
        self._debt = 0.0
        self._heading0 = float(heading_rad)
        self.heading = float(heading_rad)
        self.time_s = 0.0

    @property
    def velocity(self) -> NDArray[np.float64]:
        f = self.fdm
        return np.array([f["velocities/v-north-fps"], f["velocities/v-east-fps"], f["velocities/v-down-fps"]]) * FT

    @property
    def speed(self) -> float:
        return float(self.fdm["velocities/vt-fps"]) * FT

    @property
    def bank(self) -> float:
        return float(self.fdm["attitude/phi-rad"])

    @property
    def altitude_m(self) -> float:
        return float(-self.position[2])

    def attitude(self) -> tuple[float, float, float]:
        f = self.fdm
        return float(f["attitude/phi-rad"]), float(f["attitude/theta-rad"]), float(f["attitude/psi-rad"])

    def step(self, dt: float, heading_cmd_rad: float | None = None, climb_cmd_mps: float | None = None) -> None:
        """Advance ``dt`` s (in JSBSim's 1/120 s steps, the remainder carried to the next call)."""
        f = self.fdm
        if heading_cmd_rad is not None:
            f["ap/heading_setpoint"] = math.degrees(heading_cmd_rad) % 360.0
        if climb_cmd_mps:
            self.alt_setpoint_ft = -self.position[2] / FT + climb_cmd_mps * self.lead_s / FT
        f["ap/altitude_setpoint"] = self.alt_setpoint_ft
        self._debt += dt
        v0 = self.velocity
        while self._debt >= self.dt * 0.5:
            f.run()
            v1 = self.velocity
            self.position += 0.5 * (v0 + v1) * self.dt
            v0 = v1
            self._debt -= self.dt
            self.time_s += self.dt
        psi = float(f["attitude/psi-rad"])
        self.heading += (psi - self.heading + math.pi) % (2 * math.pi) - math.pi  # continuous heading
