"""Closed-loop encounter testing: the avoidance command steers the simulated own-ship.

Outside the flight core. The pieces live in their own modules and are gathered here:

- :mod:`saa.sim.closedloop_sets`: hand-chosen encounter sets (``--set NAME``);
- :mod:`saa.sim.encounters`: encounters sampled from the MIT LL encounter models
  (``--model cor|uncor``);
- :mod:`saa.sim.closedloop_flight`: flying one encounter with and without avoidance;
- :mod:`saa.sim.sensormodel`: the fitted sensor of the fast fidelity;
- :mod:`saa.sim.closedloop_metrics`: separation, NMAC, loss of well clear, summaries;
- :mod:`saa.sim.closedloop_model`: a model batch, its rows and its breakdowns;
- :mod:`saa.sim.closedloop_plots`: plots.
"""

from __future__ import annotations

from .closedloop_flight import (
    TRUTH_DETECT_RANGE_M,
    EncounterRun,
    PerceiveFn,
    TruthPerception,
    World,
    fly,
    fly_pipeline,
    los_from_truth,
    run_batch,
    run_pair,
    truth_perceiver,
)
from .closedloop_metrics import (
    FT,
    NMAC_H_M,
    NMAC_V_M,
    WELL_CLEAR_H_M,
    WELL_CLEAR_V_M,
    Separation,
    format_table,
    separation,
    summarise,
    wilson,
)
from .closedloop_plots import plot_miss_distances, plot_trajectories
from .closedloop_sets import (
    ENCOUNTER_SETS,
    EncounterSet,
    EncounterSpec,
    collision_bearing,
    intruder_speed,
    sample_encounters,
)

__all__ = [
    "ENCOUNTER_SETS", "FT", "NMAC_H_M", "NMAC_V_M", "TRUTH_DETECT_RANGE_M", "WELL_CLEAR_H_M", "WELL_CLEAR_V_M",
    "EncounterRun", "EncounterSet", "EncounterSpec", "PerceiveFn", "Separation", "TruthPerception", "World",
    "collision_bearing", "fly", "fly_pipeline", "format_table", "intruder_speed", "los_from_truth",
    "plot_miss_distances", "plot_trajectories", "run_batch", "run_pair", "sample_encounters", "separation",
    "summarise", "truth_perceiver", "wilson",
]
