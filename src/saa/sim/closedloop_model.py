"""Closed-loop batches of encounter-model samples: one row per encounter.

Encounter ``i`` of batch ``seed`` is :func:`saa.sim.encounters_tracks.sample_encounter`
(seeded by ``(seed, i)``), flown without avoidance and with it by the chosen
dynamics (``pointmass``: :class:`saa.sim.ownship.OwnShip`; ``jsbsim``:
:class:`saa.sim.jsbsim_ownship.JsbsimOwnShip`) and fidelity (``full``: every frame
rendered and processed by the whole pipeline; ``fast``: the fitted sensor of
:mod:`saa.sim.sensormodel`). A row holds the encounter's description and both
flights' separation; it depends on ``(seed, i)`` and the options only, so the
table is the same whatever runs it.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..avoid.avoider import Avoider
from ..core.camera import LENSES
from ..pipeline.array import array_avoid_config, array_yaws_deg
from .closedloop_flight import EncounterRun, World, fly, fly_pipeline
from .closedloop_metrics import separation
from .closedloop_sets import EncounterSpec
from .encounter import make_ownship
from .encounters import load_model
from .encounters_tracks import FT, ModelEncounter, sample_encounter

PILOT_RESPONSE_S = 12.5

COLUMNS = [
    "index", "seed", "model", "lens", "t_cpa_s", "hmd_m", "vmd_m", "approach_deg", "closing_mps",
    "own_speed_mps", "own_alt_m", "layer", "airspace", "category", "weight", "wingspan_m",
    "nmac_without", "nmac_with", "lowc_without", "lowc_with", "miss_h_without_m", "miss_v_without_m",
    "miss_h_with_m", "miss_v_with_m", "min_range_without_m", "min_range_with_m", "t_first_cmd_s",
    "tcpa_at_first_cmd_s", "max_heading_cmd_deg", "bearing_12s_deg",
]


@dataclass(frozen=True)
class BatchOptions:
    """What a batch flies (every worker gets a copy)."""

    model: str = "cor"
    seed: int = 1
    fidelity: str = "fast"
    dynamics: str = "pointmass"
    lens: str = "wide51"
    fps: float = 15.0
    nmac_risk: bool = True
    hmd_max_ft: float = 500.0
    vmd_max_ft: float = 100.0
    model_folder: str | None = None
    sensor: dict[str, Any] = field(default_factory=dict)
    config: Any = None
    cameras: int = 1

    def yaws_deg(self) -> tuple[float, ...]:
        """Mount yaws of the camera array: ``cameras`` lenses edge to edge on the nose."""
        return array_yaws_deg(self.cameras, LENSES[self.lens][0])


@functools.lru_cache(maxsize=4)
def _model(name: str, folder: str | None) -> Any:
    return load_model(name, folder)


def sample(opts: BatchOptions, index: int) -> ModelEncounter:
    return sample_encounter(_model(opts.model, opts.model_folder), index, opts.seed, lens=opts.lens, fps=opts.fps,
                            hmd_max_m=opts.hmd_max_ft * FT, vmd_max_m=opts.vmd_max_ft * FT,
                            nmac_risk=opts.nmac_risk)


def sampled(opts: BatchOptions, index: int) -> tuple[ModelEncounter, EncounterSpec]:
    """Encounter ``index`` of ``opts`` (:func:`sample`) and its :class:`EncounterSpec`."""
    enc = sample(opts, index)
    return enc, EncounterSpec(opts.model, index, enc.seed, enc.scenario(), enc.closing_mps)


def make_ship(enc: ModelEncounter, dynamics: str) -> Any:
    scn = enc.scenario()
    if dynamics == "pointmass":
        return make_ownship(scn)
    if dynamics == "jsbsim":
        from .jsbsim_ownship import JsbsimOwnShip

        return JsbsimOwnShip([0.0, 0.0, -enc.own_alt_m], enc.own_speed_mps, 0.0)
    raise ValueError(f"dynamics must be 'pointmass' or 'jsbsim', got {dynamics!r}")


def fly_encounter(opts: BatchOptions, index: int) -> dict[str, Any]:
    """The row of encounter ``index``: its description and both flights' separation."""
    from ..pipeline.config import PipelineConfig

    enc, spec = sampled(opts, index)
    scn = spec.scenario
    without = (straight_open_loop(spec, enc) if opts.dynamics == "pointmass" else
               fly(spec, None, World(scn, [enc.trajectory()], make_ship(enc, opts.dynamics))))
    cfg = opts.config or PipelineConfig()
    if opts.fidelity == "full":
        with_ = fly_pipeline(spec, cfg, intruders=[enc.trajectory()], ship=make_ship(enc, opts.dynamics),
                             yaws_deg=opts.yaws_deg())
    elif opts.fidelity == "fast":
        with_ = fly_fast(opts, enc, spec, cfg, without)
    else:
        raise ValueError(f"fidelity must be 'full' or 'fast', got {opts.fidelity!r}")
    row = enc.describe()
    row.update({
        "nmac_without": without.sep.nmac, "nmac_with": with_.sep.nmac,
        "lowc_without": without.sep.lowc, "lowc_with": with_.sep.lowc,
        "miss_h_without_m": round(without.sep.miss_h_m, 3), "miss_v_without_m": round(without.sep.miss_v_m, 3),
        "miss_h_with_m": round(with_.sep.miss_h_m, 3), "miss_v_with_m": round(with_.sep.miss_v_m, 3),
        "min_range_without_m": round(without.sep.min_range_m, 3), "min_range_with_m": round(with_.sep.min_range_m, 3),
        "t_first_cmd_s": _r(with_.t_first_cmd_s), "tcpa_at_first_cmd_s": _r(with_.tcpa_at_first_cmd_s),
        "max_heading_cmd_deg": round(float(abs(with_.heading_cmd_deg).max()) if len(with_.t) else 0.0, 3),
        "bearing_12s_deg": round(bearing_before_cpa(without, enc.t_cpa_s - PILOT_RESPONSE_S), 3),
    })
    return row


