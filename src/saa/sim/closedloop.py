"""Closed-loop encounter testing: the avoidance command steers the simulated own-ship.

Outside the flight core. Each encounter of a set is sampled from seeded
distributions (time to closest approach, horizontal and vertical miss
distance, approach angle, speeds, SNR, cloud cover) and flown twice:

- **without** avoidance: the own-ship holds its course (open loop). The
  commands are never applied, so this run needs no rendering or perception:
  it is the encounter geometry flown by the same own-ship dynamics.
- **with** avoidance: every frame is rendered from the current geometry
  (own-ship state from :class:`saa.sim.ownship.OwnShip`, which follows the
  heading and climb commands with bank, bank-rate and climb limits and
  first-order lags) and goes through the whole pipeline; the pipeline's
  :class:`saa.core.types.Command` drives the own-ship for the next frame.

Metrics per encounter, from the true trajectories sampled at the frame rate
(and refined by linear interpolation between frames):

- miss distance at the closest point of approach (CPA, minimum 3-D range):
  horizontal and vertical components;
- NMAC: at some instant horizontal < 500 ft AND vertical < 100 ft;
- loss of well clear (small UAS, ASTM F3442): horizontal < 2000 ft AND
  vertical < 250 ft at some instant;
- time to CPA at the first active command (warning time).

A set's risk ratio is ``P(NMAC with) / P(NMAC without)`` over the same
encounters (NaN when no unmitigated encounter is an NMAC).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.camera import LENSES, Camera
from ..core.geometry import R_BODY_FROM_CAM, ned_from_body
from ..avoid.avoider import AvoidConfig, Avoider
from ..core.types import Alert, Command, Track
from .encounter import IntruderSpec, IntruderTrajectory, Scenario, make_ownship, place_intruder

if TYPE_CHECKING:
    from ..pipeline.config import PipelineConfig

FT = 0.3048
NMAC_H_M = 500 * FT
NMAC_V_M = 100 * FT
WELL_CLEAR_H_M = 2000 * FT
WELL_CLEAR_V_M = 250 * FT


# --------------------------------------------------------------------------- encounter sets
@dataclass(frozen=True)
class EncounterSet:
    """Sampling ranges of one encounter set (uniform between the bounds).

    ``off_headon_deg`` is the angle between the intruder's track and the
    reciprocal of the own-ship's (0 = head-on, 90 = crossing), drawn with a
    random side; the intruder speed follows from the sampled closing speed.
    ``miss_h_m`` is drawn as a magnitude with a random side, ``miss_v_m`` signed.
    ``snr`` (optional) holds the simulator's peak target SNR constant (linear,
    peak contrast over noise sd; 2.5-5 is 8-14 dB); the default ``None`` renders
    physical contrast instead, drawn from ``contrast`` (inherent contrast at zero
    range, Koschmieder attenuation), so the SNR grows as the intruder closes: a
    constant SNR hides looming, and the assessor then gives advisories only. ``in_view_frac``: the approach angle is redrawn until the collision bearing
    lies within this fraction of the half field of view (None: no condition).
    ``avoid_overrides``: ``AvoidConfig`` fields this platform sets on top of the
    pipeline config (the set's own tuning wins over a ``--config`` file).
    ``pass_ahead``: the horizontal miss is on the side that makes the intruder
    cross ahead of the own-ship (in view) rather than behind it.
    """

    name: str
    lens: str
    closing_mps: tuple[float, float]
    own_speed_mps: tuple[float, float]
    t_cpa_s: tuple[float, float]
    miss_h_m: tuple[float, float]
    miss_v_m: tuple[float, float]
    off_headon_deg: tuple[float, float]
    snr: tuple[float, float] | None = None
    contrast: tuple[float, float] = (-0.35, -0.2)
    clouds: tuple[float, float] = (0.0, 0.3)
    after_cpa_s: float = 4.0
    fps: float = 15.0
    wingspan_m: tuple[float, float] = (8.0, 11.0)
    in_view_frac: float | None = 0.8
    avoid_overrides: tuple[tuple[str, Any], ...] = ()
    pass_ahead: bool = False
    description: str = ""


ENCOUNTER_SETS: dict[str, EncounterSet] = {
    s.name: s
    for s in (
        EncounterSet(
            "headon-converging-51", "wide51", (45.0, 55.0), (22.0, 28.0), (25.0, 32.0),
            (0.0, 90.0), (-20.0, 20.0), (0.0, 50.0),
            description="51 deg lens, ~50 m/s closing, head-on to 50 deg converging (collision bearing in view), near-collision "
                        "(|hmd| <= 90 m, |vmd| <= 20 m: every unmitigated encounter is an NMAC)",
        ),
        EncounterSet(
            "headon-converging-17", "narrow17", (95.0, 105.0), (45.0, 55.0), (30.0, 36.0),
            (0.0, 90.0), (-20.0, 20.0), (0.0, 30.0),
            # At 3 km looming is unobservable with a point target, so the
            # assessor's warning (which needs looming) comes late or never; this
            # platform acts on the constant-bearing advisory of a confirmed track.
            avoid_overrides=(("act_on", "advisory"), ("hold_s", 15.0)),
            description="17 deg lens, ~100 m/s closing, head-on to 30 deg converging, near-collision "
                        "(|hmd| <= 90 m, |vmd| <= 20 m)",
        ),
        EncounterSet(
            "crossing", "wide51", (35.0, 60.0), (22.0, 28.0), (25.0, 32.0),
            (650.0, 1500.0), (-60.0, 60.0), (60.0, 120.0),
            in_view_frac=None, pass_ahead=True,
            description="51 deg lens, crossing traffic passing ahead, well clear (650-1500 m): "
                        "should not trigger avoidance",
        ),
    )
}


@dataclass(frozen=True)
class EncounterSpec:
    """One sampled encounter: the numbers drawn and the simulator scenario they make.

    ``approach_deg`` is the simulator's relative heading (180 = head-on).
    """

    set_name: str
    index: int
    seed: int
    scenario: Scenario
    closing_mps: float

    @property
    def t_cpa_s(self) -> float:
        return float(self.scenario.intruders[0].tcpa_s)

    def describe(self) -> dict[str, Any]:
        it = self.scenario.intruders[0]
        return {
            "index": self.index, "seed": self.seed, "lens": self.scenario.lens, "t_cpa_s": it.tcpa_s,
            "hmd_m": it.hmd_m, "vmd_m": it.vmd_m, "approach_deg": it.approach_deg,
            "own_speed_mps": self.scenario.own_speed_mps, "intruder_speed_mps": it.speed_mps,
            "closing_mps": self.closing_mps, "snr": self.scenario.snr, "clouds": self.scenario.clouds,
            "contrast": it.contrast,
            "wingspan_m": it.wingspan_m,
        }


def intruder_speed(own_speed: float, closing: float, off_headon_rad: float) -> float:
    """Intruder speed giving the relative (closing) speed ``closing``.

    With own velocity ``V_o [1, 0]`` and intruder ``V_i [-cos a, -sin a]``
    (``a`` off head-on), ``|v_i - v_o| = closing`` gives
    ``V_i = -V_o cos a + sqrt(closing^2 - V_o^2 sin^2 a)``.

    Examples
    --------
    >>> intruder_speed(25.0, 50.0, 0.0)
    25.0
    """
    disc = closing**2 - (own_speed * math.sin(off_headon_rad)) ** 2
    v = -own_speed * math.cos(off_headon_rad) + math.sqrt(max(disc, 0.0))
    if disc <= 0 or v <= 0:
        raise ValueError(f"no positive intruder speed closes at {closing} m/s here")
    return v


def collision_bearing(own_speed: float, intruder_speed: float, off_headon_rad: float) -> float:
    """Relative bearing (rad, positive right) of an intruder on a collision course.

    It lies along ``-(v_i - v_o)``; with the own-ship heading north and
    ``v_i = V_i [-cos a, -sin a]`` that is ``atan2(V_i sin a, V_o + V_i cos a)``.

    Examples
    --------
    >>> round(math.degrees(collision_bearing(25.0, 25.0, math.radians(45.0))), 6)
    22.5
    """
    return math.atan2(intruder_speed * math.sin(off_headon_rad),
                      own_speed + intruder_speed * math.cos(off_headon_rad))


def sample_encounters(set_name: str, n: int, seed: int, *, fps: float | None = None,
                      after_cpa_s: float | None = None) -> list[EncounterSpec]:
    """``n`` encounters of a named set, reproducible from ``seed``.

    Encounter ``i`` draws from ``np.random.default_rng([seed, i, tag(set)])``, so
    a larger ``n`` extends a batch without changing its first encounters.

    Raises
    ------
    KeyError
        Unknown set name.
    """
    s = ENCOUNTER_SETS[set_name]
    tag = sum(ord(ch) * (k + 1) for k, ch in enumerate(set_name)) % 100_003
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i, tag])

        def u(lo_hi: tuple[float, float]) -> float:
            return float(rng.uniform(*lo_hi))

        own = u(s.own_speed_mps)
        closing = u(s.closing_mps)
        for _ in range(1000):  # redraw until the collision bearing is in view
            a = (1.0 if rng.random() < 0.5 else -1.0) * u(s.off_headon_deg)
            closing = max(closing, own * abs(math.sin(math.radians(a))) + 1.0)
            vi = intruder_speed(own, closing, math.radians(a))
            if s.in_view_frac is None or abs(collision_bearing(own, vi, math.radians(a))) <= (
                    s.in_view_frac * math.radians(LENSES[s.lens][0]) / 2):
                break
        hmd = (1.0 if rng.random() < 0.5 else -1.0) * u(s.miss_h_m)
        if s.pass_ahead:  # from the right (a > 0) it must pass ahead-left, and vice versa
            hmd = -math.copysign(abs(hmd), a)
        t_cpa = u(s.t_cpa_s)
        intr = IntruderSpec(tcpa_s=t_cpa, hmd_m=hmd, vmd_m=u(s.miss_v_m), approach_deg=180.0 + a,
                            speed_mps=vi, wingspan_m=u(s.wingspan_m), contrast=u(s.contrast))
        scn = Scenario(
            name=f"{set_name}-{i}", description=s.description, intruders=(intr,), own_speed_mps=own,
            duration_s=t_cpa + (s.after_cpa_s if after_cpa_s is None else after_cpa_s),
            fps=s.fps if fps is None else fps, lens=s.lens, clouds=u(s.clouds),
            snr=None if s.snr is None else u(s.snr),
        )
        out.append(EncounterSpec(set_name, i, int(rng.integers(0, 2**31 - 1)), scn, closing))
    return out


# --------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class Separation:
    """Separation summary of one flown encounter."""

    miss_h_m: float
    miss_v_m: float
    min_range_m: float
    t_cpa_s: float
    nmac: bool
    lowc: bool


def _interp_path(t: NDArray[np.float64], p: NDArray[np.float64], sub: int) -> tuple[NDArray, NDArray]:
    ts = np.linspace(t[0], t[-1], (len(t) - 1) * sub + 1)
    ps = np.stack([np.interp(ts, t, p[:, k]) for k in range(p.shape[1])], axis=-1)
    return ts, ps


def separation(t: Sequence[float], own: NDArray[np.float64], intr: NDArray[np.float64], *, sub: int = 10) -> Separation:
    """Miss distances at CPA and NMAC / well-clear violations from two NED paths.

    Parameters
    ----------
    t : (T,) seconds
    own, intr : (T, 3) NED positions (m)
    sub : int
        Linear sub-samples per frame interval (the paths are straight between frames
        to the accuracy that matters: 1/15 s at 100 m/s closing is 7 m).
    """
    t = np.asarray(t, dtype=float)
    d = np.asarray(intr, dtype=float) - np.asarray(own, dtype=float)
    if len(t) > 1:
        ts, ds = _interp_path(t, d, sub)
    else:
        ts, ds = t, d
    h = np.hypot(ds[:, 0], ds[:, 1])
    v = np.abs(ds[:, 2])
    r = np.sqrt(h * h + v * v)
    k = int(np.argmin(r))
    nmac = bool(np.any((h < NMAC_H_M) & (v < NMAC_V_M)))
    lowc = bool(np.any((h < WELL_CLEAR_H_M) & (v < WELL_CLEAR_V_M)))
    return Separation(float(h[k]), float(v[k]), float(r[k]), float(ts[k]), nmac, lowc)


# --------------------------------------------------------------------------- perception
def los_from_truth(camera: Camera, own_pos: NDArray, attitude: tuple[float, float, float],
                   target_pos: NDArray) -> tuple[float, float, float, bool]:
    """(bearing, elevation, range, in_view) of a target from the own-ship state."""
    R_nb = ned_from_body(*attitude)
    d_cam = R_BODY_FROM_CAM.T @ (R_nb.T @ (np.asarray(target_pos, float) - np.asarray(own_pos, float)))
    rng = float(np.linalg.norm(d_cam))
    if d_cam[2] <= 1e-6:
        return math.nan, math.nan, rng, False
    x, y, vis = camera.project(d_cam.reshape(1, 3))
    bearing = math.atan2(d_cam[0], d_cam[2])
    elevation = math.atan2(-d_cam[1], d_cam[2])
    return bearing, elevation, rng, bool(vis[0])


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
            d = np.asarray(intr_pos, float) - np.asarray(own_pos, float)
            v = np.asarray(intr_vel, float) - np.asarray(own_vel, float)
            vh2 = float(v[0] ** 2 + v[1] ** 2)
            tc = -float(d[0] * v[0] + d[1] * v[1]) / vh2 if vh2 > 0 else -1.0
            if tc > 0:
                miss = float(np.hypot(d[0] + v[0] * tc, d[1] + v[1] * tc))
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

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ship = make_ownship(scenario)
        self.course = self.ship.heading
        self.intruders: list[IntruderTrajectory] = [place_intruder(scenario, s) for s in scenario.intruders]
        self.time_s = 0.0

    def intruder_states(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        return [tr.state(self.time_s)[:2] for tr in self.intruders]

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


def fly(spec: EncounterSpec, perceive: PerceiveFn | None) -> EncounterRun:
    """Fly one encounter at the scenario's frame rate.

    ``perceive=None`` is the open loop (no avoidance, course held). Otherwise the
    command returned for frame ``k`` is applied over the interval to frame ``k+1``.
    """
    scn = spec.scenario
    world = World(scn)
    dt = 1.0 / scn.fps
    trace = _Trace(scn.n_frames)
    for k in range(scn.n_frames):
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


def fly_pipeline(spec: EncounterSpec, cfg: "PipelineConfig | None" = None) -> EncounterRun:
    """Fly one encounter with the whole pipeline in the loop.

    Each frame is rendered by :class:`saa.sim.Simulator` from the current
    geometry and processed by :class:`saa.pipeline.pipeline.Pipeline`; its command acts
    over the next frame interval (``Simulator.step(command)``).
    """
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline
    from .simulator import Simulator

    sim = Simulator(spec.scenario, seed=spec.seed)
    pipe = Pipeline(cfg or PipelineConfig(), sim.camera)
    trace = _Trace(sim.n_frames)
    cmd: Command | None = None
    for k in range(sim.n_frames):
        frame, _truth = sim.step(cmd)
        cmd = pipe.step(frame).command
        trace.record(k, frame.time_s, sim.ownship.position, sim.intruder_positions(frame.time_s)[0], cmd)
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


# --------------------------------------------------------------------------- summary
def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` (NaN, NaN for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def _dist(v: Sequence[float]) -> dict[str, Any]:
    a = np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
    if a.size == 0:
        return {"n": 0, "values": []}
    return {"n": int(a.size), "mean": float(a.mean()), "median": float(np.median(a)), "min": float(a.min()),
            "p10": float(np.percentile(a, 10)), "p90": float(np.percentile(a, 90)), "max": float(a.max()),
            "values": [round(float(x), 2) for x in a]}


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.nan


def summarise(pairs: Sequence[tuple[EncounterRun, EncounterRun]]) -> dict[str, Any]:
    """Rates, risk ratio and distributions of a list of (without, with) runs.

    ``nmac_with`` / ``nmac_without`` (and ``lowc_*``) are rates (fractions of the
    encounters); the ``*_count`` keys are the counts; ``*_ci95`` Wilson intervals.
    """
    n = len(pairs)
    wo = [p[0] for p in pairs]
    wi = [p[1] for p in pairs]
    k = {
        "nmac_with": sum(r.sep.nmac for r in wi), "nmac_without": sum(r.sep.nmac for r in wo),
        "lowc_with": sum(r.sep.lowc for r in wi), "lowc_without": sum(r.sep.lowc for r in wo),
    }
    out: dict[str, Any] = {"encounters": n}
    for key, c in k.items():
        out[key] = c / n if n else math.nan
        out[key + "_count"] = c
        out[key + "_ci95"] = list(wilson(c, n))
    out["risk_ratio"] = _ratio(out["nmac_with"], out["nmac_without"]) if n else math.nan
    out["lowc_ratio"] = _ratio(out["lowc_with"], out["lowc_without"]) if n else math.nan
    cmd = [r for r in wi if math.isfinite(r.t_first_cmd_s)]
    out["commanded_fraction"] = len(cmd) / n if n else math.nan
    out["tcpa_at_first_cmd_s"] = _dist([r.tcpa_at_first_cmd_s for r in wi])
    out["miss_h_m"] = {"with": _dist([r.sep.miss_h_m for r in wi]), "without": _dist([r.sep.miss_h_m for r in wo])}
    out["miss_v_m"] = {"with": _dist([r.sep.miss_v_m for r in wi]), "without": _dist([r.sep.miss_v_m for r in wo])}
    out["min_range_m"] = {"with": _dist([r.sep.min_range_m for r in wi]),
                          "without": _dist([r.sep.min_range_m for r in wo])}
    out["wall_s_per_encounter"] = float(np.mean([r.wall_s for r in wi])) if n else math.nan
    out["details"] = [{"spec": a.spec.describe(), "without": a.summary(), "with": b.summary()} for a, b in pairs]
    return out


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table of per-set results."""
    head = (f"{'set':<24}{'N':>4}{'NMAC w/o':>10}{'NMAC with':>11}{'risk ratio':>12}"
            f"{'LoWC w/o':>10}{'LoWC with':>11}{'cmd':>6}{'tCPA@cmd':>10}{'hmd with':>10}")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        rr = r["risk_ratio"]
        t = r["tcpa_at_first_cmd_s"].get("median", math.nan)
        h = r["miss_h_m"]["with"].get("median", math.nan)
        lines.append(
            f"{name:<24}{r['encounters']:>4}{r['nmac_without']:>10.2f}{r['nmac_with']:>11.2f}"
            f"{('n/a' if not math.isfinite(rr) else f'{rr:.3f}'):>12}{r['lowc_without']:>10.2f}"
            f"{r['lowc_with']:>11.2f}{r['commanded_fraction']:>6.2f}"
            f"{(f'{t:.1f}s' if math.isfinite(t) else '-'):>10}{h:>9.0f}m"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots
def plot_miss_distances(results: dict[str, list[tuple[EncounterRun, EncounterRun]]], path: str) -> None:
    """Empirical CDFs of the horizontal and vertical miss distance, with and without."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6.5), squeeze=False)
    for j, name in enumerate(names):
        pairs = results[name]
        for i, (attr, lim, lab) in enumerate((("miss_h_m", NMAC_H_M, "horizontal"), ("miss_v_m", NMAC_V_M, "vertical"))):
            ax = axes[i, j]
            for k, (label, style) in enumerate((("without", "--"), ("with", "-"))):
                v = np.sort([getattr(p[k].sep, attr) for p in pairs])
                if v.size:
                    ax.step(v, np.arange(1, v.size + 1) / v.size, style, where="post", label=f"{label} avoidance")
            ax.axvline(lim, color="r", lw=0.8, label=f"NMAC {lab} ({lim:.0f} m)")
            ax.set_xlabel(f"{lab} miss at CPA (m)")
            ax.set_ylabel("fraction of encounters")
            ax.set_title(f"{name} (N={len(pairs)})", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(results: dict[str, list[tuple[EncounterRun, EncounterRun]]], path: str, per_set: int = 3) -> None:
    """Top views (east right, north up) of a few encounters: own-ship with and without, intruder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(len(names), per_set, figsize=(4.0 * per_set, 3.8 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        for j in range(per_set):
            ax = axes[i, j]
            if j >= len(results[name]):
                ax.axis("off")
                continue
            wo, wi = results[name][j]
            ax.plot(wo.own[:, 1], wo.own[:, 0], "k--", lw=1, label="own, no avoidance")
            ax.plot(wi.own[:, 1], wi.own[:, 0], "b-", lw=1.5, label="own, with avoidance")
            ax.plot(wi.intr[:, 1], wi.intr[:, 0], "r-", lw=1, label="intruder")
            if wi.active.any():
                k = int(np.argmax(wi.active))
                ax.plot(wi.own[k, 1], wi.own[k, 0], "bo", ms=4, label="first command")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{name} #{wi.spec.index}: hmd {wi.sep.miss_h_m:.0f} m / vmd {wi.sep.miss_v_m:.0f} m\n"
                         f"(without: {wo.sep.miss_h_m:.0f} / {wo.sep.miss_v_m:.0f} m)", fontsize=8)
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


