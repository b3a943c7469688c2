"""The track file manager: one extended Kalman filter per target (chapter sec. 10.5.2).

Per frame (:meth:`Tracker.step`, one method per step):

1. Measurements: pixel detections (raw frame) are ``z = h(x) + v`` of each target's
   line-of-sight state ``x = [a, a_dot, e, e_dot]`` (:mod:`saa.track.los`),
   ``v ~ N(0, sigma_px^2 I)``.
2. Predict and associate: constant-velocity prediction, Mahalanobis gate ``d < g``,
   ``g = sqrt(-2 ln(1 - p_gate))`` (2 dof), global nearest neighbour: confirmed and coasting
   tracks first, tentative ones on the detections left (so clutter-born tentatives cannot
   steal an established target's detection).
3. Update: the extended Kalman update (:mod:`saa.track.kalman`); a persistently large
   normalised innovation (``manoeuvre_nis``) raises that track's process noise, so the
   line-of-sight acceleration near CPA (``2 d v^2 / r^3``: 16 mrad/s^2 for a 50 m miss at
   250 m and 50 m/s) does not lose the track. M-of-N: a tentative track is confirmed once
   it has ``confirm_m`` hits among its first ``confirm_n`` frames (birth frame included);
   confirmed tracks are numbered 1, 2, 3, ... for life, tentative ones carry provisional
   negative ids and are reported only when ``report_tentative``.
4. Prune: a tentative track that can no longer reach M of N; a track whose angle sigma
   exceeds ``max_angle_sigma_mrad``; a coasting track (confirmed, no detection) after
   ``max_coast_s`` or when it leaves the image.
5. Births: a detection no track claims (and not within ``spawn_exclusion_px`` of a track
   that has one) starts a tentative track, position from the inverse measurement,
   velocity 0 with one-sigma ``init_rate_sigma_mradps``.

Stone Soup (``backend='stonesoup'``) supplies the predictor, the extended updater, the
hypothesiser, the Mahalanobis measure and the GNN assignment; written here because Stone
Soup lacks them: the camera measurement model, the M-of-N track file manager, and the
batched numpy path (``backend='lean'``, the default), the same arithmetic 10-30 times
faster (``saa bench --only tracking``; Stone Soup re-predicts each track once per detection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Attitude
from ..core.types import Detections, Track
from ..core.validate import check_choice, check_range
from . import kalman
from .associate import gate_distance
from .backend import StepOutput, make_backend, measure_fn
from .los import (
    angles_to_cam,
    boresight_azimuth,
    cam_to_los,
    cam_to_pixels,
    ned_from_cam,
    pixels_to_angles,
    wrap_near,
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Parameters
    ----------
    sigma_px : float
        One-sigma detection position noise (pixels), IMU attitude noise included
        (the simulator's 0.02 deg is 0.4 px on the wide lens).
    accel_noise_mradps2 : float
        Square root of the white-noise angular-acceleration spectral density
        ``q`` (mrad/s^2 per sqrt(Hz)): ``q = (1e-3 * accel_noise_mradps2)^2`` rad^2/s^3.
    init_rate_sigma_mradps : float
        Prior one-sigma line-of-sight rate of a new track (mrad/s).
    gate_prob : float
        Probability mass inside the Mahalanobis gate.
    confirm_m, confirm_n : int
        M-of-N confirmation over the first N frames of a track.
    max_coast_s : float
        Delete a confirmed track after this long without a detection.
    max_angle_sigma_mrad : float
        Delete a track whose angle one-sigma exceeds this.
    spawn_exclusion_px : float
        No new track from a detection this close to a track updated this frame.
    max_tracks : int
        Upper bound on live tracks (new ones are not started beyond it).
    manoeuvre_nis : float
        A track whose normalised innovation squared, averaged with weight 0.3 on
        the newest frame (mean 2, sd 0.84 for a consistent filter), exceeds this
        (4.5: 3 sd), or whose single NIS exceeds 9.21 (the 99% point of
        chi-square with 2 dof), has its process noise multiplied by 4 (up to
        ``max_q_scale``). The average reacts to a persistent bias (a manoeuvre),
        not to one noisy frame.
    max_q_scale : float
        Largest process-noise multiplier.
    q_decay : float
        Factor by which the multiplier falls back towards 1 per ordinary update.
    miss_boost : float
        Factor applied per frame from the second consecutive miss of a confirmed
        track (1: off; misses at a detection probability below 1 are normal, and
        doubling on them made the rates noisy).
    report_tentative : bool
        Also report tentative tracks (with negative provisional ids).
    frame : str
        ``'auto'`` (level frame when attitude is given on the first frame),
        ``'level'`` or ``'camera'``.
    backend : str
        ``'lean'`` (numpy) or ``'stonesoup'``.
    """

    sigma_px: float = 0.8
    accel_noise_mradps2: float = 1.0
    init_rate_sigma_mradps: float = 50.0
    gate_prob: float = 0.999
    confirm_m: int = 4
    confirm_n: int = 6
    max_coast_s: float = 1.5
    max_angle_sigma_mrad: float = 20.0
    spawn_exclusion_px: float = 6.0
    max_tracks: int = 32
    manoeuvre_nis: float = 4.5
    max_q_scale: float = 400.0
    q_decay: float = 0.85
    miss_boost: float = 1.0
    report_tentative: bool = False
    frame: str = "auto"
    backend: str = "lean"

    def __post_init__(self) -> None:
        check_range("track.sigma_px", self.sigma_px, 0, 100, lo_open=True)
        check_range("track.accel_noise_mradps2", self.accel_noise_mradps2, 0, 1e4, lo_open=True)
        check_range("track.init_rate_sigma_mradps", self.init_rate_sigma_mradps, 0, 1e5, lo_open=True)
        check_range("track.gate_prob", self.gate_prob, 0, 1, lo_open=True, hi_open=True)
        check_range("track.confirm_n", self.confirm_n, 1, 100, integer=True)
        check_range("track.confirm_m", self.confirm_m, 1, self.confirm_n, integer=True)
        check_range("track.max_coast_s", self.max_coast_s, 0, 60)
        check_range("track.max_angle_sigma_mrad", self.max_angle_sigma_mrad, 0, 1e4, lo_open=True)
        check_range("track.spawn_exclusion_px", self.spawn_exclusion_px, 0, 1e4)
        check_range("track.max_tracks", self.max_tracks, 1, 10000, integer=True)
        check_range("track.manoeuvre_nis", self.manoeuvre_nis, 0, None, lo_open=True)
        check_range("track.max_q_scale", self.max_q_scale, 1, 1e6)
        check_range("track.q_decay", self.q_decay, 0, 1)
        check_range("track.miss_boost", self.miss_boost, 1, 100)
        check_choice("track.report_tentative", self.report_tentative, (True, False))
        check_choice("track.frame", self.frame, ("auto", "level", "camera"))
        check_choice("track.backend", self.backend, ("lean", "stonesoup"))


