"""Calibrate the detection thresholds on target-free synthetic sky (outside the flight core).

Method
------
1. Render ``frames`` target-free uint8 frames of ``shape`` (``sky="gaussian"``): a smooth sky
   gradient (brighter toward the bottom, as toward the horizon, plus a weak
   horizontal slope) with Gaussian sensor noise of ``sigma_grey`` grey levels,
   rounded and clipped to 8 bits; seeded.
2. Run enhancement (default bottom-hat with the 1x5 + 5x1 line pair) and the
   filter, record the statistic gamma_k; drop the first ``burn_in`` frames
   (the statistic starts at 0).
3. Split the trace into blocks of ``block_frames`` frames and take each
   block's maximum. Block maxima of a stationary, weakly dependent sequence
   are Gumbel distributed (extreme-value theory; the statistic is an
   exponentially weighted average with memory ~1/(1 - beta) frames, much
   shorter than a block), so fit ``gumbel_r(loc, scale)`` by maximum likelihood.
4. A false-alarm budget of one false declaration per ``budget_hours`` flight
   hours at ``fps`` frames/s allows, per block, the exceedance probability
   ``p = block_frames / (budget_hours * 3600 * fps)``; the threshold is the
   Gumbel quantile ``t = loc - scale * ln(-ln(1 - p))``.

With ``sky="sim"`` step 1-2 are instead ``flights`` simulated target-free
flights (:mod:`saa.sim`, scenario ``no-intruder``, clear sky by default)
through the whole front end of :class:`saa.pipeline.pipeline.Pipeline`, and the block
maxima of all flights are pooled. The detector's defaults are the larger of
the two calibrations (:mod:`saa.detect`).

The default budget, one false declaration per 10 h at 15 frames/s, is below
the < 1.7 false alarms per hour reported for the chapter's system (Lai et al.,
DICTA 2011) because the tracker and the assessment add their own false alarms.
The fit extrapolates far beyond the observed block maxima (report it: the
largest observed statistic is printed next to the threshold). Real sky
(clouds, haze, jitter) has heavier tails than this model: recalibrate on your
own target-free footage.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from ..enhance.enhancer import EnhanceConfig, Enhancer
from ..core.errors import ConfigError
from ..tbd import TBDConfig, make_filter
from ..core.validate import check_choice, check_range

__all__ = ["CalibrationResult", "calibrate", "sky_frames", "statistic_trace"]


def sky_frames(shape: tuple[int, int], n: int, *, seed: int = 0, sigma_grey: float = 3.0,
               level: float = 130.0) -> Iterator[NDArray[np.uint8]]:
    """Target-free synthetic sky frames (H, W) uint8: smooth gradient plus Gaussian noise."""
    H, W = shape
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    base = (level + 50.0 * (yy / H) ** 2 + 10.0 * xx / W).astype(np.float32)
    for _ in range(n):
        img = base + rng.standard_normal((H, W), dtype=np.float32) * np.float32(sigma_grey)
        yield np.clip(np.rint(img), 0, 255).astype(np.uint8)


def pipeline_trace(filter: str, *, seconds: float, seed: int, clouds: float = 0.0,
                   pipeline_cfg: object | None = None) -> NDArray[np.float64]:
    """gamma_k of the whole front end on a simulated target-free flight.

    The simulator's ``no-intruder`` scenario (PSF blur, read and shot noise,
    attitude jitter, sky gradient; cloud coverage ``clouds``, default 0: clear
    sky; :mod:`saa.sim`) runs through :class:`saa.pipeline.pipeline.Pipeline` (stabilise,
    sky mask, enhance, filter; tracking off) with ``tbd.filter = filter``.
    Clouds are clutter, not noise: with clouds the statistic measures the
    clutter handling (:mod:`saa.enhance.clutter`), and a threshold calibrated on them
    is far higher.
    """
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline
    from ..sim.encounter import make_scenario
    from ..sim.simulator import Simulator

    scn = make_scenario("no-intruder", duration_s=float(seconds), clouds=float(clouds))
    sim = Simulator(scn, seed=seed)
    base = pipeline_cfg if isinstance(pipeline_cfg, PipelineConfig) else PipelineConfig()
    cfg = base.replace(track_enabled=False).with_filter(filter)
    pipe = Pipeline(cfg, sim.camera)
    return np.array([pipe.step(frame).statistic for frame, _ in sim.frames()], np.float64)


def statistic_trace(frames: Iterator[NDArray[np.uint8]], shape: tuple[int, int], *,
                    tbd: TBDConfig, enhance: EnhanceConfig | None = None) -> NDArray[np.float64]:
    """gamma_k of the filter ``tbd.filter`` over ``frames`` (enhancement applied first)."""
    enh = Enhancer(enhance or EnhanceConfig())
    f = make_filter(tbd, shape)
    return np.array([f.step(enh.step(img)).statistic for img in frames], np.float64)


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated threshold and how it was obtained."""

    filter: str
    threshold: float
    shape: tuple[int, int]
    frames: int
    seed: int
    burn_in: int
    block_frames: int
    n_blocks: int
    budget_hours: float
    fps: float
    exceed_prob_per_block: float
    gumbel_loc: float
    gumbel_scale: float
    max_observed: float
    mean: float
    std: float
    enhance: dict = field(default_factory=dict)
    sky: str = "gaussian"
    flights: int = 1
    clouds: float = 0.0

    def describe(self) -> str:
        """Several lines saying the threshold and how it was obtained."""
        H, W = self.shape
        if self.sky == "sim":
            src = (f"  simulated no-intruder flights through the pipeline, {W}x{H}, "
                   f"{self.flights} flights of {self.frames // self.flights} frames (seeds "
                   f"{self.seed}..{self.seed + self.flights - 1}), cloud cover {self.clouds:g}, "
                   f"first {self.burn_in} of each dropped")
        else:
            src = (f"  target-free synthetic sky {W}x{H}, {self.frames} frames (seed {self.seed}), "
                   f"first {self.burn_in} dropped; enhance {self.enhance}")
        return "\n".join([
            f"filter {self.filter}: threshold {self.threshold:.4f}",
            src,
            f"  statistic mean {self.mean:.4f}, std {self.std:.4f}, max observed {self.max_observed:.4f}",
            f"  Gumbel fit of {self.n_blocks} block maxima ({self.block_frames} frames each): "
            f"loc {self.gumbel_loc:.4f}, scale {self.gumbel_scale:.4f}",
            f"  budget: 1 false declaration per {self.budget_hours:g} h at {self.fps:g} fps "
            f"-> P(block max > t) = {self.exceed_prob_per_block:.3g}",
        ])


