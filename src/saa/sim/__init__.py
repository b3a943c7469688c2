"""Encounter simulator: synthetic flights with truth (outside the flight core).

The public interface::

    from saa.sim import SCENARIOS, make_scenario, Simulator, write_flight, OwnShip

    scn = make_scenario("head-on", snr=4.0, clouds=0.3, lens="wide51")
    sim = Simulator(scn, seed=1)
    for frame, truth in sim.frames():        # or frame, truth = sim.step(command) in closed loop
        ...
    write_flight(scn, "flights/head-on", seed=1)
    src = SimSource(scn, seed=1)              # a saa.io.source.Source, rendered on the fly

Modules: :mod:`~saa.sim.encounter` (scenarios, CPA geometry), :mod:`~saa.sim.ownship`
(closed-loop own-ship dynamics), :mod:`~saa.sim.sky` (sky, clouds, ground),
:mod:`~saa.sim.target` (silhouette / PSF rendering), :mod:`~saa.sim.sensor` (noise,
vignetting, the SNR definition), :mod:`~saa.sim.platform` (jitter, IMU),
:mod:`~saa.sim.simulator` (the stepping simulator and flight writer).
"""

from .encounter import (
    SCENARIOS,
    IntruderSpec,
    IntruderTrajectory,
    Scenario,
    make_scenario,
    scenario_from_dict,
)
from .ownship import OwnShip, OwnShipLimits
from .sensor import snr_db
from .simulator import (
    STATE_EXTRA,
    TRUTH_COLUMNS,
    TRUTH_EXTRA,
    SimSource,
    Simulator,
    TargetTruth,
    write_flight,
)

__all__ = [
    "SCENARIOS", "IntruderSpec", "IntruderTrajectory", "Scenario", "make_scenario", "scenario_from_dict",
    "OwnShip", "OwnShipLimits", "snr_db", "Simulator", "SimSource", "TargetTruth", "write_flight",
    "STATE_EXTRA", "TRUTH_COLUMNS", "TRUTH_EXTRA",
]
