"""The study: filters x SNR x cloud cover x jitter over simulated flights (``saa study``).

Every grid cell (SNR, clouds, jitter) gets ``flights`` target-present flights; every
(clouds, jitter) pair gets ``flights`` target-free flights (the SNR does not change an
empty sky), so false alarms are measured where no target can explain them. Each flight
is simulated once and every filter runs on the same frames (paired comparisons). The
pipeline is :class:`saa.pipeline.pipeline.Pipeline` with the default configuration except the TBD
filter, avoidance off and (by default) the sky mask off (see ``StudyConfig.skymask``).

Per (filter, cell) the study reports, with 95 % intervals:

- at the detector's default threshold: detection probability (Wilson over target-frames
  and a cluster bootstrap over flights), false alarms per hour (Poisson, Garwood);
- at matched false-alarm rates (each filter at its own threshold, replayed from the
  candidates): detection probability where false alarms per frame <= ``fa_per_frame``,
  and where no false alarm occurs in the cell's whole exposure;
- at matched detection probability ``pd_match``: false alarms per hour;
- declaration range and time to CPA; the AOT encounter detection rate (ranges scaled by
  ``aot_range_scale``) and false tracks per hour.

Intervals on detection probability use a bootstrap over flights (target-frames of one
flight are not independent); differences between filters use a paired bootstrap over
the same flights.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from ..io.flight import Truth
from ..core.validate import check_choice, check_range
from .curves import SweepCounts, thresholds_from_scores
from .evaluate import EvalConfig, Evaluation, evaluate, sweep_inputs
from .results import FlightTruth, Table
from .stats import poisson_rate, wilson

FILTERS = ("hmm", "viterbi", "bank")


@dataclass(frozen=True)
class StudyConfig:
    """The grid and the flights.

    Attributes
    ----------
    filters, snr, clouds, jitter_px : tuples
        Grid axes. SNR is the simulator's peak target SNR (linear; 4, 2, 1.4 are about
        12, 6 and 3 dB).
    flights : int
        Target-present flights per (SNR, clouds, jitter) cell, and target-free flights per
        (clouds, jitter).
    seed : int
        Base seed; flight seeds derive from it.
    scenario : str
        Simulator scenario for target-present flights (``saa.sim.make_scenario``); the
        approach angle is drawn per flight in ``approach_deg`` and the time of closest
        approach in ``tcpa_s``.
    width, height, duration_s, fps : frame size and flight length (small, to stay cheap).
    fa_per_frame : float
        Matched false-alarm operating point (false alarms per frame).
    pd_match : float
        Matched detection-probability operating point.
    aot_range_scale : float
        Scale of the AOT challenge's encounter ranges (our flights stay farther than 700 m).
    workers : int
        Processes.
    max_targets : int
        Peaks a declared frame reports in the threshold replay (the detector's
        ``max_targets``, default 3; 1 = the best peak only).
    skymask : bool
        Run the pipeline's sky mask. Off by default: the study's skies have no horizon
        (``horizon=False``), and the sky mask took bright cloud fields in the lower half of
        the frame for ground and masked out the target (seen with clouds 0.1 at 320x240).
    """

    filters: tuple[str, ...] = FILTERS
    snr: tuple[float, ...] = (4.0, 2.0, 1.4)
    clouds: tuple[float, ...] = (0.0, 0.3)
    jitter_px: tuple[float, ...] = (0.0, 1.0)
    flights: int = 6
    seed: int = 0
    scenario: str = "head-on"
    approach_deg: tuple[float, float] = (150.0, 210.0)
    tcpa_s: tuple[float, float] = (18.0, 24.0)
    width: int = 320
    height: int = 240
    duration_s: float = 12.0
    fps: float = 15.0
    gate_px: float = 5.0
    fa_per_frame: float = 0.01
    pd_match: float = 0.5
    aot_range_scale: float = 3.0
    workers: int = 2
    skymask: bool = False
    max_targets: int = 3

    def __post_init__(self) -> None:
        for f in self.filters:
            check_choice("filters", f, FILTERS)
        for s in self.snr:
            check_range("snr", s, 0, 1000, lo_open=True)
        for c in self.clouds:
            check_range("clouds", c, 0, 1)
        for j in self.jitter_px:
            check_range("jitter", j, 0, 100)
        if not (self.filters and self.snr and self.clouds and self.jitter_px):
            raise ValueError("study: every grid axis needs at least one value")
        check_range("flights", self.flights, 1, 10000, integer=True)
        check_range("width", self.width, 32, 4096, integer=True)
        check_range("height", self.height, 32, 4096, integer=True)
        check_range("duration_s", self.duration_s, 0, 3600, lo_open=True)
        check_range("fps", self.fps, 0, 1000, lo_open=True)
        check_range("fa_per_frame", self.fa_per_frame, 0, None)
        check_range("pd_match", self.pd_match, 0, 1, lo_open=True)
        check_range("workers", self.workers, 1, 64, integer=True)
        check_range("max_targets", self.max_targets, 1, 100, integer=True)


@dataclass(frozen=True)
class FlightJob:
    kind: str  # "present" | "free"
    snr: float
    clouds: float
    jitter_px: float
    index: int
    seed: int


@dataclass
class FlightRun:
    """One simulated flight and every filter's output on it (picklable, compact)."""

    job: FlightJob
    flight: FlightTruth
    outputs: dict[str, dict[str, Table]] = field(default_factory=dict)
    seconds: float = 0.0


