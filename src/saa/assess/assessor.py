"""Threat assessment: the constant-bearing test, looming, time to collision, alert levels.

Chapter sec. 10.1 and 10.6.1: aircraft that converge at constant velocity on a
collision course keep a constant bearing, so the intruder is a stationary
feature once the own-ship's rotation is removed; traffic that sweeps across
the image is not a threat. Angles alone cannot tell a collision course from a
feature at infinity (a cloud edge), so a warning also requires the target to grow.

Per confirmed track, from the tracker's level-frame rates:

* line-of-sight rate ``omega = sqrt((cos(e) a_dot)^2 + e_dot^2)``; a miss by ``d`` at
  time to go ``tau`` has ``omega = d / (v tau^2)``, so ``warn_rate_mradps = 8`` is a
  152 m (NMAC) miss at ``tau`` 15-20 s;
* looming ``L``: least-squares slope of ``ln`` contrast (or score) over a window
  (``L = 2 v / r`` for an unresolved target);
* predicted miss ratio ``d / r = omega tau_L`` with ``tau_L = n / L`` (range-free);
* time to collision from image expansion, ``tau = 1 / (d ln s / dt)`` (Lee's tau);
* the level (none / advisory / warning) with hysteresis, so it does not flicker.

The derivations, the default thresholds and the test are in the Notes of
:class:`Assessor`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..core.types import Alert, Track
from ..core.validate import check_choice, check_range

LEVELS = ("none", "advisory", "warning")
_RANK = {name: i for i, name in enumerate(LEVELS)}


@dataclass(frozen=True)
class AssessConfig:
    """Assessment settings (see the module Notes for where the defaults come from).

    Parameters
    ----------
    warn_rate_mradps, advisory_rate_mradps : float
        Line-of-sight rate thresholds (mrad/s).
    k_sigma : float
        Confidence multiplier on the rate one-sigma.
    max_rate_sigma_mradps : float
        A track's rate must be known this well before it can warn.
    up_frames, down_frames : int
        Hysteresis: consecutive frames needed to raise / lower the level.
    warn_persist_s : float
        A warning also needs this long of an uninterrupted steady line of sight:
        frames on which the angles alone make the track a warning candidate
        (constant bearing or a small miss ratio), looming or not (the track shows
        an advisory meanwhile). False tracks from clutter are short and
        intermittent (1.5-4 s on the simulator's 50%-cloud flights), real
        intruders are tracked for tens of seconds: 3 s costs a threat up to 3 s
        of warning time and removes most clutter warnings. The streak does not
        wait for looming: a track steady for 3 s warns as soon as it looms,
        since looming is significant late at the 51-degree lens's ranges and
        the track is often lost soon after.
    looming_window_s : float
        Longest history used by the looming and expansion fits (s).
    looming_min_span_s : float
        Shortest history (s) on which growth or shrinking may be declared.
    min_looming_per_s : float
        Smallest growth rate of ln(score) that counts as looming (1/s): ``2 v / r``
        is 0.02/s for a 50 m/s closure at 5 km.
    looming_sigma : float
        Growth and shrinking are significant beyond this many standard errors
        (one-sided false-cue rate ~3e-5 per independent window for Gaussian
        score noise).
    looming : str
        How the looming cue gates warnings: ``'off'``, ``'veto'`` or ``'require'``
        (see the module Notes).
    miss_ratio_max : float
        A looming track whose predicted miss over range ``(omega + k sigma) tau_L``
        is below this is a warning candidate (0 disables the test).
    looming_exponent : float
        ``n`` of a looming signal growing as ``r^-n``: the time to go is ``n / L``.
    """

    warn_rate_mradps: float = 8.0
    advisory_rate_mradps: float = 20.0
    k_sigma: float = 2.0
    max_rate_sigma_mradps: float = 2.0
    up_frames: int = 5
    down_frames: int = 15
    warn_persist_s: float = 3.0
    looming_window_s: float = 10.0
    looming_min_span_s: float = 2.0
    min_looming_per_s: float = 0.02
    looming_sigma: float = 4.0
    looming: str = "require"
    miss_ratio_max: float = 0.25
    looming_exponent: float = 2.0

    def __post_init__(self) -> None:
        check_range("assess.warn_rate_mradps", self.warn_rate_mradps, 0, 1e4, lo_open=True)
        check_range("assess.advisory_rate_mradps", self.advisory_rate_mradps, self.warn_rate_mradps, 1e4)
        check_range("assess.k_sigma", self.k_sigma, 0, 10)
        check_range("assess.max_rate_sigma_mradps", self.max_rate_sigma_mradps, 0, 1e4, lo_open=True)
        check_range("assess.up_frames", self.up_frames, 1, 1000, integer=True)
        check_range("assess.down_frames", self.down_frames, 1, 1000, integer=True)
        check_range("assess.warn_persist_s", self.warn_persist_s, 0, 60)
        check_range("assess.looming_window_s", self.looming_window_s, 0, 60, lo_open=True)
        check_range("assess.looming_min_span_s", self.looming_min_span_s, 0, self.looming_window_s)
        check_range("assess.min_looming_per_s", self.min_looming_per_s, 0, 100)
        check_range("assess.looming_sigma", self.looming_sigma, 0, 100)
        check_choice("assess.looming", self.looming, ("off", "veto", "require"))
        check_range("assess.miss_ratio_max", self.miss_ratio_max, 0, 1)
        check_range("assess.looming_exponent", self.looming_exponent, 0, 10, lo_open=True)


def los_rate(track: Track) -> tuple[float, float]:
    """Line-of-sight angular speed and its (conservative) one-sigma, rad/s."""
    c = math.cos(track.elevation) if math.isfinite(track.elevation) else 1.0
    wa = c * track.bearing_rate
    we = track.elevation_rate
    sd = np.asarray(track.rate_std, dtype=float)
    return math.hypot(wa, we), max(c * float(sd[0]), float(sd[1]))


def log_slope(t: Sequence[float], v: Sequence[float]) -> tuple[float, float]:
    """Least-squares slope of ``ln v`` against ``t`` and its standard error (NaN if < 3 points).

    Examples
    --------
    >>> s, se = log_slope([0.0, 1.0, 2.0], [1.0, math.e, math.e ** 2])
    >>> round(s, 12), round(se, 12)
    (1.0, 0.0)
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(t) & np.isfinite(v) & (v > 0)
    t, y = t[ok], np.log(v[ok])
    n = len(t)
    if n < 3 or np.ptp(t) <= 0:
        return float("nan"), float("nan")
    tc = t - t.mean()
    sxx = float(tc @ tc)
    slope = float(tc @ (y - y.mean())) / sxx
    resid = y - y.mean() - slope * tc
    se = math.sqrt(max(float(resid @ resid), 0.0) / (n - 2) / sxx)
    return slope, se


def time_to_collision(t: Sequence[float], size: Sequence[float]) -> float:
    """Lee's tau from image expansion: ``1 / (d ln s / dt)`` (s); NaN unless growing.

    Examples
    --------
    >>> r = 1000.0 - 50.0 * np.arange(5)          # range closing at 50 m/s
    >>> round(time_to_collision(np.arange(5), 10.0 / r))  # about r/v = 900/50 s at the middle
    18
    """
    slope, _ = log_slope(t, size)
    return 1.0 / slope if math.isfinite(slope) and slope > 0 else float("nan")


def _phi(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


@dataclass
class _State:
    level: str = "none"
    up: int = 0
    down: int = 0
    bound: int = 0
    warn_since: float | None = None
    loomed: bool = False
    times: deque = field(default_factory=deque)
    scores: deque = field(default_factory=deque)
    sizes: deque = field(default_factory=deque)


class Assessor:
    """Collision-course assessment per track: ``step(time_s, tracks) -> list[Alert]``.

    Returns one :class:`saa.core.types.Alert` per confirmed or coasting track (level
    'none' included), sorted by track id; tentative tracks are not assessed.

    Notes
    -----
    **Line-of-sight rate.** A target at range ``r`` closing at ``v`` whose closest
    approach is at miss distance ``d`` has relative velocity ``v_perp ~ d v / r``
    across the line of sight, so the line-of-sight angular rate is::

        omega ~ v_perp / r = d v / r^2          (near head-on geometry)

    A true collision course (``d = 0``) has ``omega = 0`` and its estimate is
    noise: with tracker rate one-sigma ``sigma`` (tenths to one mrad/s after a
    second of track at 15 fps, 0.5 px, 0.87 mrad/px) the magnitude of a zero-mean
    2-D estimate is Rayleigh with mean ``1.25 sigma``. The tracker's rates are in
    the local level frame (own rotation removed, :mod:`saa.track.tracker`), and::

        omega = sqrt((cos(elevation) * bearing_rate)^2 + elevation_rate^2)
        sigma_omega = max(cos(elevation) * rate_std[0], rate_std[1])    (conservative)

    **Thresholds (defaults).** With ``tau = r / v`` the time to go, the rate of a
    miss by ``d`` is ``omega = d / (v tau^2)``. The warning must come by
    ``tau ~ 12.5 s`` (the pilot's response time, the chapter after [62]) plus a
    margin: at ``tau = 20 s`` and 50 m/s closure, the near-mid-air-collision radius
    ``d = 152 m`` (500 ft) gives ``omega = 7.6 mrad/s``; at ``tau = 15 s`` and 90 m/s
    it gives 7.5 mrad/s. Hence ``warn_rate_mradps = 8``: tracks whose line of sight
    is confidently slower than that are inside the NMAC cylinder at the time a
    warning is due. The price: earlier (larger ``tau``) the same threshold admits
    larger misses (``d = omega v tau^2``: 340 m at ``tau = 30 s``, 50 m/s), which
    only the later rate growth reveals; hysteresis then lowers the level.
    ``advisory_rate_mradps = 20``: misses up to ~400 m at
    ``tau = 20 s``, the traffic worth watching. The library's crossing encounter
    (400 m miss, 35 m/s relative speed, CPA at 30 s) starts at ``omega ~ 11``
    mrad/s and only grows; crossing traffic at ``v_perp`` 20-60 m/s and 1-3 km
    has ``omega`` ~ 7-60 mrad/s, and (unlike a collision course) does not also loom
    steadily while its rate stays low. A turning intruder on a collision course
    breaks the constant-bearing premise (its line of sight curves): the test can
    miss it until late.

    **Test.** Per confirmed track, with ``k = k_sigma``:

    - *warning* candidate when the upper bound ``omega + k sigma_omega < warn`` and
      ``sigma_omega <= max_rate_sigma_mradps`` (confidently constant bearing), and
      the looming condition of ``looming`` holds:

      - ``'off'``: none; looming is measured and reported only.
      - ``'veto'``: the target must not be significantly shrinking (a receding
        target on a constant bearing is leaving).
      - ``'require'`` (default): it must be significantly growing (and not shrinking).

      Angles alone cannot tell a collision course from a feature at infinity (a
      cloud edge, a distant landmark): both have a constant line of sight once own
      rotation is removed; only the target grows. ``'require'`` therefore rejects
      stationary clutter. It needs a signal that follows the target's contrast or
      size: the pipeline measures both for every detection (:mod:`saa.detect.photometry`) and
      the tracks carry them; the temporal filter's score alone would not do (it
      *falls* as the target closes and outgrows the morphology's scale). Measured on
      ``saa scenarios --mode pipeline`` (51 deg lens): every tracked collision course
      on a constant bearing warned 24-31 s before CPA with ``'require'`` and the
      miss ratio and steady-bearing persistence below (27-28 s with ``'off'`` and
      neither), crossing never warned, no false warnings.
    - *warning* candidate also when the track is looming and its **predicted miss
      ratio** is small (see below): ``(omega + k sigma_omega) * tau_L < miss_ratio_max``,
      with the rate known as above and the same looming condition. This catches the
      near misses whose line-of-sight rate has already outgrown the fixed
      ``warn_rate_mradps`` by the time looming is significant.
    - *advisory* candidate when ``omega - k sigma_omega < advisory`` (collision course
      cannot be excluded), or a warning candidate that fails the looming condition.
    - else *none*.

    ``confidence = Phi((warn - omega) / sigma_omega)``: the probability, under the
    Gaussian approximation, that the rate is below the warning threshold.

    **Looming.** Least-squares slope ``L`` (1/s) of ``ln(A)`` of the measured contrast ``A``
    (the detection score when no contrast is measured) over the last
    ``looming_window_s`` of associated detections, with its standard error ``se``. For an
    unresolved target the integrated contrast grows as ``1/r^2`` so ``L = 2 v / r``;
    for a resolved one the size grows as ``1/r`` (the simulator's peak SNR grows
    roughly as ``1/r`` between 1.5 km and 0.5 km: the target is resolved in span).
    "Significant" means ``L > looming_sigma * se`` and ``L > min_looming_per_s``
    over a history spanning at least ``looming_min_span_s``; once seen, growth is
    held for the track until it is significantly shrinking (so the 4-sigma test
    flickering near its threshold does not break the warning's persistence). With ln-score noise
    ``s_n`` per frame at ``f`` fps over a history ``W``,
    ``se ~ s_n / (sqrt(f W) * W / sqrt(12))``: 0.0085/s for ``s_n = 0.3``, 15 fps,
    ``W = 10 s``, so a closure at ``v`` with ``L ~ v / r`` is looming below
    ``r ~ v / 0.034``: 1.5 km at 50 m/s. The long window is what makes this
    sensitive: the growth is slow (``v / r`` ~ 0.03-0.1/s at 0.5-1.5 km) and the
    score noisy; a shorter window would see it only inside ~600 m.

    **Predicted miss ratio** (range-free zero-effort miss). For straight-line relative
    motion the miss distance at closest approach is ``d = r^2 omega / v`` (the
    angular momentum ``|r x v| = d v = r^2 omega``), so with the time to go
    ``tau = r / v``::

        d / r = omega * tau

    the sine of the angle between the line of sight and the relative velocity: no
    range and no speed are needed, only the time to go, which the looming rate
    gives. A signal that grows as ``r^-n`` has ``L = n v / r``, so
    ``tau_L = looming_exponent / L``; we take ``n = 2`` (the inverse-square law of an
    unresolved target's integrated contrast). A resolved target grows more slowly
    (``n`` between 1 and 2, measured ~1.6 in the closed-loop encounters), so
    ``tau_L`` overestimates the time to go and the ratio errs towards "miss" (fewer
    warnings); Koschmieder attenuation adds ``3.912 r / V`` to ``n`` (0.4 at 1 km in
    10 km visibility), the other way. The rate enters with its upper bound
    ``omega + k sigma_omega``. Threshold ``miss_ratio_max = 0.25``: a miss within
    twice the NMAC radius (300 m) at 1.2 km, about where the 51-degree lens first
    tracks a small aircraft (``d / r`` of a 152 m miss is 0.15-0.2 at the
    750-1000 m where a warning 15-20 s ahead of a 50 m/s closure is due). Crossing
    traffic that passes 650 m or more ahead has ``d / r >= 0.5`` inside 1.3 km; a
    feature at infinity does not loom and never gets a ratio.

    **Time to collision from image expansion** (resolved targets, sizes supplied):
    ``s ~ b / r`` so ``tau = r / v = s / (ds/dt) = 1 / (d ln s / dt)`` (Lee's tau),
    fitted over the same window. Without significant expansion, a track whose looming
    signal is significantly growing this frame gets the looming time to go
    ``tau_L = looming_exponent / L`` instead (an overestimate for a resolved target, see
    the miss ratio); NaN otherwise. The avoider holds its escape until that time has
    passed.

    **Hysteresis.** The reported level moves up to a higher candidate only after
    ``up_frames`` consecutive frames of candidates at least that high (a warning
    only after ``warn_persist_s`` of an uninterrupted steady line of sight, looming or
    not), and down
    only after ``down_frames`` consecutive frames of lower candidates, so it does
    not flicker. A coasting track keeps its level and its streaks (no new
    evidence either way: a missed detection neither confirms nor breaks a streak).

    Examples
    --------
    >>> a = Assessor(AssessConfig(up_frames=2, warn_persist_s=0.0, looming="off"))
    >>> trk = Track(1, np.zeros(2), 0.0, 0.0, 1e-4, 0.0, np.array([2e-4, 2e-4]), "confirmed")
    >>> [a.step(k / 15, [trk])[0].level for k in range(3)]
    ['none', 'warning', 'warning']
    """

    def __init__(self, config: AssessConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget every track's history and level."""
        self._states: dict[int, _State] = {}

    def step(self, time_s: float, tracks: Sequence[Track],
             sizes: Mapping[int, float] | None = None) -> list[Alert]:
        """Assess this frame's tracks.

        Parameters
        ----------
        time_s : float
            Frame time (s).
        tracks : sequence of saa.core.types.Track
            The tracker's output for this frame.
        sizes : mapping track_id -> size (pixels), optional
            Apparent size of resolved targets, for the time to collision.
        """
        cfg = self.config
        t = float(time_s)
        live = [tr for tr in tracks if tr.status in ("confirmed", "coasting")]
        ids = {tr.track_id for tr in live}
        for tid in list(self._states):
            if tid not in ids:
                del self._states[tid]
        alerts = []
        for tr in sorted(live, key=lambda x: x.track_id):
            st = self._states.setdefault(tr.track_id, _State())
            self._remember(st, t, tr, None if sizes is None else sizes.get(tr.track_id))
            alerts.append(self._assess(st, tr, t))
        return alerts

    def _remember(self, st: _State, t: float, tr: Track, size: float | None) -> None:
        w = self.config.looming_window_s
        # the looming signal: the measured contrast of the feature when the pipeline
        # supplies it (saa.detect.photometry), else the detection score
        sig = tr.amplitude if math.isfinite(tr.amplitude) else tr.score
        if tr.status == "confirmed" and math.isfinite(sig):
            st.times.append(t)
            st.scores.append(float(sig))
            st.sizes.append(float(tr.size_px) if size is None else float(size))
        while st.times and st.times[0] < t - w:
            st.times.popleft()
            st.scores.popleft()
            st.sizes.popleft()

    def _assess(self, st: _State, tr: Track, t: float) -> Alert:
        cfg = self.config
        k = cfg.k_sigma
        w, s = los_rate(tr)
        warn = 1e-3 * cfg.warn_rate_mradps
        adv = 1e-3 * cfg.advisory_rate_mradps
        loom, loom_se = log_slope(st.times, st.scores)
        kl = cfg.looming_sigma
        full = bool(st.times) and st.times[-1] - st.times[0] >= cfg.looming_min_span_s
        growing = full and math.isfinite(loom) and loom > kl * loom_se and loom > cfg.min_looming_per_s
        shrinking = full and math.isfinite(loom) and loom < -kl * loom_se and loom < -cfg.min_looming_per_s
        g_size, g_se = log_slope(st.times, st.sizes)
        expanding = (full and math.isfinite(g_size) and g_size > kl * g_se
                     and g_size > cfg.min_looming_per_s)
        ttc = 1.0 / g_size if expanding else float("nan")
        if expanding:
            growing = True
        elif growing:  # no expansion measured: the time to go of the looming signal (r^-n)
            ttc = cfg.looming_exponent / loom
        # an approach does not stop: once seen, growth holds until the target shrinks
        st.loomed = (st.loomed or growing) and not shrinking
        growing = st.loomed
        conf = _phi((warn - w) / s) if s > 0 else float(w < warn)
        known = s <= 1e-3 * cfg.max_rate_sigma_mradps

        # predicted miss over range, omega * tau, with the time to go from the looming rate
        tau_l = cfg.looming_exponent / loom if growing and math.isfinite(loom) and loom > 0 else math.inf
        ratio = (w + k * s) * tau_l
        near_miss = known and ratio < cfg.miss_ratio_max

        loom_ok = (cfg.looming == "off" or (not shrinking and (growing or cfg.looming == "veto")))
        if known and w + k * s < warn and loom_ok:
            cand, why = "warning", "constant bearing" + (" and looming" if growing else "")
        elif near_miss and loom_ok:
            cand, why = "warning", f"looming, predicted miss {ratio:.2f} of range"
        elif known and w + k * s < warn:
            cand, why = "advisory", "constant bearing but " + ("receding" if shrinking else "no looming")
        elif w - k * s < adv:
            cand, why = "advisory", "near-constant bearing" if known else "rate not yet known"
        else:
            cand, why = "none", "bearing moving (crossing)"

        if tr.status == "coasting":  # no new evidence: hold the level, keep the streaks as they are
            cand, why = st.level, "coasting: level held"
        else:
            self._hysteresis(st, cand, t, steady=known and (w + k * s < warn or near_miss))

        loom_s = f"{loom:+.2f}/s" if math.isfinite(loom) else "n/a"
        ttc_s = f"{ttc:.1f} s" if math.isfinite(ttc) else "n/a"
        reason = (f"{why}: LOS rate {1e3 * w:.2f} +/- {1e3 * s:.2f} mrad/s "
                  f"(warn < {cfg.warn_rate_mradps:g}, advisory < {cfg.advisory_rate_mradps:g}); "
                  f"p(rate<warn)={conf:.2f}; looming {loom_s}; miss ratio "
                  f"{f'{ratio:.2f}' if math.isfinite(ratio) else 'n/a'}; ttc {ttc_s}; candidate {cand}")
        return Alert(track_id=tr.track_id, level=st.level, reason=reason, los_rate=w,
                     los_rate_std=s, looming=loom, ttc_s=ttc, confidence=conf)

    def _hysteresis(self, st: _State, cand: str, t: float, *, steady: bool) -> None:
        """Move the level after a streak of higher (lower) candidates, to the streak's
        lowest (highest) candidate, so one odd frame never decides. A warning also
        needs ``warn_persist_s`` of an uninterrupted steady line of sight (``steady``:
        the angles alone make it a warning candidate, looming or not)."""
        cfg = self.config
        rc, rl = _RANK[cand], _RANK[st.level]
        if steady:
            if st.warn_since is None:
                st.warn_since = t
        else:
            st.warn_since = None
        if rc > rl:
            st.down = 0
            st.up += 1
            st.bound = rc if st.up == 1 else min(st.bound, rc)
            if st.up >= cfg.up_frames:
                new = st.bound
                if new == _RANK["warning"] and (st.warn_since is None or t - st.warn_since < cfg.warn_persist_s - 1e-9):
                    new = _RANK["advisory"]  # not yet persistent enough: advisory meanwhile
                if new > rl:
                    st.level = LEVELS[new]
                if st.level == LEVELS[st.bound]:
                    st.up = 0
        elif rc < rl:
            st.up = 0
            st.down += 1
            st.bound = rc if st.down == 1 else max(st.bound, rc)
            if st.down >= cfg.down_frames:
                st.level, st.down = LEVELS[st.bound], 0
        else:
            st.up = st.down = 0