def calibrate(filter: str = "bank", *, frames: int = 2000, seed: int = 0,
              shape: tuple[int, int] = (768, 1024), burn_in: int = 60, block_frames: int = 30,
              budget_hours: float = 10.0, fps: float = 15.0, sigma_grey: float = 3.0,
              tbd: TBDConfig | None = None,
              enhance: EnhanceConfig | None = None, sky: str = "gaussian",
              flights: int = 8, clouds: float = 0.0) -> CalibrationResult:
    """Threshold of ``filter`` for the false-alarm budget (see module docstring).

    ``sky="gaussian"``: one long sequence of :func:`sky_frames` through the
    enhancement and the filter. ``sky="sim"``: ``flights`` simulated
    target-free flights of ``frames // flights`` frames each (seeds ``seed`` ..
    ``seed + flights - 1``) through the whole pipeline front end
    (:func:`pipeline_trace`, 1024x768 wide lens, ``shape`` ignored); the burn-in is
    dropped from each flight and block maxima are pooled.

    Examples
    --------
    >>> r = calibrate("hmm", frames=200, shape=(48, 64), burn_in=20, block_frames=10)
    >>> r.threshold > r.max_observed > r.mean
    True
    """
    check_choice("filter", filter, ("hmm", "viterbi", "bank"))
    check_range("frames", frames, 1, 10_000_000, integer=True)
    check_range("burn_in", burn_in, 0, 100_000, integer=True)
    check_range("block_frames", block_frames, 2, 100_000, integer=True)
    check_range("budget_hours", budget_hours, 0, 1e6, lo_open=True)
    check_range("fps", fps, 0, 1e4, lo_open=True)
    check_choice("sky", sky, ("gaussian", "sim"))
    check_range("flights", flights, 1, 10_000, integer=True)
    check_range("clouds", clouds, 0, 1)
    if sky == "gaussian":
        flights = 1
    per = frames // flights
    n_per = (per - burn_in) // block_frames
    n_blocks = n_per * flights
    if n_blocks < 10:
        raise ConfigError(f"frames: need at least {flights} x (burn_in + {-(-10 // flights)} blocks) = "
                          f"{flights * (burn_in + -(-10 // flights) * block_frames)} frames, got {frames}")
    tcfg = dataclasses.replace(tbd or TBDConfig(), filter=filter)
    ecfg = enhance or EnhanceConfig()
    tails = []
    for i in range(flights):
        if sky == "gaussian":
            g = statistic_trace(sky_frames(shape, frames, seed=seed, sigma_grey=sigma_grey), shape,
                                tbd=tcfg, enhance=ecfg)
        else:
            fps_sim = 15.0
            g = pipeline_trace(filter, seconds=(per + 0.5) / fps_sim, seed=seed + i,
                               clouds=clouds)
            shape = (768, 1024)
        tails.append(g[burn_in:burn_in + n_per * block_frames])
    tail = np.concatenate(tails)
    maxima = tail.reshape(n_blocks, block_frames).max(axis=1)
    loc, scale = stats.gumbel_r.fit(maxima)
    p = block_frames / (budget_hours * 3600.0 * fps)
    thr = float(loc - scale * math.log(-math.log1p(-p)))
    return CalibrationResult(
        filter=filter, threshold=thr, shape=tuple(shape), frames=frames, seed=seed,
        burn_in=burn_in, block_frames=block_frames, n_blocks=n_blocks,
        budget_hours=budget_hours, fps=fps, exceed_prob_per_block=p, gumbel_loc=float(loc),
        gumbel_scale=float(scale), max_observed=float(tail.max()), mean=float(tail.mean()),
        std=float(tail.std()), enhance=asdict(ecfg), sky=sky, flights=flights,
        clouds=clouds if sky == "sim" else 0.0)