def jobs(cfg: StudyConfig) -> list[FlightJob]:
    """All flights of the study, in a fixed order with fixed seeds."""
    out = []
    s = cfg.seed * 100003
    for c in cfg.clouds:
        for j in cfg.jitter_px:
            for i in range(cfg.flights):
                s += 1
                out.append(FlightJob("free", math.nan, c, j, i, s))
            for snr in cfg.snr:
                for i in range(cfg.flights):
                    s += 1
                    out.append(FlightJob("present", snr, c, j, i, s))
    return out


def scenario_for(cfg: StudyConfig, job: FlightJob) -> Any:
    """The simulator scenario of one flight."""
    from ..sim.encounter import make_scenario

    common = dict(width=cfg.width, height=cfg.height, duration_s=cfg.duration_s, fps=cfg.fps,
                  clouds=job.clouds, jitter_px=job.jitter_px)
    if job.kind == "free":
        return make_scenario("no-intruder", **common)
    rng = np.random.default_rng(job.seed)
    return make_scenario(cfg.scenario, snr=job.snr, approach_deg=float(rng.uniform(*cfg.approach_deg)),
                         tcpa_s=float(rng.uniform(*cfg.tcpa_s)), **common)


def run_flight(cfg: StudyConfig, job: FlightJob) -> FlightRun:
    """Simulate one flight and run every filter of the study on its frames."""
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline
    from ..sim.simulator import Simulator

    t0 = time.perf_counter()
    scn = scenario_for(cfg, job)
    sim = Simulator(scn, seed=job.seed)
    frames = []
    rows: list[tuple] = []
    extra_names = ("tcpa_s", "snr", "visible")
    for frame, truths in sim.frames():
        frames.append(frame)
        for t in truths:
            rows.append((t.frame, t.time_s, t.target_id, t.x, t.y, t.range_m, t.tcpa_s, t.snr, float(t.visible)))
    a = np.asarray(rows, dtype=float).reshape(-1, 9)
    truth = Truth(a[:, 0].astype(np.int64), a[:, 1], a[:, 2].astype(np.int64), a[:, 3], a[:, 4], a[:, 5],
                  {n: a[:, 6 + i] for i, n in enumerate(extra_names)})
    flight = FlightTruth(truth, len(frames), float(scn.fps), f"{job.kind}-snr{job.snr:g}-c{job.clouds:g}-j{job.jitter_px:g}-{job.index}")
    run = FlightRun(job, flight)
    camera = scn.camera()
    for filt in cfg.filters:
        pcfg = PipelineConfig(avoid_enabled=False).with_filter(filt)
        if not cfg.skymask:
            pcfg = pcfg.with_stage("skymask", enabled=False)
        pipe = Pipeline(pcfg, camera)
        det, cand, trk = [], [], []
        for frame in frames:
            r = pipe.step(frame)
            for i in range(len(r.detections)):
                det.append((r.index, r.time_s, *r.detections.xy[i], r.detections.score[i]))
            for i in range(len(r.candidates)):
                cand.append((r.index, r.time_s, i, *r.candidates.xy[i], r.candidates.score[i], r.statistic))
            for k in r.tracks:
                trk.append((r.index, r.time_s, k.track_id, float(k.xy[0]), float(k.xy[1]), k.status))
        run.outputs[filt] = {
            "detections": _table(det, ("frame", "time_s", "x", "y", "score")),
            "candidates": _table(cand, ("frame", "time_s", "rank", "x", "y", "score", "statistic")),
            "tracks": _tracks(trk),
        }
    run.seconds = time.perf_counter() - t0
    return run


