"""Own-ship dynamics: coordinated turns within bank, bank-rate and climb limits; first-order response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.sim import OwnShip, OwnShipLimits

G = 9.80665


def test_straight_and_level_holds_course() -> None:
    s = OwnShip([0, 0, -300], 25.0, math.radians(30))
    for _ in range(150):
        s.step(1 / 15, None, None)
    assert np.allclose(s.position, [10 * 25 * math.cos(math.radians(30)), 10 * 25 * math.sin(math.radians(30)), -300])
    assert s.bank == 0.0 and s.attitude() == pytest.approx((0.0, 0.0, math.radians(30)))


def test_large_heading_command_turns_at_the_bank_limit() -> None:
    lim = OwnShipLimits(bank_limit_deg=30, bank_rate_limit_dps=15)
    s = OwnShip([0, 0, -300], 25.0, 0.0, limits=lim)
    banks, heads = [], []
    for _ in range(int(3.0 / 0.02)):
        s.step(0.02, math.radians(170), None)
        banks.append(s.bank)
        heads.append(s.heading)
    banks = np.degrees(banks)
    assert np.max(np.abs(np.diff(banks))) <= 15 * 0.02 + 1e-9  # bank-rate limit
    assert banks.max() == pytest.approx(30.0)
    r = np.diff(heads)[-1] / 0.02  # steady turn rate r = g tan(phi) / V
    assert r == pytest.approx(G * math.tan(math.radians(30)) / 25.0, rel=1e-6)
    # 180 deg of heading takes at least pi / r_max
    while abs(s.heading - math.radians(170)) > 1e-3 and s.time_s < 60:
        s.step(0.1, None, None)
    assert s.time_s > math.radians(170) / (G * math.tan(math.radians(30)) / 25.0)


def test_small_command_is_first_order() -> None:
    lim = OwnShipLimits(tau_heading_s=2.0, bank_rate_limit_dps=200)
    s = OwnShip([0, 0, 0], 25.0, 0.0, limits=lim)
    e0 = math.radians(1.0)
    for _ in range(100):
        s.step(0.02, e0, None)
    assert (e0 - s.heading) / e0 == pytest.approx(math.exp(-1.0), abs=0.02)
    assert math.tan(s.bank) == pytest.approx(s.turn_rate * 25.0 / G)  # coordinated


def test_climb_is_lagged_and_limited() -> None:
    lim = OwnShipLimits(climb_limit_mps=3.0, tau_climb_s=1.0)
    s = OwnShip([0, 0, -100], 25.0, 0.0, limits=lim)
    s.step(1.0, None, 10.0)
    assert s.climb_rate == pytest.approx(3.0 * (1 - math.exp(-1.0)), rel=1e-6)
    for _ in range(10):
        s.step(1.0, None, None)  # None holds the climb command
    assert s.climb_rate == pytest.approx(3.0, rel=1e-3)
    assert s.velocity[2] == pytest.approx(-3.0, rel=1e-3)
    assert s.attitude()[1] == pytest.approx(math.asin(3.0 / 25.0), rel=1e-3)
    assert np.linalg.norm(s.velocity) == pytest.approx(25.0)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="bank_limit_deg"):
        OwnShipLimits(bank_limit_deg=90)
    with pytest.raises(ValueError, match="speed_mps"):
        OwnShip([0, 0, 0], 0.0, 0.0)
    with pytest.raises(ValueError, match="dt"):
        OwnShip([0, 0, 0], 10.0, 0.0).step(-1.0)


def _reference_step(s, dt, heading_cmd, climb_cmd):
    """OwnShip.step written with the velocity property and wrap_pi, as the Notes state it."""
    from saa.core.geometry import wrap_pi
    from saa.sim.ownship import G_MPS2

    if heading_cmd is not None:
        s.heading_cmd = float(heading_cmd)
    if climb_cmd is not None:
        s.climb_cmd = float(climb_cmd)
    lim = s.limits
    phi_max, p_max = math.radians(lim.bank_limit_deg), math.radians(lim.bank_rate_limit_dps)
    c_cmd = max(-lim.climb_limit_mps, min(lim.climb_limit_mps, s.climb_cmd))
    n = max(1, math.ceil(dt / s.max_substep_s - 1e-9))
    h = dt / n
    a_climb = 1.0 - math.exp(-h / lim.tau_climb_s)
    for _ in range(n):
        err = float(wrap_pi(s.heading_cmd - s.heading))
        phi_des = max(-phi_max, min(phi_max, math.atan(err / lim.tau_heading_s * s.speed / G_MPS2)))
        s.bank += max(-p_max * h, min(p_max * h, phi_des - s.bank))
        v0 = s.velocity
        s.heading += G_MPS2 * math.tan(s.bank) / s.speed * h
        s.climb_rate += (c_cmd - s.climb_rate) * a_climb
        s.position = s.position + 0.5 * (v0 + s.velocity) * h
        s.time_s += h


@pytest.mark.parametrize("level", [False, True])
def test_step_is_the_reference_integration_bit_for_bit(level):
    """Random heading and climb commands; ``level``: climb rate and command zero throughout
    (the step's level-flight branch), then a climb command leaves it."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        args = ([0.0, 0.0, -300.0], rng.uniform(20, 60), rng.uniform(-3, 3), 0.0 if level else rng.uniform(-3, 3))
        a, b = OwnShip(*args), OwnShip(*args)
        for k in range(40):
            dt = float(rng.choice([0.2, 1 / 15, 0.5, 0.013]))
            hc = rng.uniform(-4, 4) if rng.random() < 0.8 else None
            cc = (0.0 if k < 30 else 2.0) if level else (rng.uniform(-5, 5) if rng.random() < 0.8 else None)
            a.step(dt, hc, cc)
            _reference_step(b, dt, hc, cc)
            assert np.array_equal(a.position, b.position)
            assert (a.heading, a.bank, a.climb_rate, a.time_s) == (b.heading, b.bank, b.climb_rate, b.time_s)
