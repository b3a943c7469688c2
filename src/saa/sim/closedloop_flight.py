"""Flying one encounter: the own-ship under the avoidance command, the intruder on its path.

Each encounter is flown twice:

- **without** avoidance: the own-ship holds its course (open loop); no rendering
  or perception is needed;
- **with** avoidance: a perception model (:class:`TruthPerception`, the fitted
  sensor of :mod:`saa.sim.sensormodel`, or the whole pipeline on rendered frames in
  :func:`fly_pipeline`) gives the avoider tracks and alerts, and the
  :class:`saa.core.types.Command` it returns drives the own-ship for the next frame.

The own-ship is :class:`saa.sim.ownship.OwnShip` (point mass) or, through
``dynamics="jsbsim"``, :class:`saa.sim.jsbsim_ownship.JsbsimOwnShip`. The intruder
is any object with ``state(t) -> (position, velocity, attitude)`` and ``spec``
(:class:`saa.sim.encounter.IntruderTrajectory` or a sampled model track).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from ..avoid.avoider import AvoidConfig, Avoider
from ..core.camera import Camera
from ..core.geometry import R_BODY_FROM_CAM, ned_from_body
from ..core.types import Alert, Command, Track
from .closedloop_metrics import Separation, separation
from .closedloop_sets import ENCOUNTER_SETS, EncounterSpec
from .encounter import IntruderTrajectory, Scenario, make_ownship, place_intruder

if TYPE_CHECKING:
    from ..pipeline.config import PipelineConfig

def predicted_miss(own_pos, own_vel, intr_pos, intr_vel) -> tuple[float, float]:
    """``(t_c, miss)``: the time to horizontal closest approach at constant velocities
    (``t_c = -d.v / |v|^2``, negative when opening) and the horizontal miss distance then
    (``|d + v t_c|``), from the relative position ``d`` and velocity ``v`` (NED, m and m/s).

    Examples
    --------
    >>> predicted_miss((0, 0, 0), (50, 0, 0), (1000, 100, 0), (-50, 0, 0))
    (10.0, 100.0)
    """
    d = np.asarray(intr_pos, float) - np.asarray(own_pos, float)
    v = np.asarray(intr_vel, float) - np.asarray(own_vel, float)
    vh2 = float(v[0] ** 2 + v[1] ** 2)
    tc = -float(d[0] * v[0] + d[1] * v[1]) / vh2 if vh2 > 0 else -1.0
    return tc, (float(np.hypot(d[0] + v[0] * tc, d[1] + v[1] * tc)) if tc > 0 else math.inf)


def camera_los(camera: Camera, d: NDArray[np.float64]) -> tuple[float, float, bool]:
    """(bearing, elevation, in the image) of a camera-frame direction; :meth:`Camera.project`'s test."""
    if d[2] <= 1e-6:
        return math.nan, math.nan, False
    if camera.dist and any(camera.dist):
        vis = bool(camera.project(d.reshape(1, 3))[2][0])
    else:
        x = camera.fx * (d[0] / d[2]) + camera.cx
        y = camera.fy * (d[1] / d[2]) + camera.cy
        vis = bool(-0.5 <= x <= camera.width - 0.5 and -0.5 <= y <= camera.height - 0.5)
    return math.atan2(d[0], d[2]), math.atan2(-d[1], d[2]), vis


def los_from_truth(camera: Camera, own_pos: NDArray, attitude: tuple[float, float, float],
                   target_pos: NDArray) -> tuple[float, float, float, bool]:
    """(bearing, elevation, range, in_view) of a target from the own-ship state."""
    R_nb = ned_from_body(*attitude)
    d_cam = R_BODY_FROM_CAM.T @ (R_nb.T @ (np.asarray(target_pos, float) - np.asarray(own_pos, float)))
    b, e, vis = camera_los(camera, d_cam)
    return b, e, float(np.linalg.norm(d_cam)), vis


#: Detection ranges of the ideal perception stub per lens (the chapter's flight results:
#: 400-900 m with the 51 deg lens, 3-5 km with the 17 deg lens; the worse ends).
TRUTH_DETECT_RANGE_M = {"wide51": 900.0, "narrow17": 3000.0}