def _table(rows: list[tuple], names: tuple[str, ...]) -> Table:
    a = np.asarray(rows, dtype=float).reshape(-1, len(names))
    return Table({n: a[:, i].copy() for i, n in enumerate(names)})


def _tracks(rows: list[tuple]) -> Table:
    t = _table([r[:5] for r in rows], ("frame", "time_s", "track_id", "x", "y"))
    return Table(t.num, {"status": np.asarray([r[5] for r in rows], dtype=str)})


def _run_job(args: tuple[StudyConfig, FlightJob]) -> FlightRun:
    return run_flight(*args)


def run_flights(cfg: StudyConfig, progress: bool = False) -> Iterator[FlightRun]:
    """Run every flight (in ``cfg.workers`` processes), yielding as they finish, in order."""
    js = jobs(cfg)
    if cfg.workers == 1:
        for k, j in enumerate(js):
            r = run_flight(cfg, j)
            if progress:
                print(f"  flight {k + 1}/{len(js)} {r.flight.name} {r.seconds:.1f} s", flush=True)
            yield r
        return
    from ..sim.executor import map_ordered

    for k, r in enumerate(map_ordered(_run_job, [(cfg, j) for j in js], workers=cfg.workers)):
        if progress:
            print(f"  flight {k + 1}/{len(js)} {r.flight.name} {r.seconds:.1f} s", flush=True)
        yield r


# --------------------------------------------------------------------------- analysis
@dataclass
class CellResult:
    """One filter in one (SNR, clouds, jitter) cell: evaluations of its flights."""

    filter: str
    snr: float
    clouds: float
    jitter_px: float
    present: list[Evaluation]
    free: list[Evaluation]

    @property
    def all(self) -> list[Evaluation]:
        return self.present + self.free

    def pooled_sweep(self) -> SweepCounts:
        return SweepCounts.pool([e.sweep for e in self.all if e.sweep is not None])


def evaluate_runs(cfg: StudyConfig, runs: list[FlightRun]) -> list[CellResult]:
    """Evaluate every flight with one threshold grid per filter; group into cells."""
    ecfg = EvalConfig(gate_px=cfg.gate_px, aot_range_scale=cfg.aot_range_scale, n_thresholds=120)
    grids = {}
    for f in cfg.filters:
        vals = [sweep_inputs(r.outputs[f]["candidates"], max_targets=cfg.max_targets)[1] for r in runs]
        grids[f] = thresholds_from_scores(np.concatenate(vals) if vals else np.zeros(0), ecfg.n_thresholds)
    ev: dict[tuple[str, int], Evaluation] = {}
    for k, r in enumerate(runs):
        for f in cfg.filters:
            o = r.outputs[f]
            ev[(f, k)] = evaluate(r.flight, o["detections"], candidates=o["candidates"], tracks=o["tracks"],
                                  cfg=ecfg, name=r.flight.name, filter_name=f, thresholds=grids[f],
                                  max_targets=cfg.max_targets)
    cells = []
    for f in cfg.filters:
        for snr in cfg.snr:
            for c in cfg.clouds:
                for j in cfg.jitter_px:
                    pres = [ev[(f, k)] for k, r in enumerate(runs) if r.job.kind == "present"
                            and r.job.snr == snr and r.job.clouds == c and r.job.jitter_px == j]
                    free = [ev[(f, k)] for k, r in enumerate(runs) if r.job.kind == "free"
                            and r.job.clouds == c and r.job.jitter_px == j]
                    cells.append(CellResult(f, snr, c, j, pres, free))
    return cells


def _cluster_pd(evs: list[Evaluation], idx: int | None, *, n_boot: int = 2000, seed: int = 0
                ) -> tuple[float, float, float]:
    """Pooled detection probability over flights and its bootstrap-over-flights interval.

    ``idx`` None: at the detector's own threshold (frame metrics); else the sweep index."""
    if idx is None:
        hits = np.array([e.frame.n_hits for e in evs], float)
        n = np.array([e.frame.n_truth for e in evs], float)
    else:
        hits = np.array([e.sweep.hits[idx] for e in evs], float)  # type: ignore[union-attr]
        n = np.array([e.sweep.n_truth for e in evs], float)  # type: ignore[union-attr]
    if n.sum() == 0:
        return (math.nan,) * 3
    rng = np.random.default_rng(seed)
    b = rng.integers(0, len(evs), (n_boot, len(evs)))
    with np.errstate(invalid="ignore", divide="ignore"):
        boots = hits[b].sum(1) / n[b].sum(1)
    return (float(hits.sum() / n.sum()), float(np.nanquantile(boots, 0.025)), float(np.nanquantile(boots, 0.975)))