def target_frames(shape: tuple[int, int], n: int, *, snr: float, seed: int = 0,
                  sigma_grey: float = 3.0, speed_px: float = 0.3,
                  level: float = 130.0) -> Iterator[NDArray[np.uint8]]:
    """As :func:`sky_frames` plus one dark point target ``snr * sigma_grey`` deep.

    The target starts at a seeded random point of the central half of the frame
    and moves at ``speed_px`` pixels per frame in a seeded random direction.
    """
    H, W = shape
    rng = np.random.default_rng(seed + 7_919)
    x0, y0 = rng.uniform(W / 4, 3 * W / 4), rng.uniform(H / 4, 3 * H / 4)
    th = rng.uniform(0, 2 * math.pi)
    for k, img in enumerate(sky_frames(shape, n, seed=seed, sigma_grey=sigma_grey, level=level)):
        x = int(round(x0 + speed_px * k * math.cos(th)))
        y = int(round(y0 + speed_px * k * math.sin(th)))
        if 0 <= x < W and 0 <= y < H:
            img[y, x] = np.uint8(max(0.0, float(img[y, x]) - snr * sigma_grey))
        yield img


def compare_filters(*, shape: tuple[int, int] = (192, 256), calib_frames: int = 1500,
                    runs: int = 8, frames: int = 80, snr: float = 3.0, seed: int = 0,
                    budget_hours: float = 10.0, fps: float = 15.0) -> list[dict]:
    """Detection at the calibrated threshold, per filter: which filter measures best.

    Each filter is calibrated on ``shape`` (same budget), then run on ``runs``
    seeded sequences with one target at ``snr``; reported: the share of runs
    declared within ``frames`` frames, the median first-declaration frame, and
    the mean margin ``(gamma - threshold)`` over the last half of the frames.
    """
    out = []
    for name in ("hmm", "viterbi", "bank"):
        cal = calibrate(name, frames=calib_frames, seed=seed, shape=shape,
                        budget_hours=budget_hours, fps=fps)
        first, margin = [], []
        for r in range(runs):
            g = statistic_trace(target_frames(shape, frames, snr=snr, seed=seed + 1 + r), shape,
                                tbd=TBDConfig(filter=name))
            hit = np.nonzero(g > cal.threshold)[0]
            first.append(int(hit[0]) if len(hit) else -1)
            margin.append(float(np.mean(g[frames // 2:] - cal.threshold)))
        found = [f for f in first if f >= 0]
        out.append({"filter": name, "threshold": cal.threshold,
                    "declared": len(found) / runs,
                    "median_first_frame": float(np.median(found)) if found else float("nan"),
                    "mean_margin": float(np.mean(margin))})
    return out