@dataclass
class TruthPerception:
    """Ideal perception stub for testing the loop: tracks and alerts from truth.

    A track exists while the intruder is in view and within ``detect_range_m``
    (bearing and elevation with Gaussian noise ``angle_noise_rad``); it carries a
    warning while the straight-line predicted horizontal miss distance is below
    ``warn_miss_m`` and the range is closing. The avoider then acts exactly as
    it would on the real pipeline's outputs, so the loop mechanics (command ->
    dynamics -> new geometry) are tested apart from detection.
    """

    camera: Camera
    avoider: Any
    detect_range_m: float = 900.0
    warn_miss_m: float = 300.0
    angle_noise_rad: float = 1e-3
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.avoider.reset()

    def step(self, time_s: float, own_pos: NDArray, own_vel: NDArray, attitude: tuple[float, float, float],
             intr_pos: NDArray, intr_vel: NDArray) -> Command:
        b, e, r, vis = los_from_truth(self.camera, own_pos, attitude, intr_pos)
        tracks: list[Track] = []
        alerts: list[Alert] = []
        if vis and r <= self.detect_range_m:
            b += float(self.rng.normal(0.0, self.angle_noise_rad))
            e += float(self.rng.normal(0.0, self.angle_noise_rad))
            x, y = self.camera.los_to_pixel(b, e)
            tracks.append(Track(1, np.array([float(x), float(y)]), b, e, 0.0, 0.0, np.zeros(2), "confirmed"))
            tc, miss = predicted_miss(own_pos, own_vel, intr_pos, intr_vel)
            if tc > 0:
                level = "warning" if miss < self.warn_miss_m else "none"
                alerts.append(Alert(1, level, f"truth: predicted miss {miss:.0f} m", ttc_s=tc))
        return self.avoider.step(time_s, tracks, alerts)


