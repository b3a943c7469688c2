"""Encounters from the encounter models: tracks, CPA placement and simulator scenarios.

Correlated model (``cor``): aircraft 1 is the own-ship, aircraft 2 the intruder;
the model gives both speeds and rates and the geometry at closest approach:
``beta`` (relative heading of the intruder at CPA, deg), ``chi`` (1: the intruder is
ahead of the own-ship at CPA, 2: behind; ATC-344), ``hmd`` (nmi) and ``vmd`` (ft,
a magnitude: the side above or below is drawn with probability 1/2). ``C_i`` is
read as the aircraft class (1: VFR code, light aircraft, wingspan 8-12 m; 2: discrete
code, 11-36 m: the model gives class 2 the faster speeds). Layer ``L`` 1..5 is
500-1200, 1200-3000, 3000-5000, 5000-12500, 12500-18000 ft AGL (altitude uniform in it).

Uncorrelated model (``uncor``, VFR 1200-code): two independent tracks, the
intruder's drawn given the own-ship's domain, airspace and altitude layer (G, A, L
are the roots of the network, so clamping them is exact conditioning). The
intruder's heading at CPA is uniform; ``hmd`` uniform in [0, hmd_max], ``vmd``
uniform in [-vmd_max, vmd_max]. Each encounter carries the weight ``|u_h|``
(horizontal relative speed): with miss distances drawn uniformly, encounters occur
at a rate proportional to it.

Tracks are flown at 1 s steps (ATC-344 kinematics: ``|hdot| <= v sin 45 deg``, speed
kept within the model's speed bins and >= 20 kt). The own-ship holds its leg
(straight and level at its sampled speed and altitude, its speed clipped to
50-115 kt, a light aircraft's envelope) so that the point-mass, JSBSim and
rendered simulations fly the same encounter; the intruder flies the model's
rates and is moved rigidly so that at ``t_cpa`` it meets the sampled geometry.
``t_cpa = clip(2000 m / closing speed, 15 s, 40 s)``: the intruder starts far
outside the cameras' detection ranges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .encounter import IntruderSpec, Scenario
from .encounters import EncounterModel
from .ownship import G_MPS2

KT = 0.514444
FT = 0.3048
NMI = 1852.0
FPM = FT / 60.0
OWN_SPEED_KT = (50.0, 115.0)
MIN_SPEED_KT = 20.0
LAYERS_FT = (500.0, 1200.0, 3000.0, 5000.0, 12500.0, 18000.0)
WINGSPAN_M = {"vfr": (8.0, 12.0), "discrete": (11.0, 36.0)}
AFTER_CPA_S = 5.0


class TabulatedTrajectory:
    """An intruder path sampled at 1 s and interpolated linearly (duck-types IntruderTrajectory)."""

    def __init__(self, spec: IntruderSpec, t: NDArray, pos: NDArray, vel: NDArray, heading: NDArray,
                 turn_rate: NDArray) -> None:
        self.spec = spec
        self.t = np.asarray(t, float)
        self.pos, self.vel = np.asarray(pos, float), np.asarray(vel, float)
        self.heading, self.turn_rate = np.unwrap(heading), np.asarray(turn_rate, float)
        self.t_cpa = float(spec.tcpa_s)
        #: one table (T, 8): position, velocity, heading, turn rate, interpolated together
        self._tab = np.column_stack([self.pos, self.vel, self.heading, self.turn_rate])
        self._dt = float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0

    def _row(self, t: float) -> NDArray[np.float64]:
        """Linear interpolation at ``t`` (clamped to the ends); the grid is uniform."""
        x = (t - self.t[0]) / self._dt
        k = int(min(max(math.floor(x), 0), len(self.t) - 2)) if len(self.t) > 1 else 0
        f = min(max(x - k, 0.0), 1.0) if len(self.t) > 1 else 0.0
        return self._tab[k] + f * (self._tab[k + 1] - self._tab[k]) if len(self.t) > 1 else self._tab[0]

    def rows(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`_row` at every time of ``t`` ((N, 8), the same arithmetic element by element)."""
        t = np.asarray(t, float)
        if len(self.t) < 2:
            return np.repeat(self._tab[:1], len(t), axis=0)
        x = (t - self.t[0]) / self._dt
        k = np.clip(np.floor(x), 0, len(self.t) - 2).astype(int)
        f = np.clip(x - k, 0.0, 1.0)[:, None]
        return self._tab[k] + f * (self._tab[k + 1] - self._tab[k])

    def positions(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) positions at the times ``t`` (vectorised)."""
        return np.column_stack([np.interp(t, self.t, self.pos[:, j]) for j in range(3)])

    def state(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float, float]]:
        r = self._row(t)
        p, v, psi, w = r[0:3], r[3:6], float(r[6]), float(r[7])
        speed = math.sqrt(float(v @ v))
        bank = math.atan(w * speed / G_MPS2)
        pitch = math.asin(max(-1.0, min(1.0, -v[2] / speed))) if speed > 0 else 0.0
        return p, v, (bank, pitch, psi)


@dataclass(frozen=True)
class ModelEncounter:
    """One sampled encounter, own-ship from the NED origin heading north."""

    model: str
    index: int
    seed: int
    own_speed_mps: float
    own_alt_m: float
    t_cpa_s: float
    hmd_m: float
    vmd_m: float
    approach_deg: float
    closing_mps: float
    layer: int
    airspace: int
    category: str
    weight: float
    wingspan_m: float
    contrast: float
    clouds: float
    lens: str
    fps: float
    track_t: NDArray[np.float64]
    track_pos: NDArray[np.float64]
    track_vel: NDArray[np.float64]
    track_heading: NDArray[np.float64]
    track_turn: NDArray[np.float64]

    @property
    def duration_s(self) -> float:
        return self.t_cpa_s + AFTER_CPA_S

    def intruder_spec(self) -> IntruderSpec:
        """The intruder at CPA as the simulator specifies one (used for its size and contrast)."""
        k = int(np.argmin(np.abs(self.track_t - self.t_cpa_s)))
        v = self.track_vel[k]
        speed = max(float(np.linalg.norm(v)), 1.0)
        return IntruderSpec(tcpa_s=self.t_cpa_s, hmd_m=self.hmd_m, vmd_m=self.vmd_m,
                            approach_deg=self.approach_deg, speed_mps=speed, wingspan_m=self.wingspan_m,
                            turn_rate_dps=float(np.clip(math.degrees(self.track_turn[k]), -30, 30)),
                            climb_mps=float(np.clip(-v[2], -0.89 * speed, 0.89 * speed)), contrast=self.contrast)

    def trajectory(self) -> TabulatedTrajectory:
        return TabulatedTrajectory(self.intruder_spec(), self.track_t, self.track_pos, self.track_vel,
                                   self.track_heading, self.track_turn)

    def scenario(self) -> Scenario:
        return Scenario(name=f"{self.model}-{self.index}", description=f"{self.model} encounter model sample",
                        intruders=(self.intruder_spec(),), own_speed_mps=self.own_speed_mps,
                        own_alt_m=self.own_alt_m, duration_s=self.duration_s, fps=self.fps, lens=self.lens,
                        clouds=self.clouds)

    def describe(self) -> dict[str, Any]:
        return {"index": self.index, "seed": self.seed, "model": self.model, "lens": self.lens,
                "t_cpa_s": round(self.t_cpa_s, 3), "hmd_m": round(self.hmd_m, 3), "vmd_m": round(self.vmd_m, 3),
                "approach_deg": round(self.approach_deg, 3), "closing_mps": round(self.closing_mps, 3),
                "own_speed_mps": round(self.own_speed_mps, 3), "own_alt_m": round(self.own_alt_m, 1),
                "layer": self.layer, "airspace": self.airspace, "category": self.category,
                "weight": round(self.weight, 6), "wingspan_m": round(self.wingspan_m, 3)}


def encounter_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of encounter ``index`` of a batch: independent of batch size and worker."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(index),))))


def fly_track(v0_mps: float, vdot: NDArray, hdot: NDArray, psidot: NDArray, v_lim: tuple[float, float],
              dt: float = 1.0) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Positions, velocities and headings of a track under per-step rates (SI units, rad/s).

    Step ``k`` applies ``vdot[k]``, ``hdot[k]``, ``psidot[k]`` over ``[k dt, (k+1) dt]``;
    ``|hdot| <= v sin 45 deg``, ``v`` clipped to ``v_lim``. Heading starts at 0 (north).
    """
    n = len(vdot)
    vdot, hdot, psidot = (np.asarray(x, float).tolist() for x in (vdot, hdot, psidot))
    lo, hi = float(v_lim[0]), float(v_lim[1])
    pos = [(0.0, 0.0, 0.0)]
    vel = []
    psi = [0.0]
    v = min(max(float(v0_mps), lo), hi)  # np.clip's minimum(maximum(x, lo), hi), on floats
    s45 = math.sin(math.pi / 4)
    for k in range(n + 1):
        hd = min(max(hdot[min(k, n - 1)], -v * s45), v * s45)
        vh = math.sqrt(max(v * v - hd * hd, 0.0))
        vel.append((vh * math.cos(psi[k]), vh * math.sin(psi[k]), -hd))
        if k == n:
            break
        psi.append(psi[k] + psidot[k] * dt)
        mid = 0.5 * (psi[k] + psi[k + 1])
        p = pos[k]
        pos.append((p[0] + dt * (vh * math.cos(mid)), p[1] + dt * (vh * math.sin(mid)), p[2] + dt * -hd))
        v = min(max(v + vdot[k] * dt, lo), hi)
    pos, vel, psi = np.array(pos), np.array(vel), np.array(psi)
    return pos, vel, psi, np.concatenate([np.asarray(psidot, float), [float(psidot[-1])]])