def fly_fast(opts: BatchOptions, enc: ModelEncounter, spec: EncounterSpec, cfg: Any,
             without: EncounterRun) -> EncounterRun:
    """The flight with avoidance under the fitted sensor.

    Point mass: until the sensor raises its first warning the avoider commands nothing, so
    the flight is the open loop's; :meth:`FittedPerception.first_warning` finds that frame on
    the open loop (vectorised) and the loop is flown from the frame before it (the avoider
    stepped idle once, as it would have been), or not at all when no warning comes.
    """
    from .sensormodel import FittedPerception, load_sensor_model

    if opts.lens not in opts.sensor:
        raise ValueError(f"fast fidelity: no sensor model for lens {opts.lens!r}")
    scn = spec.scenario
    cam = scn.camera()
    sm = load_sensor_model(opts.sensor[opts.lens])
    yaws = tuple(math.radians(y) for y in opts.yaws_deg())
    fp = FittedPerception(cam, Avoider(array_avoid_config(cfg.avoid, len(yaws)), cam), sm, seed=enc.seed, fps=scn.fps, n_frames=scn.n_frames,
                          yaws_rad=yaws)
    traj = enc.trajectory()

    def perceive(t: float, k: int, world: World) -> Any:
        p, v = world.intruder_states()[0]
        return fp.step(t, world.ship.position, world.ship.velocity, world.ship.attitude(), p, v)

    ship, k0 = make_ship(enc, opts.dynamics), 0
    if opts.dynamics == "pointmass":
        v_rel = traj.rows(without.t)[:, 3:6] - ship.velocity
        k_warn = fp.first_warning(without.t, without.intr - without.own, v_rel)
        if k_warn >= len(without.t):
            return EncounterRun(spec, True, without.t, without.own, without.intr, without.heading_cmd_deg,
                                without.active, without.sep, math.nan, 0.0, without.frames)
        k0 = max(k_warn - 1, 0)
        fp.resume_at(float(without.t[k0]))
        ship.position = without.own[k0].copy()
    return fly(spec, perceive, World(scn, [traj], ship), prefix=without, k0=k0)


def straight_open_loop(spec: EncounterSpec, enc: ModelEncounter) -> EncounterRun:
    """The point-mass own-ship without avoidance: straight and level at its speed (closed form).

    :class:`saa.sim.ownship.OwnShip` holding its starting heading, level, never banks,
    so its path is ``(V t, 0, -h)``; the test suite checks this against :func:`fly`.
    """
    scn = spec.scenario
    t = np.arange(scn.n_frames) / scn.fps
    own = np.column_stack([enc.own_speed_mps * t, np.zeros_like(t), np.full_like(t, -enc.own_alt_m)])
    intr = enc.trajectory().positions(t)
    return EncounterRun(spec, False, t, own, intr, np.zeros(len(t)), np.zeros(len(t), bool),
                        separation(t, own, intr), math.nan, 0.0, len(t))


def bearing_before_cpa(run: EncounterRun, t: float) -> float:
    """The intruder's bearing (deg, from the own-ship's course, positive right) at time ``t``
    (clipped to the flight) of an open-loop run: the geometry when an alert is needed."""
    k = int(np.argmin(np.abs(run.t - max(t, 0.0))))
    d = run.intr[k] - run.own[k]
    return math.degrees(math.atan2(d[1], d[0]))


def _r(v: float) -> float | str:
    return round(v, 3) if math.isfinite(v) else ""


def fly_chunk(job: tuple[BatchOptions, list[int]]) -> tuple[list[dict[str, Any]], float, float]:
    """Rows of a list of encounter indices, and the wall and CPU seconds they took (a Dask task)."""
    opts, idx = job
    t0, c0 = time.perf_counter(), time.process_time()
    rows = [fly_encounter(opts, i) for i in idx]
    return rows, time.perf_counter() - t0, time.process_time() - c0
