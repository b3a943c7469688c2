"""Frame-level and encounter-level detection metrics.

Frame level (:func:`frame_metrics`): detection probability over visible target-frames,
false alarms per frame and per hour of flight at the flight's frame rate, with the match
rule of :mod:`saa.eval.match`.

Encounter level: the declaration of each target (:func:`declarations`: when, at what
range, and how long before the closest approach, against the 12.5 s a pilot needs), and
the Airborne Object Tracking (AOT) challenge's encounter detection rate and false alarms
per hour (:func:`aot_encounters`, :func:`hfar`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..io.flight import Truth
from ..core.validate import check_range
from .match import DEFAULT_GATE_PX, match_flight, visible_mask
from .stats import poisson_rate, wilson

#: Seconds a pilot needs to avoid a collision after detecting the threat (the chapter,
#: after its reference [62]).
PILOT_RESPONSE_S = 12.5


# ----------------------------------------------------------------------------- frame level
@dataclass(frozen=True)
class FrameMetrics:
    """Frame-level counts and rates of one flight (or several, pooled by :meth:`pool`).

    Attributes
    ----------
    n_frames, hours : int, float
        Frames and hours of flight evaluated.
    n_truth : int
        Visible target-frames (the detection opportunities).
    n_hits : int
        Visible target-frames matched by a detection.
    n_detections, n_false_alarms, n_duplicates : int
        Detections, those matching no visible target, and those inside the gate of a
        target already matched (see :mod:`saa.eval.match`).
    n_fa_frames : int
        Frames with at least one false alarm.
    """

    n_frames: int
    hours: float
    n_truth: int
    n_hits: int
    n_detections: int
    n_false_alarms: int
    n_duplicates: int
    n_fa_frames: int

    @property
    def pd(self) -> float:
        """Detection probability :math:`P_d = n_{hits} / n_{truth}` (NaN without truth)."""
        return self.n_hits / self.n_truth if self.n_truth else math.nan

    @property
    def pd_ci(self) -> tuple[float, float]:
        return wilson(self.n_hits, self.n_truth)

    @property
    def fa_per_frame(self) -> float:
        return self.n_false_alarms / self.n_frames if self.n_frames else math.nan

    @property
    def fa_per_hour(self) -> float:
        return poisson_rate(self.n_false_alarms, self.hours)[0]

    @property
    def fa_per_hour_ci(self) -> tuple[float, float]:
        return poisson_rate(self.n_false_alarms, self.hours)[1:]

    @property
    def fa_frame_rate(self) -> float:
        """Share of frames with at least one false alarm (the chapter's false-alarm event)."""
        return self.n_fa_frames / self.n_frames if self.n_frames else math.nan

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = asdict(self)
        d.update(pd=self.pd, pd_ci=list(self.pd_ci), fa_per_frame=self.fa_per_frame,
                 fa_per_hour=self.fa_per_hour, fa_per_hour_ci=list(self.fa_per_hour_ci),
                 fa_frame_rate=self.fa_frame_rate)
        return d

    @classmethod
    def pool(cls, items: list["FrameMetrics"]) -> "FrameMetrics":
        """Sum counts over flights (rates then refer to the pooled exposure)."""
        return cls(*(sum(getattr(m, f) for m in items) for f in
                     ("n_frames", "hours", "n_truth", "n_hits", "n_detections", "n_false_alarms",
                      "n_duplicates", "n_fa_frames")))


def frame_metrics(
    frame: NDArray[np.int64],
    xy: NDArray[np.float64],
    truth: Truth,
    *,
    n_frames: int,
    fps: float,
    gate_px: float = DEFAULT_GATE_PX,
    max_range_m: float = math.inf,
) -> FrameMetrics:
    """Frame-level detection probability and false alarms of one flight.

    Parameters
    ----------
    frame : (N,) int64
        Frame index of each detection.
    xy : (N, 2) float64
        Detection positions (raw-frame pixels).
    truth : Truth
        The flight's truth; only visible rows count (see :func:`saa.eval.match.visible_mask`).
    n_frames : int
        Frames in the flight (> 0): target-free frames count as exposure too.
    fps : float
        Frame rate (> 0); hours of flight = ``n_frames / fps / 3600``.
    gate_px : float
        Match gate in pixels.
    max_range_m : float
        Only visible targets at ``range_m <= max_range_m`` count as opportunities (the
        matching still uses all visible targets, so a far target never makes a false alarm).

    Returns
    -------
    FrameMetrics

    Notes
    -----
    :math:`P_d = \\#\\{\\text{visible target-frames matched}\\} / \\#\\{\\text{visible target-frames}\\}`;
    false alarms per hour :math:`= n_{FA} / (n_{frames} / f_{ps} / 3600)`.

    Examples
    --------
    >>> t = Truth(np.array([0, 1]), np.array([0., .1]), np.array([1, 1]), np.array([5., 6.]),
    ...           np.array([5., 5.]), np.array([900., 890.]))
    >>> m = frame_metrics(np.array([0, 1]), np.array([[5., 5.], [40., 5.]]), t, n_frames=2, fps=10)
    >>> m.pd, m.n_false_alarms
    (0.5, 1)
    """
    check_range("n_frames", n_frames, 1, None, integer=True)
    check_range("fps", fps, 0, None, lo_open=True)
    m = match_flight(frame, xy, truth, gate_px=gate_px)
    opp = m.truth_visible & (np.nan_to_num(truth.range_m, nan=0.0) <= max_range_m)
    fr = np.asarray(frame, dtype=np.int64).reshape(-1)
    return FrameMetrics(
        n_frames=int(n_frames),
        hours=n_frames / fps / 3600.0,
        n_truth=int(opp.sum()),
        n_hits=int(np.sum(opp & (m.truth_point >= 0))),
        n_detections=len(fr),
        n_false_alarms=int(m.point_false_alarm.sum()),
        n_duplicates=m.n_duplicates,
        n_fa_frames=len(np.unique(fr[m.point_false_alarm])),
    )


# ----------------------------------------------------------------------------- declaration
@dataclass(frozen=True)
class DeclarationConfig:
    """When a target counts as *declared* (held).

    Attributes
    ----------
    hold_fraction : float
        The target is declared at the first visible frame k in which it is detected and
        from which it is detected in at least this share of its visible frames up to the
        end of its visibility (1.0: every later frame). Default 0.9 ("nearly every").
    pilot_response_s : float
        Warning time needed (12.5 s per the chapter).
    """

    hold_fraction: float = 0.9
    pilot_response_s: float = PILOT_RESPONSE_S

    def __post_init__(self) -> None:
        check_range("hold_fraction", self.hold_fraction, 0, 1, lo_open=True)
        check_range("pilot_response_s", self.pilot_response_s, 0, None)


def declaration_index(hit: NDArray[np.bool_], *, hold_fraction: float = 0.9) -> int:
    """First index k with ``hit[k]`` and ``mean(hit[k:]) >= hold_fraction``; -1 if none.

    Notes
    -----
    With suffix sums :math:`S_k = \\sum_{j \\ge k} h_j` and :math:`L_k = n - k`, the rule is
    :math:`h_k \\wedge S_k \\ge \\phi L_k` (a small tolerance absorbs rounding).

    Examples
    --------
    >>> declaration_index(np.array([1, 0, 0, 1, 1, 1, 1], bool), hold_fraction=1.0)
    3
    >>> declaration_index(np.array([0, 0, 0], bool))
    -1
    """
    h = np.asarray(hit, dtype=bool).reshape(-1)
    if h.size == 0:
        return -1
    suffix = np.cumsum(h[::-1])[::-1]
    length = np.arange(h.size, 0, -1)
    ok = h & (suffix >= hold_fraction * length - 1e-9)
    idx = np.flatnonzero(ok)
    return int(idx[0]) if idx.size else -1


def declarations(
    hit_row: NDArray[np.bool_], truth: Truth, *, cfg: DeclarationConfig = DeclarationConfig()
) -> list[dict[str, Any]]:
    """Declaration time, range and time to closest approach, per target.

    Parameters
    ----------
    hit_row : (R,) bool
        Per truth row: the target was detected in that frame (e.g. ``truth_point >= 0``
        from :func:`saa.eval.match.match_flight`).
    truth : Truth
        The flight's truth.
    cfg : DeclarationConfig
        The hold rule and the pilot's response time.

    Returns
    -------
    list of dict
        One per target id: ``target_id, declared, frame, time_s, range_m, tcpa_s,
        warning_ok, first_visible_range_m, min_range_m, n_visible``.

    Notes
    -----
    Time to closest approach at declaration: truth's ``tcpa_s`` column at the declared
    row when present; otherwise :math:`t_{CPA} - t_{decl}` with :math:`t_{CPA}` the time of
    the smallest ``range_m`` in truth (a lower bound if the flight ends before the CPA).
    ``warning_ok`` is ``tcpa_s >= pilot_response_s``.
    """
    hit_row = np.asarray(hit_row, dtype=bool).reshape(-1)
    vis = visible_mask(truth)
    out: list[dict[str, Any]] = []
    for tid in np.unique(truth.target_id):
        rows = np.flatnonzero(truth.target_id == tid)
        rows = rows[np.argsort(truth.frame[rows], kind="stable")]
        vrows = rows[vis[rows]]
        rng_all = truth.range_m[rows]
        finite = np.isfinite(rng_all)
        i_cpa = rows[np.nanargmin(rng_all)] if finite.any() else -1
        rec: dict[str, Any] = dict(
            target_id=int(tid), declared=False, frame=-1, time_s=math.nan, range_m=math.nan,
            tcpa_s=math.nan, warning_ok=False, n_visible=int(vrows.size),
            first_visible_range_m=float(truth.range_m[vrows[0]]) if vrows.size else math.nan,
            min_range_m=float(truth.range_m[i_cpa]) if i_cpa >= 0 else math.nan,
        )
        k = declaration_index(hit_row[vrows], hold_fraction=cfg.hold_fraction)
        if k >= 0:
            r = vrows[k]
            if "tcpa_s" in truth.extra and np.isfinite(truth.extra["tcpa_s"][r]):
                tcpa = float(truth.extra["tcpa_s"][r])
            elif i_cpa >= 0:
                tcpa = float(truth.time_s[i_cpa] - truth.time_s[r])
            else:
                tcpa = math.nan
            rec.update(declared=True, frame=int(truth.frame[r]), time_s=float(truth.time_s[r]),
                       range_m=float(truth.range_m[r]), tcpa_s=tcpa,
                       warning_ok=bool(np.isfinite(tcpa) and tcpa >= cfg.pilot_response_s))
        out.append(rec)
    return out


# ----------------------------------------------------------------------------- AOT metrics
@dataclass(frozen=True)
class AOTConfig:
    """Parameters of the AOT challenge's encounter metrics (defaults: the published ones).

    Attributes
    ----------
    max_range_m : float
        Encounters contain only frames where the planned intruder is within this range (700 m).
    max_gap_frames : int
        A gap of more frames than this (3) between truth frames starts a new encounter.
    min_length_s : float
        Valid encounters have at least this many seconds of truth frames (3 s: 30 frames
        at 10 Hz).
    min_range_upper_m : float
        Valid encounters come at least this close (1.1 x 300 m = 330 m).
    detect_range_m : float
        An encounter is detected if declared at a range of at least this (300 m) ...
    window_s, min_fl_dr : float
        ... where "declared" is the first frame at which the moving frame-level detection
        rate over the last ``window_s`` seconds (3 s) reaches ``min_fl_dr`` (0.5); an
        encounter declared within its first ``window_s`` also counts as detected.
    """

    max_range_m: float = 700.0
    max_gap_frames: int = 3
    min_length_s: float = 3.0
    min_range_upper_m: float = 330.0
    detect_range_m: float = 300.0
    window_s: float = 3.0
    min_fl_dr: float = 0.5

    def __post_init__(self) -> None:
        check_range("aot.max_range_m", self.max_range_m, 0, None, lo_open=True)
        check_range("aot.max_gap_frames", self.max_gap_frames, 0, None, integer=True)
        check_range("aot.min_length_s", self.min_length_s, 0, None)
        check_range("aot.min_range_upper_m", self.min_range_upper_m, 0, None)
        check_range("aot.detect_range_m", self.detect_range_m, 0, None)
        check_range("aot.window_s", self.window_s, 0, None, lo_open=True)
        check_range("aot.min_fl_dr", self.min_fl_dr, 0, 1, lo_open=True)

    def scaled(self, factor: float) -> "AOTConfig":
        """The same rules with every range multiplied by ``factor`` (for simulated skies
        where the interesting ranges are longer than the AOT's 700 m)."""
        check_range("aot scale factor", factor, 0, None, lo_open=True)
        return AOTConfig(self.max_range_m * factor, self.max_gap_frames, self.min_length_s,
                         self.min_range_upper_m * factor, self.detect_range_m * factor,
                         self.window_s, self.min_fl_dr)


@dataclass(frozen=True)
class AOTResult:
    """Encounters of one flight (or pooled): per-encounter records and the counts."""

    encounters: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n_valid(self) -> int:
        return sum(1 for e in self.encounters if e["valid"])

    @property
    def n_detected(self) -> int:
        return sum(1 for e in self.encounters if e["valid"] and e["detected"])

    @property
    def edr(self) -> float:
        return self.n_detected / self.n_valid if self.n_valid else math.nan

    @property
    def edr_ci(self) -> tuple[float, float]:
        return wilson(self.n_detected, self.n_valid)


def aot_encounters(
    hit_row: NDArray[np.bool_], truth: Truth, *, fps: float, cfg: AOTConfig = AOTConfig()
) -> AOTResult:
    """Encounters and the encounter detection rate (EDR) of the AOT challenge.

    Parameters
    ----------
    hit_row : (R,) bool
        Per truth row: a reported object (a track, in the challenge) matched the target.
    truth : Truth
        The flight's truth.
    fps : float
        Frame rate: converts ``min_length_s`` and ``window_s`` to frames (the challenge's
        30 frames are 3 s at 10 Hz).
    cfg : AOTConfig
        The rules (defaults: the published values).

    Returns
    -------
    AOTResult
        ``edr = n_detected / n_valid``; each encounter record has ``target_id, first_frame,
        last_frame, n_frames, min_range_m, max_range_m, valid, detected, det_range_m,
        det_latency_frames``.

    Notes
    -----
    From the challenge's published definitions (Airborne Object Tracking Challenge,
    Amazon Prime Air and AIcrowd, 2021; metric code in its starter kit,
    ``core/metrics/airborne_metrics/calculate_encounters.py`` and
    ``calculate_airborne_metrics.py``; summarised in ``shared/LITERATURE.md``):

    1. Only *planned* aircraft count, i.e. truth rows whose range is known. Our truth
       has no "planned" flag; every simulated intruder has ``range_m``, so every target
       with a finite ``range_m`` is taken as planned (the challenge's own test,
       ``range_distance_m == range_distance_m``). Rows must also be visible (in the
       image: the challenge labels only objects in view).
    2. An encounter is a run of such frames with ``range_m <= max_range_m`` (700 m),
       broken where consecutive truth frames are more than ``max_gap_frames`` (3) apart.
    3. It is valid when it has at least ``min_length_s * fps`` frames (30 at 10 Hz) and
       its minimum range is at most ``min_range_upper_m`` (1.1 x 300 m).
    4. The moving frame-level detection rate over the last ``W = round(window_s * fps)``
       encounter frames is computed at each frame with a full window; the encounter is
       declared at the first frame where it reaches ``min_fl_dr`` (0.5); the detection
       range is the range there and the latency its offset from the encounter's first
       frame.
    5. The encounter is detected if ``det_range_m >= detect_range_m`` (300 m) or
       ``det_latency_frames < W``.

    EDR = detected valid encounters / valid encounters.
    """
    check_range("fps", fps, 0, None, lo_open=True)
    hit_row = np.asarray(hit_row, dtype=bool).reshape(-1)
    vis = visible_mask(truth)
    rng = truth.range_m
    planned = vis & np.isfinite(rng) & (np.nan_to_num(rng, nan=np.inf) <= cfg.max_range_m)
    W = max(1, int(round(cfg.window_s * fps)))
    min_len = int(math.ceil(cfg.min_length_s * fps - 1e-9))
    out: list[dict[str, Any]] = []
    for tid in np.unique(truth.target_id[planned]):
        rows = np.flatnonzero(planned & (truth.target_id == tid))
        rows = rows[np.argsort(truth.frame[rows], kind="stable")]
        fr = truth.frame[rows]
        breaks = np.flatnonzero((np.diff(fr) > cfg.max_gap_frames) | (np.diff(fr) < 0)) + 1
        for seg in np.split(np.arange(rows.size), breaks):
            r = rows[seg]
            h = hit_row[r].astype(float)
            rec: dict[str, Any] = dict(
                target_id=int(tid), first_frame=int(truth.frame[r[0]]), last_frame=int(truth.frame[r[-1]]),
                n_frames=int(r.size), min_range_m=float(rng[r].min()), max_range_m=float(rng[r].max()),
                det_range_m=math.nan, det_latency_frames=-1, detected=False,
            )
            rec["valid"] = bool(r.size >= min_len and rec["min_range_m"] <= cfg.min_range_upper_m)
            if r.size >= W:
                c = np.concatenate([[0.0], np.cumsum(h)])
                rate = (c[W:] - c[:-W]) / W  # rate[j] is the window ending at row j + W - 1
                idx = np.flatnonzero(rate >= cfg.min_fl_dr - 1e-12)
                if idx.size:
                    j = idx[0] + W - 1
                    rec["det_range_m"] = float(rng[r[j]])
                    rec["det_latency_frames"] = int(truth.frame[r[j]] - truth.frame[r[0]])
                    rec["detected"] = bool(rec["det_range_m"] >= cfg.detect_range_m
                                           or rec["det_latency_frames"] < W)
            out.append(rec)
    return AOTResult(out)


def hfar(
    frame: NDArray[np.int64],
    xy: NDArray[np.float64],
    track_id: NDArray[np.int64],
    truth: Truth,
    *,
    hours: float,
    gate_px: float = DEFAULT_GATE_PX,
) -> tuple[int, float]:
    """The AOT challenge's false alarms per hour (HFAR): false tracks per flight hour.

    Parameters
    ----------
    frame, xy, track_id : arrays of the reported track rows (one row per track per frame).
    truth : Truth
        The flight's truth.
    hours : float
        Hours of flight (> 0).
    gate_px : float
        A track row farther than this from every visible truth target is a false positive.

    Returns
    -------
    (n_false_tracks, per_hour) : tuple
        Unique track ids with at least one false-positive row, and that count per hour.

    Notes
    -----
    Challenge definition ("strict FA"): the number of unique reported track ids that
    correspond to at least one false positive, divided by the total hours of flight
    (Airborne Object Tracking Challenge 2021, ``calculate_airborne_metrics.py``,
    ``compute_false_alarms_per_hour``). The challenge calls a report a false positive
    when its extended IoU with every object is below 0.02; we use our distance gate
    instead (rule 4 of :mod:`saa.eval.match`), as our reports are points, not boxes.
    """
    check_range("hours", hours, 0, None, lo_open=True)
    m = match_flight(frame, xy, truth, gate_px=gate_px)
    tid = np.asarray(track_id, dtype=np.int64).reshape(-1)
    n = len(np.unique(tid[m.point_false_alarm]))
    return n, n / hours