def _rates(model: EncounterModel, bins: NDArray, vals: NDArray, names: tuple[str, str, str], n: int,
           rng: np.random.Generator) -> NDArray[np.float64]:
    """(n, 3) per-step (vdot, hdot, psidot) in SI from the dynamic network (vdot may be static)."""
    idx = [model.var(x) for x in names]
    out = np.zeros((n, 3))
    for k in range(n):
        out[k] = vals[idx]
        model.step_rates(bins, vals, rng)
    out[:, 0] *= KT
    out[:, 1] *= FPM
    out[:, 2] = np.radians(out[:, 2])
    return out


def _place(own_speed: float, t_cpa: float, alt: float, track: tuple, approach_rad: float, hmd: float,
           vmd: float, ahead: bool | None) -> tuple[NDArray, NDArray, NDArray, float, float]:
    """Rotate and translate a track so that at ``t_cpa`` it meets the CPA geometry; returns signed hmd."""
    pos, vel, psi, _w = track
    t = np.arange(len(pos), dtype=float)
    k = t_cpa
    p_c = np.array([np.interp(k, t, pos[:, j]) for j in range(3)])
    v_c = np.array([np.interp(k, t, vel[:, j]) for j in range(3)])
    psi_c = float(np.interp(k, t, psi))
    rot = approach_rad - psi_c
    c, s = math.cos(rot), math.sin(rot)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v_i = R @ v_c
    u = v_i[:2] - np.array([own_speed, 0.0])
    nu = float(np.hypot(*u))
    n = np.array([-u[1], u[0]]) / max(nu, 1e-9)
    if n[1] < 0 or (abs(n[1]) < 1e-12 and n[0] < 0):
        n = -n  # n points to the own-ship's right (east)
    if ahead is not None:  # the sign that puts the intruder ahead (or behind) at CPA
        hmd = abs(hmd) * (1.0 if (n[0] >= 0) == ahead else -1.0)
    p_cpa = np.array([own_speed * t_cpa + hmd * n[0], hmd * n[1], -alt - vmd])
    new_pos = (R @ (pos - p_c).T).T + p_cpa
    new_vel = (R @ vel.T).T
    return new_pos, new_vel, psi + rot, hmd, nu


