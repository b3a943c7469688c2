"""Tests of the JSBSim own-ship (saa.sim.jsbsim_ownship)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from saa.sim.jsbsim_ownship import JsbsimOwnShip  # noqa: E402


def test_holds_its_leg_and_follows_heading_and_climb_commands():
    ship = JsbsimOwnShip([0.0, 0.0, -450.0], 50.0, 0.0)
    for _ in range(100):  # 10 s holding course, level
        ship.step(0.1, 0.0, 0.0)
    assert abs(ship.position[1]) < 0.02 * ship.position[0]  # straight north
    assert ship.position[0] == pytest.approx(500.0, rel=0.1)  # ~50 m/s
    assert abs(ship.altitude_m - 450.0) < 15.0
    # the position is the integral of the velocity JSBSim reports
    p0, v0 = ship.position.copy(), ship.velocity
    ship.step(0.5, 0.0, 0.0)
    assert np.allclose(ship.position, p0 + v0 * 0.5, atol=1.0)
    for _ in range(250):  # 25 s with a 40 deg heading command and a climb command
        ship.step(0.1, math.radians(40.0), 3.0)
    assert math.degrees(ship.heading) == pytest.approx(40.0, abs=4.0)
    assert ship.altitude_m > 480.0
    roll, pitch, yaw = ship.attitude()
    assert abs(roll) < math.radians(10) and abs(math.degrees(yaw) - 40.0) < 4.0