def operating_index(s: SweepCounts, *, fa_per_frame: float) -> int:
    """Lowest threshold whose pooled false alarms per frame are <= ``fa_per_frame``."""
    ok = np.flatnonzero(s.fa_per_frame <= fa_per_frame + 1e-12)
    return int(ok[0]) if ok.size else len(s.thresholds) - 1


def pd_index(s: SweepCounts, *, pd: float) -> int:
    """Highest threshold whose pooled detection probability is still >= ``pd`` (-1: never)."""
    ok = np.flatnonzero(s.pd >= pd - 1e-12)
    return int(ok[-1]) if ok.size else -1


def cell_row(cfg: StudyConfig, cell: CellResult) -> dict[str, Any]:
    """The table row of one (filter, cell)."""
    s = cell.pooled_sweep()
    pres = cell.present
    fm_all = [e.frame for e in cell.all]
    n_fa = sum(m.n_false_alarms for m in fm_all)
    hours = sum(m.hours for m in fm_all)
    fa_free = sum(e.frame.n_false_alarms for e in cell.free)
    h_free = sum(e.flight.hours for e in cell.free)
    pd0 = _cluster_pd(pres, None)
    i_fa = operating_index(s, fa_per_frame=cfg.fa_per_frame)
    i_zero = operating_index(s, fa_per_frame=0.0)
    pd_fa = _cluster_pd(pres, i_fa)
    pd_zero = _cluster_pd(pres, i_zero)
    i_pd = pd_index(s, pd=cfg.pd_match)
    fa_pd = poisson_rate(int(s.false_alarms[i_pd]), s.hours) if i_pd >= 0 else (math.nan,) * 3
    decl = [d for e in pres for d in e.declarations]
    rng_ = [d["range_m"] if d["declared"] else 0.0 for d in decl]
    tc = [d["tcpa_s"] for d in decl if d["declared"]]
    nv = sum(e.aot.n_valid for e in pres)
    nd = sum(e.aot.n_detected for e in pres)
    ft = sum(e.n_false_tracks or 0 for e in cell.all)
    decl_zero = [float(e.sweep.decl_range_m[:, i_zero].mean()) for e in pres if e.sweep is not None]  # type: ignore[union-attr]
    r = {
        "filter": cell.filter, "snr": cell.snr, "snr_db": 20 * math.log10(cell.snr), "clouds": cell.clouds,
        "jitter_px": cell.jitter_px, "flights_present": len(pres), "flights_free": len(cell.free),
        "frames": sum(m.n_frames for m in fm_all), "hours": hours,
        "pd_default": pd0[0], "pd_default_lo": pd0[1], "pd_default_hi": pd0[2],
        "fa_h_default": poisson_rate(n_fa, hours)[0], "fa_h_default_lo": poisson_rate(n_fa, hours)[1],
        "fa_h_default_hi": poisson_rate(n_fa, hours)[2],
        "fa_h_free_default": poisson_rate(fa_free, h_free)[0] if h_free else math.nan,
        "fa_h_free_default_lo": poisson_rate(fa_free, h_free)[1] if h_free else math.nan,
        "fa_h_free_default_hi": poisson_rate(fa_free, h_free)[2] if h_free else math.nan,
        "thr_matched_fa": float(s.thresholds[i_fa]), "fa_pf_matched": float(s.fa_per_frame[i_fa]),
        "pd_matched_fa": pd_fa[0], "pd_matched_fa_lo": pd_fa[1], "pd_matched_fa_hi": pd_fa[2],
        "pd_zero_fa": pd_zero[0], "pd_zero_fa_lo": pd_zero[1], "pd_zero_fa_hi": pd_zero[2],
        "decl_range_zero_fa_m": float(np.mean(decl_zero)) if decl_zero else math.nan,
        "fa_h_matched_pd": fa_pd[0], "fa_h_matched_pd_lo": fa_pd[1], "fa_h_matched_pd_hi": fa_pd[2],
        "targets": len(decl), "declared": int(sum(d["declared"] for d in decl)),
        "decl_range_m": float(np.mean(rng_)) if rng_ else math.nan,
        "tcpa_decl_median_s": float(np.median(tc)) if tc else math.nan,
        "warning_ok": int(sum(d["warning_ok"] for d in decl)),
        "edr": nd / nv if nv else math.nan, "edr_lo": wilson(nd, nv)[0], "edr_hi": wilson(nd, nv)[1],
        "encounters": nv, "false_tracks": ft,
        "hfar": poisson_rate(ft, hours)[0], "hfar_lo": poisson_rate(ft, hours)[1],
        "hfar_hi": poisson_rate(ft, hours)[2],
    }
    return r