def sample_encounter(model: EncounterModel, index: int, seed: int, *, lens: str = "wide51", fps: float = 15.0,
                     hmd_max_m: float = 500 * FT, vmd_max_m: float = 100 * FT,
                     nmac_risk: bool = False) -> ModelEncounter:
    """Encounter ``index`` of the batch ``seed`` from a loaded model (``model.name`` cor or uncor)."""
    rng = encounter_rng(seed, index)
    if model.name.startswith("cor"):
        return _sample_cor(model, index, rng, lens, fps, nmac_risk)
    return _sample_uncor(model, index, rng, lens, fps, hmd_max_m, vmd_max_m)


def _sample_cor(model: EncounterModel, index: int, rng: np.random.Generator, lens: str, fps: float,
                nmac_risk: bool) -> ModelEncounter:
    ih, iv = model.var("hmd"), model.var("vmd")
    if nmac_risk:  # rejection, 512 candidates at a time: hmd < 500 ft and vmd < 100 ft
        for _ in range(1000):
            cand = model.sample_bins_batch(rng, 512)
            ok = np.nonzero((cand[:, ih] == 0) & (cand[:, iv] == 0))[0]
            if len(ok):
                bins = cand[ok[0]].copy()
                break
        else:
            raise RuntimeError("no NMAC-risk sample in 512000 draws")
    else:
        bins = model.sample_bins(rng)
    vals = np.array([model.value(i, int(b), rng) for i, b in enumerate(bins)])
    own = float(np.clip(vals[model.var("v_1")], *OWN_SPEED_KT)) * KT
    v2 = float(vals[model.var("v_2")]) * KT
    beta = math.radians(vals[model.var("\\beta")])
    closing = math.hypot(v2 * math.cos(beta) - own, v2 * math.sin(beta))
    t_cpa = float(np.clip(2000.0 / max(closing, 1e-3), 15.0, 40.0))
    n = int(math.ceil(t_cpa + AFTER_CPA_S)) + 1
    rates = _rates(model, bins, vals.copy(), ("\\dot v_2", "\\dot h_2", "\\dot \\psi_2"), n, rng)
    e = model.edges[model.var("v_2")]
    track = fly_track(v2, rates[:, 0], rates[:, 1], rates[:, 2], (max(e[0], MIN_SPEED_KT) * KT, e[-1] * KT))
    layer = int(vals[model.var("L")])
    alt = float(rng.uniform(LAYERS_FT[layer - 1], LAYERS_FT[layer])) * FT
    vmd = float(vals[iv]) * FT * (1.0 if rng.random() < 0.5 else -1.0)
    ahead = int(vals[model.var("\\chi")]) == 1
    pos, vel, psi, hmd, u = _place(own, t_cpa, alt, track, beta, float(vals[ih]) * NMI, vmd, ahead)
    cat = "vfr" if int(vals[model.var("C_2")]) == 1 else "discrete"
    return _finish(model.name, index, rng, own, alt, t_cpa, hmd, vmd, beta, u, layer,
                   int(vals[model.var("A")]), cat, 1.0, lens, fps, pos, vel, psi, track[3])