# --------------------------------------------------------------------------- the loop
class World:
    """True state of an encounter: the own-ship's dynamics and the intruders' paths.

    The own-ship (:class:`saa.sim.ownship.OwnShip`) follows a heading command
    ``course + heading_cmd`` and a climb-rate command; intruders fly their
    closed-form paths (:func:`saa.sim.encounter.place_intruder`).
    """

    def __init__(self, scenario: Scenario, intruders: Sequence[Any] | None = None, ship: Any = None) -> None:
        self.scenario = scenario
        self.ship = make_ownship(scenario) if ship is None else ship
        self.course = self.ship.heading
        self.intruders: list[IntruderTrajectory] = (
            [place_intruder(scenario, s) for s in scenario.intruders] if intruders is None else list(intruders))
        self.time_s = 0.0
        self._table: dict[float, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {}

    def tabulate(self, times: Sequence[float]) -> None:
        """Compute the intruders' states at ``times`` at once (the intruders fly fixed paths).

        Done only when every path has ``rows`` (:class:`saa.sim.encounters_tracks.TabulatedTrajectory`:
        the arithmetic of its ``state`` element by element, so the same floats).
        """
        if not self.intruders or not all(hasattr(tr, "rows") for tr in self.intruders):
            return
        tab = [tr.rows(np.array(times, float)) for tr in self.intruders]
        self._table = {t: [(r[i, 0:3], r[i, 3:6]) for r in tab] for i, t in enumerate(times)}

    def intruder_states(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        hit = self._table.get(self.time_s)
        return hit if hit is not None else [tr.state(self.time_s)[:2] for tr in self.intruders]

    def advance(self, dt: float, cmd: Command | None) -> None:
        if cmd is None:
            self.ship.step(dt, self.course, 0.0)
        else:
            self.ship.step(dt, self.course + math.radians(cmd.heading_cmd_deg), cmd.climb_cmd_mps)
        self.time_s += dt


#: A perception model: (time_s, frame index, world) -> Command.
PerceiveFn = Callable[[float, int, World], Command]


def truth_perceiver(spec: EncounterSpec, avoid_cfg: AvoidConfig | None = None, **kw: Any) -> PerceiveFn:
    """A :class:`TruthPerception` for the encounter as a loop callback."""
    cam = spec.scenario.camera()
    kw.setdefault("detect_range_m", TRUTH_DETECT_RANGE_M.get(spec.scenario.lens, 900.0))
    tp = TruthPerception(cam, Avoider(avoid_cfg or AvoidConfig(), cam), seed=spec.seed, **kw)

    def perceive(t: float, k: int, world: World) -> Command:
        ship = world.ship
        p, v = world.intruder_states()[0]
        return tp.step(t, ship.position, ship.velocity, ship.attitude(), p, v)

    return perceive


def fly(spec: EncounterSpec, perceive: PerceiveFn | None, world: World | None = None,
        prefix: "EncounterRun | None" = None, k0: int = 0) -> EncounterRun:
    """Fly one encounter at the scenario's frame rate.

    ``perceive=None`` is the open loop (no avoidance, course held). Otherwise the
    command returned for frame ``k`` is applied over the interval to frame ``k+1``.
    ``world`` (default: ``World(spec.scenario)``) brings other intruder paths or dynamics.
    ``prefix`` and ``k0``: frames ``0..k0-1`` are taken from ``prefix`` (an open-loop
    run), and ``world`` must hold the state of frame ``k0``: exact when no perception
    could have acted before ``k0`` (the command is then the open loop's).
    """
    scn = spec.scenario
    world = World(scn) if world is None else world
    dt = 1.0 / scn.fps
    trace = _Trace(scn.n_frames)
    if prefix is not None and k0 > 0:
        trace.ts[:k0], trace.own[:k0], trace.intr[:k0] = prefix.t[:k0], prefix.own[:k0], prefix.intr[:k0]
    ks = range(k0 if prefix is not None else 0, scn.n_frames)
    world.tabulate([k * dt for k in ks])
    for k in ks:
        t = k * dt
        world.time_s = t
        cmd = perceive(t, k, world) if perceive is not None else None
        trace.record(k, t, world.ship.position,
                     world.intruder_states()[0][0] if world.intruders else np.nan, cmd)
        world.advance(dt, cmd)
    return trace.run(spec, perceive is not None)


class _Trace:
    """The per-frame record of one flown encounter (positions, commands, first command)."""

    def __init__(self, n: int) -> None:
        self.t0 = time.perf_counter()
        self.n = n
        self.ts = np.zeros(n)
        self.own = np.zeros((n, 3))
        self.intr = np.zeros((n, 3))
        self.hcmd = np.zeros(n)
        self.active = np.zeros(n, bool)
        self.first = math.nan

    def record(self, k: int, t: float, own: NDArray[np.float64], intr: NDArray[np.float64] | float,
               cmd: Command | None) -> None:
        self.ts[k] = t
        self.own[k] = own
        self.intr[k] = intr
        if cmd is not None:
            self.hcmd[k] = cmd.heading_cmd_deg
            self.active[k] = cmd.active
            if cmd.active and not math.isfinite(self.first):
                self.first = t

    def run(self, spec: EncounterSpec, avoid: bool) -> "EncounterRun":
        sep = separation(self.ts, self.own, self.intr)
        return EncounterRun(spec, avoid, self.ts, self.own, self.intr, self.hcmd, self.active, sep,
                            self.first, time.perf_counter() - self.t0, self.n)


# --------------------------------------------------------------------------- results
@dataclass
class EncounterRun:
    """One flown encounter (one of the two runs)."""

    spec: EncounterSpec
    avoid: bool
    t: NDArray[np.float64]
    own: NDArray[np.float64]
    intr: NDArray[np.float64]
    heading_cmd_deg: NDArray[np.float64]
    active: NDArray[np.bool_]
    sep: Separation
    t_first_cmd_s: float
    wall_s: float = 0.0
    frames: int = 0

    @property
    def tcpa_at_first_cmd_s(self) -> float:
        """Nominal time to CPA when the first active command was issued (NaN if none)."""
        return self.spec.t_cpa_s - self.t_first_cmd_s if math.isfinite(self.t_first_cmd_s) else math.nan

    def summary(self) -> dict[str, Any]:
        return {
            "index": self.spec.index, "avoid": self.avoid, "miss_h_m": self.sep.miss_h_m,
            "miss_v_m": self.sep.miss_v_m, "min_range_m": self.sep.min_range_m, "nmac": self.sep.nmac,
            "lowc": self.sep.lowc, "t_first_cmd_s": _nan_none(self.t_first_cmd_s),
            "tcpa_at_first_cmd_s": _nan_none(self.tcpa_at_first_cmd_s),
            "max_heading_cmd_deg": float(np.max(np.abs(self.heading_cmd_deg))) if len(self.t) else 0.0,
            "frames": self.frames, "wall_s": round(self.wall_s, 2),
        }


def _nan_none(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def fly_pipeline(spec: EncounterSpec, cfg: "PipelineConfig | None" = None, intruders: Sequence[Any] | None = None,
                 ship: Any = None, yaws_deg: Sequence[float] = (0.0,)) -> EncounterRun:
    """Fly one encounter with the whole pipeline in the loop.

    Each frame is rendered by :class:`saa.sim.Simulator` from the current
    geometry and processed by :class:`saa.pipeline.pipeline.Pipeline`; its command acts
    over the next frame interval (``Simulator.step(command)``). ``intruders`` and
    ``ship`` replace the simulator's intruder paths and own-ship (same interfaces).
    ``yaws_deg``: a camera array (:class:`saa.pipeline.array.ArrayPipeline`): one simulator
    per camera mount sharing the own-ship (the first moves it), the same sky and IMU, an
    independent sensor-noise stream per camera; one fused command.
    """
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline
    from .sensor import Sensor
    from .simulator import Simulator

    cfg = cfg or PipelineConfig()
    sims = [Simulator(spec.scenario, seed=spec.seed, camera_yaw_deg=y) for y in yaws_deg]
    for i, sim in enumerate(sims):
        if intruders is not None:
            sim.intruders = list(intruders)
        if ship is not None or i > 0:
            sim.ownship = ship if ship is not None else sims[0].ownship
        if i > 0:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([spec.seed, 100 + i])))
            sim.sensor = Sensor(sim.camera, spec.scenario.read_noise_grey, spec.scenario.shot_gain,
                                spec.scenario.vignetting, rng)
    sim = sims[0]
    if len(sims) == 1 and yaws_deg[0] == 0.0:
        pipe = Pipeline(cfg, sim.camera)

        def step(frames: list[Any]) -> Any:
            return pipe.step(frames[0])
    else:
        from ..pipeline.array import ArrayPipeline

        arr = ArrayPipeline(cfg, sim.camera, yaws_deg)
        step = arr.step
    trace = _Trace(sim.n_frames)
    cmd: Command | None = None
    for k in range(sim.n_frames):
        frames = [s.step(cmd, advance=(i == 0))[0] for i, s in enumerate(sims)]
        cmd = step(frames).command
        trace.record(k, frames[0].time_s, sim.ownship.position, sim.intruder_positions(frames[0].time_s)[0], cmd)
    return trace.run(spec, True)


def run_pair(spec: EncounterSpec, perception: str = "pipeline", cfg: "PipelineConfig | None" = None
             ) -> tuple[EncounterRun, EncounterRun]:
    """The encounter without (open loop) and with avoidance (the set's avoid overrides applied)."""
    from ..pipeline.config import PipelineConfig

    over = dict(ENCOUNTER_SETS[spec.set_name].avoid_overrides) if spec.set_name in ENCOUNTER_SETS else {}
    if over:
        cfg = (cfg or PipelineConfig()).with_stage("avoid", **over)
    without = fly(spec, None)
    if perception == "pipeline":
        with_ = fly_pipeline(spec, cfg)
    elif perception == "truth":
        with_ = fly(spec, truth_perceiver(spec, cfg.avoid if cfg is not None else None))
    else:
        raise ValueError(f"perception must be 'pipeline' or 'truth', got {perception!r}")
    return without, with_


def _run_pair_job(args: tuple[EncounterSpec, str, Any]) -> tuple[EncounterRun, EncounterRun]:
    return run_pair(*args)


def run_batch(specs: Sequence[EncounterSpec], *, perception: str = "pipeline", cfg: "PipelineConfig | None" = None,
              workers: int = 1, progress: Callable[[int, int], None] | None = None
              ) -> list[tuple[EncounterRun, EncounterRun]]:
    """Fly every encounter twice, over ``workers`` processes; results in input order."""
    jobs = [(sp, perception, cfg) for sp in specs]
    out: list[tuple[EncounterRun, EncounterRun] | None] = [None] * len(jobs)
    if workers <= 1 or len(jobs) <= 1:
        for i, j in enumerate(jobs):
            out[i] = _run_pair_job(j)
            if progress:
                progress(i + 1, len(jobs))
        return out  # type: ignore[return-value]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # no forked OpenCV / BLAS thread state
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        futs = {ex.submit(_run_pair_job, j): i for i, j in enumerate(jobs)}
        for done, f in enumerate(as_completed(futs), 1):
            out[futs[f]] = f.result()
            if progress:
                progress(done, len(jobs))
    return out  # type: ignore[return-value]

