"""The well-clear budget (saa.sim.closedloop_wellclear) and the escape in the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.cli.closedloop_model import default_sensor_model
from saa.pipeline.config import PipelineConfig
from saa.sim.closedloop_metrics import WELL_CLEAR_H_M, WELL_CLEAR_V_M
from saa.sim.closedloop_model import BatchOptions, fly_encounter, sampled
from saa.sim.closedloop_wellclear import (
    best_manoeuvre,
    budget_table,
    climb_gain_m,
    encounter_budget,
    open_loop_entry,
    vertical_feasible,
)
from saa.sim.ownship import OwnShip, OwnShipLimits


def _gain_reference(t_end: float, w: float, tau: float, h: float = 1e-4) -> float:
    """Euler integration of hdot' = (w - hdot) / tau, z' = hdot from level flight."""
    hdot = z = 0.0
    for _ in range(round(t_end / h)):
        z += hdot * h
        hdot += (w - hdot) / tau * h
    return z


@pytest.mark.parametrize("t_end,w,tau", [(5.0, 4.0, 1.5), (11.5, 4.0, 1.5), (8.0, -6.0, 2.0)])
def test_climb_gain_is_the_first_order_response(t_end, w, tau):
    assert float(climb_gain_m(t_end, w, tau)) == pytest.approx(_gain_reference(t_end, w, tau), abs=2e-3)
    ship = OwnShip([0.0, 0.0, -500.0], 50.0, 0.0, limits=OwnShipLimits(climb_limit_mps=10.0, tau_climb_s=tau))
    for _ in range(round(t_end / 0.1)):
        ship.step(0.1, 0.0, w)
    # the point mass's sub-steps (0.02 s) integrate the same response
    assert -ship.position[2] - 500.0 == pytest.approx(float(climb_gain_m(t_end, w, tau)), abs=0.05 * abs(w))
    assert float(climb_gain_m(-1.0, w, tau)) == 0.0


def test_vertical_feasible_at_the_boundary():
    t = 11.5
    g = float(climb_gain_m(t, 4.0, 1.5))  # 40.0 m
    assert g == pytest.approx(4.0 * (11.5 - 1.5 * (1 - math.exp(-11.5 / 1.5))))
    assert vertical_feasible(t, WELL_CLEAR_V_M - g + 0.01, 4.0, 1.5)
    assert not vertical_feasible(t, -(WELL_CLEAR_V_M - g - 0.01), 4.0, 1.5)


def test_open_loop_entry_of_a_head_on_pair():
    t = np.arange(0.0, 30.0, 0.1)
    own = np.column_stack([50.0 * t, np.zeros_like(t), np.full_like(t, -300.0)])
    intr = np.column_stack([2500.0 - 50.0 * t, np.full_like(t, 100.0), np.full_like(t, -320.0)])
    t_in, dz = open_loop_entry(t, own, intr)
    # horizontal |(2500 - 100 t, 100)| < 609.6 first at t > (2500 - sqrt(609.6^2 - 100^2)) / 100
    t_exact = (2500.0 - math.sqrt(WELL_CLEAR_H_M**2 - 100.0**2)) / 100.0
    assert t_exact < t_in <= t_exact + 0.1 + 1e-9 and dz == pytest.approx(20.0)
    assert all(map(math.isnan, open_loop_entry(t, own, intr + [0.0, 5000.0, 0.0])))


@pytest.fixture(scope="module")
def opts():
    return BatchOptions(model="cor", seed=1, fidelity="fast", fps=5.0, cameras=3,
                        sensor=default_sensor_model()["lenses"], config=PipelineConfig())


def test_escape_keeps_a_head_on_encounter_well_clear(opts):
    # encounter 9 of seed 1: 84 m/s closing, hmd 107 m, vmd 0.6 m; alerted 20 s before CPA
    row = fly_encounter(opts, 9)
    assert row["lowc_without"] and not row["lowc_with"] and row["miss_h_with_m"] > WELL_CLEAR_H_M
    assert row["max_heading_cmd_deg"] == pytest.approx(90.0)
    law = fly_encounter(BatchOptions(**{**vars(opts), "config": PipelineConfig().with_stage(
        "avoid", escape_heading_deg=0.0, heading_max_deg=75.0)}), 9)
    assert law["lowc_with"] and not law["nmac_with"] and law["miss_h_with_m"] < row["miss_h_with_m"]
    b = encounter_budget(opts, {k: str(v) for k, v in row.items()}, grid=False)
    assert b["alerted"] and b["t_avail_s"] > 10 and not b["vertical_ok"]  # 4 m/s could not: the turn did it
    ok = best_manoeuvre(*sampled(opts, 9), row["t_first_cmd_s"], headings_deg=(90.0, 0.0))
    assert ok["+90/+4"] and not ok["+0/+4"] and not ok["+0/-4"]
    assert "| all | 1 |" in budget_table([b])