def _sample_uncor(model: EncounterModel, index: int, rng: np.random.Generator, lens: str, fps: float,
                  hmd_max: float, vmd_max: float) -> ModelEncounter:
    b_own = model.sample_bins(rng)
    roots = {model.var(x): int(b_own[model.var(x)]) for x in ("G", "A", "L")}
    b_int = model.sample_bins(rng, evidence=roots)
    v_own = np.array([model.value(i, int(b), rng) for i, b in enumerate(b_own)])
    v_int = np.array([model.value(i, int(b), rng) for i, b in enumerate(b_int)])
    own = float(np.clip(v_own[model.var("v")], *OWN_SPEED_KT)) * KT
    e = model.edges[model.var("v")]
    v_lim = (max(e[0], MIN_SPEED_KT) * KT, e[-1] * KT)
    v2 = float(np.clip(v_int[model.var("v")] * KT, *v_lim))
    approach = float(rng.uniform(0.0, 2 * math.pi))
    closing = math.hypot(v2 * math.cos(approach) - own, v2 * math.sin(approach))
    t_cpa = float(np.clip(2000.0 / max(closing, 1e-3), 15.0, 40.0))
    n = int(math.ceil(t_cpa + AFTER_CPA_S)) + 1
    rates = _rates(model, b_int, v_int.copy(), ("\\dot v", "\\dot h", "\\dot \\psi"), n, rng)
    track = fly_track(v2, rates[:, 0], rates[:, 1], rates[:, 2], v_lim)
    alt = float(v_own[model.var("L")]) * FT
    hmd = float(rng.uniform(0.0, hmd_max)) * (1.0 if rng.random() < 0.5 else -1.0)
    vmd = float(rng.uniform(-vmd_max, vmd_max))
    pos, vel, psi, hmd, u = _place(own, t_cpa, alt, track, approach, hmd, vmd, None)
    layer = int(b_own[model.var("L")]) + 1
    return _finish(model.name, index, rng, own, alt, t_cpa, hmd, vmd, approach, u, layer,
                   int(v_own[model.var("A")]), "vfr", u, lens, fps, pos, vel, psi, track[3])


def _finish(name: str, index: int, rng: np.random.Generator, own: float, alt: float, t_cpa: float, hmd: float,
            vmd: float, approach: float, closing: float, layer: int, airspace: int, cat: str, weight: float,
            lens: str, fps: float, pos: NDArray, vel: NDArray, psi: NDArray, turn: NDArray) -> ModelEncounter:
    span = float(rng.uniform(*WINGSPAN_M[cat]))
    contrast = float(rng.uniform(-0.35, -0.2))
    clouds = float(rng.uniform(0.0, 0.3))
    seed = int(rng.integers(0, 2**31 - 1))
    return ModelEncounter(name, index, seed, own, alt, t_cpa, hmd, vmd, math.degrees(approach) % 360.0, closing,
                          layer, airspace, cat, weight, span, contrast, clouds, lens, fps,
                          np.arange(len(pos), dtype=float), pos, vel, psi, turn)
