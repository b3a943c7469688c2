"""Hand-chosen closed-loop encounter sets (``saa closedloop --set NAME``).

Each encounter of a set is sampled from seeded uniform ranges (time to closest
approach, horizontal and vertical miss distance, approach angle, speeds, SNR,
cloud cover) and turned into a :class:`saa.sim.encounter.Scenario`. The
encounter-model sampler (:mod:`saa.sim.encounters`) is the standard's
alternative; these sets are the controlled corner cases (head-on at two lenses,
well-clear crossing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.camera import LENSES
from .encounter import IntruderSpec, Scenario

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