@dataclass
class _Record:
    """Internal state of one track (mutable; never leaves the stage)."""

    pid: int
    x: F64
    P: F64
    track_id: int = 0  # 0 until confirmed
    hits: int = 1
    misses: int = 0
    age: int = 1
    last_hit_s: float = 0.0
    score: float = float("nan")
    amplitude: float = float("nan")
    size_px: float = float("nan")
    q_scale: float = 1.0
    nis_avg: float = 2.0
    history: list[bool] = field(default_factory=lambda: [True])

    @property
    def confirmed(self) -> bool:
        return self.track_id > 0


class Tracker:
    """Multi-target line-of-sight tracker: ``step(time_s, detections, attitude) -> list[Track]``.

    Parameters
    ----------
    config : TrackerConfig
    camera : saa.core.camera.Camera
        The camera that took the frames (raw-frame pixels).

    Examples
    --------
    >>> cam = Camera.from_hfov(51.0, 1024, 768)
    >>> trk = Tracker(TrackerConfig(confirm_m=2, confirm_n=2), cam)
    >>> for k in range(3):
    ...     out = trk.step(k / 15, Detections([[600.0, 300.0]], [5.0]), None)
    >>> [(t.track_id, t.status) for t in out]
    [(1, 'confirmed')]
    """

    def __init__(self, config: TrackerConfig, camera: Camera) -> None:
        self.config = config
        self.camera = camera
        self._q = (1e-3 * config.accel_noise_mradps2) ** 2
        self._gate = gate_distance(config.gate_prob)
        self._backend = make_backend(config.backend, self._q, config.sigma_px)
        self.reset()

    def reset(self) -> None:
        """Forget every track and restart ids from 1."""
        self._records: list[_Record] = []
        self._next_id = 1
        self._next_pid = 1
        self._last_t: float | None = None
        self._mode: str | None = None
        self._last_rot: F64 | None = None

    # ------------------------------------------------------------------ helpers
    def _rotation(self, attitude: Attitude | None) -> F64 | None:
        if self._mode is None:
            if self.config.frame == "auto":
                self._mode = "level" if attitude is not None else "camera"
            else:
                self._mode = self.config.frame
        if self._mode == "camera":
            return None
        rot = ned_from_cam(attitude)
        if rot is None:  # attitude missing on this frame: hold the last one
            rot = self._last_rot if self._last_rot is not None else ned_from_cam(Attitude(0.0, 0.0, 0.0))
        self._last_rot = rot
        return rot

    @property
    def frame(self) -> str | None:
        """The tracking frame in use ('level' or 'camera'; None before the first step)."""
        return self._mode

    def _new_records(self, xy: F64, score: F64, t: float, rot: F64 | None) -> list[_Record]:
        """Tentative tracks for detections ``xy (k, 2)`` (batched inverse measurement)."""
        cfg = self.config
        k = len(xy)
        if k == 0:
            return []
        ang = pixels_to_angles(self.camera, xy, rot)
        if rot is not None:
            ang[:, 0] = wrap_near(ang[:, 0], boresight_azimuth(rot))
        x = np.zeros((k, 4))
        x[:, 0], x[:, 2] = ang[:, 0], ang[:, 1]
        J = kalman.jacobian(measure_fn(self.camera, rot), x)[:, :, [0, 2]]  # d pixel / d(a, e)
        Jinv = np.linalg.inv(J)
        Ppos = cfg.sigma_px ** 2 * Jinv @ np.transpose(Jinv, (0, 2, 1))
        P = np.zeros((k, 4, 4))
        P[:, 0, 0], P[:, 0, 2], P[:, 2, 0], P[:, 2, 2] = Ppos[:, 0, 0], Ppos[:, 0, 1], Ppos[:, 1, 0], Ppos[:, 1, 1]
        P[:, 1, 1] = P[:, 3, 3] = (1e-3 * cfg.init_rate_sigma_mradps) ** 2
        out = []
        for i in range(k):
            out.append(_Record(pid=self._next_pid, x=x[i], P=P[i], last_hit_s=t, score=float(score[i])))
            self._next_pid += 1
        return out

    # ------------------------------------------------------------------ step
    def step(self, time_s: float, detections: Detections, attitude: Attitude | None = None) -> list[Track]:
        """Advance to ``time_s`` with this frame's detections (raw-frame pixels).

        Parameters
        ----------
        time_s : float
            Frame time (s); must not decrease.
        detections : saa.core.types.Detections
            This frame's detections in raw-frame pixel coordinates (may be empty).
        attitude : saa.core.frame.Attitude or None
            Platform attitude at this frame (radians), from ``state.csv``.

        Returns
        -------
        list of saa.core.types.Track
            Live confirmed and coasting tracks (plus tentative ones when
            ``report_tentative``), sorted by id.

            Fields:

            - ``xy``, ``bearing``, ``elevation``: the estimated line of sight at this frame,
              in raw pixels and as the camera angles of eq. 10.4; ``angle_std`` their
              one-sigma uncertainty (``G P G^T`` with ``G`` the Jacobian of eq. 10.4 with
              respect to the state).
            - ``bearing_rate``, ``elevation_rate``: ``a_dot`` and ``e_dot``. With attitude
              these are the rates of azimuth (from north, towards east) and elevation (up)
              of the line of sight in the local level NED frame: the platform's own
              rotation is removed, and a target on a collision course (constant velocity)
              has both near zero. The line-of-sight angular speed is
              ``sqrt((cos e * a_dot)^2 + e_dot^2)``. Without attitude they are the rates of
              the eq. 10.4 camera angles (own rotation included). ``rate_std`` are
              ``sqrt(P[1, 1])`` and ``sqrt(P[3, 3])``. The camera is taken to look along
              the nose (``saa.core.geometry.R_BODY_FROM_CAM``); a fixed mounting offset (e.g.
              a pitched-up camera) only turns the level frame by a constant rotation: the
              rates stay free of own rotation and a collision course still has zero rate,
              only the reported azimuth/elevation values are offset. A constant IMU bias
              does the same; IMU noise adds to the angle noise of each frame.

        Raises
        ------
        ValueError
            If ``time_s`` is not finite or goes backwards.
        """
        t, dt = self._advance(time_s)
        rot = self._rotation(attitude)
        xy, score, amp, size = _measurements(detections)
        recs = self._records
        out = self._associate(recs, dt, xy, rot)
        pix = measure_fn(self.camera, rot)(out.x) if recs else np.zeros((0, 2))
        self._update(recs, out, score, amp, size, t, rot)
        keep = self._prune(recs, out, pix, t)
        keep.extend(self._births(recs, out, pix, xy, score, len(keep), t, rot))
        self._records = keep
        return self._report(rot)

    def _advance(self, time_s: float) -> tuple[float, float]:
        """``(t, dt)``: this frame's time and the step from the last one (0 on the first)."""
        t = float(time_s)
        if not math.isfinite(t):
            raise ValueError(f"Tracker.step: time_s must be finite, got {time_s!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"Tracker.step: time went backwards ({t} < {self._last_t})")
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        return t, dt

    def _associate(self, recs: list[_Record], dt: float, xy: F64, rot: F64 | None) -> StepOutput:
        """Predict every track by ``dt``, gate and assign the detections ``xy`` (confirmed and
        coasting tracks first, then tentative ones) and update the assigned tracks: one call of
        the backend (module docstring, steps 2-3)."""
        if recs:
            x = np.stack([r.x for r in recs])
            P = np.stack([r.P for r in recs])
        else:
            x = np.zeros((0, 4))
            P = np.zeros((0, 4, 4))
        est = np.array([i for i, r in enumerate(recs) if r.confirmed], np.int64)
        ten = np.array([i for i, r in enumerate(recs) if not r.confirmed], np.int64)
        qs = np.array([r.q_scale for r in recs])
        return self._backend.step(x, P, dt, xy, self.camera, rot, (est, ten), self._gate, qs)

    def _update(self, recs: list[_Record], out: StepOutput, score: F64, amp: F64, size: F64,
                t: float, rot: F64 | None) -> None:
        """Each track's new state from ``out``, its hit / miss record, its process-noise
        multiplier (manoeuvre adaptation) and M-of-N confirmation, which numbers the tracks
        confirmed on this frame in the order of the track list."""
        cfg = self.config
        az0 = boresight_azimuth(rot)
        for i, r in enumerate(recs):
            r.x = out.x[i].copy()
            if rot is not None:
                r.x[0] = float(wrap_near(r.x[0], az0))
            r.P = 0.5 * (out.P[i] + out.P[i].T)
            r.age += 1
            j = int(out.assign[i])
            hit = j >= 0
            r.history.append(hit)
            if hit:
                r.hits += 1
                r.misses = 0
                r.last_hit_s = t
                r.score = float(score[j])
                r.amplitude, r.size_px = float(amp[j]), float(size[j])
                nis = float(out.distance[i]) ** 2
                r.nis_avg = 0.7 * r.nis_avg + 0.3 * nis
                if r.nis_avg > cfg.manoeuvre_nis or nis > 9.21:
                    r.q_scale = min(cfg.max_q_scale, 4.0 * r.q_scale)
                else:
                    r.q_scale = max(1.0, cfg.q_decay * r.q_scale)
            else:
                r.misses += 1
                r.score = r.amplitude = r.size_px = float("nan")
                if r.confirmed and r.misses >= 2:
                    r.q_scale = min(cfg.max_q_scale, cfg.miss_boost * r.q_scale)
            if not r.confirmed and sum(r.history[: cfg.confirm_n]) >= cfg.confirm_m:
                r.track_id = self._next_id
                self._next_id += 1

    def _prune(self, recs: list[_Record], out: StepOutput, pix: F64, t: float) -> list[_Record]:
        """The tracks that live on (module docstring, step 4): a tentative track that can still
        reach M of N, an angle sigma within ``max_angle_sigma_mrad``, and, without a detection
        on this frame, a coast within ``max_coast_s`` and a predicted position ``pix`` in the
        image."""
        cfg = self.config
        keep: list[_Record] = []
        for i, r in enumerate(recs):
            if not r.confirmed:
                window = r.history[: cfg.confirm_n]
                if sum(window) + (cfg.confirm_n - len(window)) < cfg.confirm_m:
                    continue
            sig = math.sqrt(max(r.P[0, 0], r.P[2, 2]))
            if sig > 1e-3 * cfg.max_angle_sigma_mrad:
                continue
            if out.assign[i] < 0:
                if r.confirmed and t - r.last_hit_s > cfg.max_coast_s:
                    continue
                if not np.all(np.isfinite(pix[i])) or not bool(self.camera.contains(pix[i, 0], pix[i, 1])):
                    continue
            keep.append(r)
        return keep

    def _births(self, recs: list[_Record], out: StepOutput, pix: F64, xy: F64, score: F64,
                n_live: int, t: float, rot: F64 | None) -> list[_Record]:
        """Tentative tracks for the detections no track claimed, strongest first, none within
        ``spawn_exclusion_px`` of a track assigned on this frame or confirmed (``pix``: their
        predicted positions) or of one born before it, up to ``max_tracks`` with the
        ``n_live`` tracks kept."""
        cfg = self.config
        claimed = np.zeros(len(xy), bool)
        claimed[out.assign[out.assign >= 0]] = True
        anchors = [pix[i] for i, r in enumerate(recs) if out.assign[i] >= 0 or r.confirmed]
        anchors_arr = np.array(anchors).reshape(-1, 2)
        anchors_arr = anchors_arr[np.all(np.isfinite(anchors_arr), axis=1)]
        ex2 = cfg.spawn_exclusion_px ** 2
        born: list[int] = []
        for j in np.argsort(-score, kind="stable"):
            if claimed[j] or n_live + len(born) >= cfg.max_tracks:
                continue
            if len(anchors_arr) and np.min(np.sum((anchors_arr - xy[j]) ** 2, axis=1)) < ex2:
                continue
            born.append(int(j))
            anchors_arr = np.vstack([anchors_arr, xy[j][None]])
        return self._new_records(xy[born], score[born], t, rot)

    def _report(self, rot: F64 | None) -> list[Track]:
        recs = [r for r in self._records if r.confirmed or self.config.report_tentative]
        if not recs:
            return []
        x = np.stack([r.x for r in recs])
        P = np.stack([r.P for r in recs])
        u = angles_to_cam(x[:, 0], x[:, 2], rot)
        pix = cam_to_pixels(self.camera, u)
        lam, dl = cam_to_los(u)

        def g(s: F64) -> F64:
            return np.stack(cam_to_los(angles_to_cam(s[:, 0], s[:, 2], rot)), axis=-1)

        G = kalman.jacobian(g, x)
        C = G @ P @ np.transpose(G, (0, 2, 1))
        astd = np.sqrt(np.maximum(np.diagonal(C, axis1=1, axis2=2), 0.0))
        tracks = []
        for k, r in enumerate(recs):
            status = "tentative" if not r.confirmed else ("confirmed" if r.misses == 0 else "coasting")
            tracks.append(Track(
                track_id=r.track_id if r.confirmed else -r.pid,
                xy=pix[k].copy(),
                bearing=float(lam[k]),
                elevation=float(dl[k]),
                bearing_rate=float(r.x[1]),
                elevation_rate=float(r.x[3]),
                rate_std=np.sqrt(np.array([r.P[1, 1], r.P[3, 3]])),
                status=status,
                hits=r.hits,
                misses=r.misses,
                age=r.age,
                score=r.score,
                angle_std=astd[k].copy(),
                amplitude=r.amplitude,
                size_px=r.size_px,
            ))
        tracks.sort(key=lambda tr: (tr.track_id < 0, abs(tr.track_id)))
        return tracks


def _measurements(detections: Detections) -> tuple[F64, F64, F64, F64]:
    """``(xy, score, amplitude, size_px)`` of the detections with a finite position."""
    xy = np.asarray(detections.xy, dtype=float).reshape(-1, 2)
    score = np.asarray(detections.score, dtype=float).reshape(-1)
    ok = np.all(np.isfinite(xy), axis=1)
    amp = np.asarray(detections.amplitude, dtype=float).reshape(-1)[ok]
    size = np.asarray(detections.size_px, dtype=float).reshape(-1)[ok]
    return xy[ok], score[ok], amp, size