def _hits_at(cells: list[CellResult], fa_per_frame: float) -> tuple[np.ndarray, np.ndarray]:
    """Per present flight: hits at each cell's matched-false-alarm threshold, and truth counts."""
    h, n = [], []
    for c in cells:
        i = operating_index(c.pooled_sweep(), fa_per_frame=fa_per_frame)
        h += [float(e.sweep.hits[i]) for e in c.present]  # type: ignore[union-attr]
        n += [float(e.sweep.n_truth) for e in c.present]  # type: ignore[union-attr]
    return np.asarray(h), np.asarray(n)


def paired_pd_difference(a: list[CellResult], b: list[CellResult], *, fa_per_frame: float,
                         n_boot: int = 2000, seed: int = 1) -> tuple[float, float, float]:
    """Pd(a) - Pd(b) at matched false alarms (each filter and cell at its own threshold),
    pooled over the cells, with a paired bootstrap over flights (both filters ran on the
    same frames, so flight k of ``a`` is flight k of ``b``)."""
    ha, n = _hits_at(a, fa_per_frame)
    hb, nb = _hits_at(b, fa_per_frame)
    if n.sum() == 0 or not np.array_equal(n, nb):
        return (math.nan,) * 3
    rng = np.random.default_rng(seed)
    bs = rng.integers(0, len(n), (n_boot, len(n)))
    d = (ha[bs].sum(1) - hb[bs].sum(1)) / n[bs].sum(1)
    return (float((ha.sum() - hb.sum()) / n.sum()), float(np.quantile(d, 0.025)), float(np.quantile(d, 0.975)))


def jitter_drop(lo: list[CellResult], hi: list[CellResult], *, fa_per_frame: float, n_boot: int = 2000,
                seed: int = 2) -> tuple[float, float, float]:
    """Pd(jittered cells) - Pd(steady cells) at matched false alarms, pooled, with a
    bootstrap over flights (different flights: resampled independently)."""
    hl, nl = _hits_at(lo, fa_per_frame)
    hh, nh = _hits_at(hi, fa_per_frame)
    if nl.sum() == 0 or nh.sum() == 0:
        return (math.nan,) * 3
    rng = np.random.default_rng(seed)
    bl = rng.integers(0, len(nl), (n_boot, len(nl)))
    bh = rng.integers(0, len(nh), (n_boot, len(nh)))
    d = hh[bh].sum(1) / nh[bh].sum(1) - hl[bl].sum(1) / nl[bl].sum(1)
    return (float(hh.sum() / nh.sum() - hl.sum() / nl.sum()), float(np.quantile(d, 0.025)),
            float(np.quantile(d, 0.975)))


def drop_difference(a_lo: list[CellResult], a_hi: list[CellResult], b_lo: list[CellResult],
                    b_hi: list[CellResult], *, fa_per_frame: float, n_boot: int = 2000, seed: int = 3
                    ) -> tuple[float, float, float]:
    """[Pd_a(hi) - Pd_a(lo)] - [Pd_b(hi) - Pd_b(lo)]: how much more filter ``a`` loses to
    jitter than ``b`` (negative: ``a`` loses more). Paired bootstrap: the same flights are
    resampled for both filters."""
    al, nl = _hits_at(a_lo, fa_per_frame)
    ah, nh = _hits_at(a_hi, fa_per_frame)
    bl, _ = _hits_at(b_lo, fa_per_frame)
    bh, _ = _hits_at(b_hi, fa_per_frame)
    if nl.sum() == 0 or nh.sum() == 0:
        return (math.nan,) * 3
    rng = np.random.default_rng(seed)
    il = rng.integers(0, len(nl), (n_boot, len(nl)))
    ih = rng.integers(0, len(nh), (n_boot, len(nh)))
    d = ((ah[ih].sum(1) / nh[ih].sum(1) - al[il].sum(1) / nl[il].sum(1))
         - (bh[ih].sum(1) / nh[ih].sum(1) - bl[il].sum(1) / nl[il].sum(1)))
    est = (ah.sum() / nh.sum() - al.sum() / nl.sum()) - (bh.sum() / nh.sum() - bl.sum() / nl.sum())
    return (float(est), float(np.quantile(d, 0.025)), float(np.quantile(d, 0.975)))
