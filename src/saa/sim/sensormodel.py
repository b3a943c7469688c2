"""The fast fidelity's sensor: the pipeline's measured detection performance.

:func:`measure_pipeline` flies sampled encounters open loop with the whole
pipeline on rendered frames and records, per frame, the true range and whether a
confirmed track lies within ``match_px`` of the intruder's image position, the
bearing and elevation errors of that track, and the times of the first such
track and of the first active command. :func:`fit_sensor_model` fits:

- ``Pd(r)``: the hit rate per range bin (``RANGE_EDGES_M``, bins of >= 20 frames),
  linear between bin centres, held beyond the ends: the measured Pd is not monotone
  (the pipeline loses resolved targets inside ~500 m), so this table is what the
  fast mode uses; ``1 / (1 + exp(a + b ln r))`` (logistic regression in log range,
  maximum likelihood over the frames with the intruder in the image) is reported
  beside it;
- ``angle_sd_rad``: the RMS of the matched tracks' bearing and elevation errors;
- ``latency_s``: the median delay from the first matched track to the first
  active command (the assessor's confirmation and looming time).

:class:`FittedPerception` plays it back: a frame with the intruder in view is a
detection with probability ``Pd(r)`` (independent frames); a track exists from the
first detection and coasts ``coast_s`` after the last; a warning is raised once
the track is ``latency_s`` old and the straight-line predicted horizontal miss is
below ``warn_miss_m``. The avoider acts on these tracks and alerts as on the
pipeline's. SNR is not a covariate: at fixed contrast it is a function of range.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from ..core.camera import Camera
from ..core.geometry import R_BODY_FROM_CAM, body_from_cam, rot_x
from ..core.types import Alert, Command, Track
from .closedloop_flight import camera_los


@dataclass(frozen=True)
class SensorModel:
    """Fitted detection model of one lens."""

    lens: str
    a: float
    b: float
    angle_sd_rad: float
    latency_s: float
    warn_miss_m: float = 300.0
    coast_s: float = 1.0
    frames: int = 0
    encounters: int = 0
    r50_m: float = math.nan
    table_range_m: tuple[float, ...] = ()
    table_pd: tuple[float, ...] = ()

    def pd(self, r: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Pd at range ``r``: the measured table (linear between bin centres, held beyond the
        ends) when there is one, else the logistic."""
        if self.table_range_m:
            return np.interp(np.asarray(r, float), self.table_range_m, self.table_pd)
        z = self.a + self.b * np.log(np.maximum(np.asarray(r, float), 1.0))
        return 1.0 / (1.0 + np.exp(np.clip(z, -50, 50)))

    def range_at(self, p: float) -> float:
        """A range beyond which ``Pd < p`` (inf when there is none)."""
        if self.table_range_m:
            t = np.asarray(self.table_pd)
            if t[-1] >= p:
                return math.inf
            k = int(np.nonzero(t >= p)[0].max()) + 1 if (t >= p).any() else 0
            return float(self.table_range_m[k])
        return float(math.exp((math.log(1.0 / p - 1.0) - self.a) / self.b)) if self.b > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def load_sensor_model(d: dict[str, Any]) -> SensorModel:
    keys = SensorModel.__dataclass_fields__
    return SensorModel(**{k: v for k, v in d.items() if k in keys})


def fit_logistic(log_r: NDArray[np.float64], hit: NDArray[np.bool_]) -> tuple[float, float]:
    """Maximum-likelihood ``(a, b)`` of ``P(hit) = 1 / (1 + exp(a + b log_r))``."""
    y = hit.astype(float)

    def nll(p: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        z = p[0] + p[1] * log_r
        # -log L = sum( log(1 + e^z) - (1 - y) z )  with P(hit) = 1/(1+e^z)
        f = float(np.sum(np.logaddexp(0.0, z) - (1.0 - y) * z))
        s = 1.0 / (1.0 + np.exp(-z)) - (1.0 - y)
        return f, np.array([s.sum(), (s * log_r).sum()])

    res = minimize(nll, np.array([-7.0, 1.0]), jac=True, method="BFGS")
    return float(res.x[0]), float(res.x[1])


def measure_pipeline(enc: Any, cfg: Any = None, match_px: float = 15.0) -> dict[str, Any]:
    """Per-frame detection record of one encounter flown open loop with the whole pipeline."""
    from ..pipeline.config import PipelineConfig
    from ..pipeline.pipeline import Pipeline
    from .simulator import Simulator

    sim = Simulator(enc.scenario(), seed=enc.seed)
    sim.intruders = [enc.trajectory()]
    pipe = Pipeline(cfg or PipelineConfig(), sim.camera)
    rng, hit, err = [], [], []
    t_track = t_cmd = math.nan
    while not sim.done:
        frame, truth = sim.step(None)
        out = pipe.step(frame)
        tr = truth[0]
        if math.isnan(t_cmd) and out.command.active:
            t_cmd = frame.time_s
        if not tr.in_image:
            continue
        best = None
        for t in out.tracks:
            d = math.hypot(t.xy[0] - tr.x, t.xy[1] - tr.y)
            if t.status == "confirmed" and d <= match_px and (best is None or d < best[0]):
                best = (d, t)
        rng.append(tr.range_m)
        hit.append(best is not None)
        if best is not None:
            t = best[1]
            err.append((t.bearing - math.radians(tr.bearing_deg), t.elevation - math.radians(tr.elevation_deg)))
            if math.isnan(t_track):
                t_track = frame.time_s
    return {"index": enc.index, "lens": enc.lens, "range_m": rng, "hit": hit, "angle_err": err,
            "t_track": t_track, "t_cmd": t_cmd}


def fit_sensor_model(records: Sequence[dict[str, Any]], lens: str) -> SensorModel:
    """Fit :class:`SensorModel` from :func:`measure_pipeline` records of one lens."""
    recs = [r for r in records if r["lens"] == lens]
    r = np.concatenate([np.asarray(x["range_m"], float) for x in recs]) if recs else np.zeros(0)
    h = np.concatenate([np.asarray(x["hit"], bool) for x in recs]) if recs else np.zeros(0, bool)
    if len(r) < 10 or h.all() or not h.any():
        raise ValueError(f"sensor model {lens}: need frames both with and without a track ({len(r)} frames)")
    a, b = fit_logistic(np.log(np.maximum(r, 1.0)), h)
    k = np.digitize(r, RANGE_EDGES_M) - 1
    centres, rates = [], []
    for i in range(len(RANGE_EDGES_M) - 1):
        if (k == i).sum() >= MIN_BIN_FRAMES:
            centres.append(float(0.5 * (RANGE_EDGES_M[i] + RANGE_EDGES_M[i + 1])))
            rates.append(float(h[k == i].mean()))
    errs = np.array([e for x in recs for e in x["angle_err"]], float).reshape(-1, 2)
    sd = float(np.sqrt(np.mean(errs**2))) if len(errs) else 1e-3
    lat = [x["t_cmd"] - x["t_track"] for x in recs if np.isfinite(x["t_cmd"]) and np.isfinite(x["t_track"])
           and x["t_cmd"] >= x["t_track"]]
    return SensorModel(lens, a, b, sd, float(np.median(lat)) if lat else 0.0, frames=len(r),
                       encounters=len(recs), r50_m=float(math.exp(-a / b)) if b != 0 else math.nan,
                       table_range_m=tuple(centres), table_pd=tuple(rates))


def _ned_from_body(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """:func:`saa.core.geometry.ned_from_body`'s values with one matrix product.

    Every entry of ``rot_z(yaw) @ rot_y(pitch)`` is one product (the other terms are products
    with 0), so it is written out (``+ 0.0``: a sum of zeros is +0); ``@ rot_x(roll)`` stays
    NumPy's product, whose rounding the other entries depend on.
    """
    cz, sz, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    m = np.array([[cz * cp + 0.0, -sz + 0.0, cz * sp + 0.0], [sz * cp + 0.0, cz + 0.0, sz * sp + 0.0],
                  [-sp + 0.0, 0.0, cp + 0.0]])
    return m @ rot_x(roll)


def _predicted_miss(own_pos: NDArray, own_vel: NDArray, intr_pos: NDArray, intr_vel: NDArray) -> tuple[float, float]:
    """:func:`saa.sim.closedloop_flight.predicted_miss` on floats (``**`` and ``np.hypot`` as there)."""
    d0, d1 = float(intr_pos[0]) - float(own_pos[0]), float(intr_pos[1]) - float(own_pos[1])
    v0, v1 = float(intr_vel[0]) - float(own_vel[0]), float(intr_vel[1]) - float(own_vel[1])
    vh2 = v0 ** 2 + v1 ** 2
    tc = -(d0 * v0 + d1 * v1) / vh2 if vh2 > 0 else -1.0
    return tc, (float(np.hypot(d0 + v0 * tc, d1 + v1 * tc)) if tc > 0 else math.inf)


#: Range bins of the measured Pd table (m) and the frames a bin needs to enter it.
RANGE_EDGES_M = (0.0, 250.0, 500.0, 750.0, 1000.0, 1250.0, 1500.0, 2000.0, 2500.0, 3000.0, 5000.0)
MIN_BIN_FRAMES = 20


@dataclass
class FittedPerception:
    """Tracks and alerts drawn from a :class:`SensorModel` (see the module notes).

    ``yaws_rad``: the cameras' mount yaws (:func:`saa.pipeline.array.array_yaws_deg`); the
    intruder is seen when it lies in any camera's image, by the most central one, and its
    track carries the body-frame bearing (camera bearing + yaw) and the camera's elevation,
    as :func:`saa.pipeline.array.fuse_tracks` gives the avoider.
    """

    camera: Camera
    avoider: Any
    model: SensorModel
    seed: int = 0
    fps: float = 15.0
    n_frames: int = 10_000
    yaws_rad: tuple[float, ...] = (0.0,)
    draws: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # one row of uniforms per frame, so a flight started at a later frame sees the same draws
        self.draws = np.random.default_rng(self.seed).random((self.n_frames + 1, 3))
        self._u = self.draws.tolist()
        self.avoider.reset()
        self.t_first = math.nan
        self.t_last = -math.inf
        self._cam_from_body = [body_from_cam(y).T for y in self.yaws_rad]
        self._single = single = self.yaws_rad == (0.0,)
        # per camera: rows of R_cam_from_body as floats (single camera: R_BODY_FROM_CAM^T, as in
        # los_from_truth), the camera's yaw; the pinhole test needs no distortion
        self._cams = [(tuple(map(tuple, (R_BODY_FROM_CAM.T if single else R).tolist())), yaw)
                      for yaw, R in zip(self.yaws_rad, self._cam_from_body)]
        self._pinhole = not (self.camera.dist and any(self.camera.dist))
        self._cos_out = self._outside_cosine()
        self._pd_table = ((np.asarray(self.model.table_range_m, float), np.asarray(self.model.table_pd, float))
                          if self.model.table_range_m else None)
        self._att: tuple[float, float, float] | None = None
        self._zeros2, self._nan2 = np.zeros(2), np.full(2, np.nan)  # read-only fields of every track
        self._nb: tuple[tuple[float, ...], ...] = ()

    def los(self, own_pos: NDArray, attitude: tuple[float, float, float], intr_pos: NDArray
            ) -> tuple[float, float, float, bool]:
        """(body bearing, elevation, range, seen by a camera) of the intruder.

        :func:`saa.sim.closedloop_flight.los_from_truth` (one camera) and its per-camera
        form on floats: ``d_body = R_nb^T (p_intr - p_own)``, ``d_cam = R_cam_from_body d_body``,
        each product summed in index order as NumPy's matrix-vector product sums it;
        ``R_nb`` (:func:`_ned_from_body`, the values of :func:`saa.core.geometry.ned_from_body`) is kept
        while the attitude holds.
        """
        if attitude != self._att or (0.0 in attitude and repr(attitude) != repr(self._att)):  # -0.0 apart
            self._att, self._nb = attitude, tuple(map(tuple, _ned_from_body(*attitude).T.tolist()))
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._nb
        p, o = intr_pos, own_pos
        x, y, z = float(p[0]) - float(o[0]), float(p[1]) - float(o[1]), float(p[2]) - float(o[2])
        d0, d1, d2 = a0 * x + a1 * y + a2 * z, b0 * x + b1 * y + b2 * z, c0 * x + c1 * y + c2 * z
        single = self._single
        r = 0.0 if single else math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        seen = False
        bb = eb = prev_yaw = math.nan
        for ((m0, m1, m2), (n0, n1, n2), (q0, q1, q2)), yaw in self._cams:
            u, v, w = m0 * d0 + m1 * d1 + m2 * d2, n0 * d0 + n1 * d1 + n2 * d2, q0 * d0 + q1 * d1 + q2 * d2
            if single:
                r = math.sqrt(u * u + v * v + w * w)
            b, e, vis = self._camera_los(u, v, w)
            if single:
                return b, e, r, vis
            if vis and (not seen or abs(b) < abs(bb - prev_yaw)):
                seen, bb, eb, prev_yaw = True, b + yaw, e, yaw
        return bb, eb, r, seen

    def _outside_cosine(self) -> float:
        """``cos(theta)``, ``theta`` the largest angle from the nose of a ray in any camera's image
        (at an image corner: each camera's image is a spherical quadrilateral with sides under
        90 deg) plus 1 mrad; an intruder further than ``theta`` from the nose is in no image.
        ``-2`` (no such test) for distorted cameras or an array reaching 90 deg from the nose."""
        cam = self.camera
        if not self._pinhole:
            return -2.0
        xs = ((-0.5 - cam.cx) / cam.fx, (cam.width - 0.5 - cam.cx) / cam.fx)
        ys = ((-0.5 - cam.cy) / cam.fy, (cam.height - 0.5 - cam.cy) / cam.fy)
        worst = 1.0
        for R in self._cam_from_body:
            for x in xs:
                for y in ys:
                    ray = R.T @ np.array([x, y, 1.0])  # body frame
                    worst = min(worst, float(ray[0] / np.linalg.norm(ray)))
        theta = math.acos(max(-1.0, min(1.0, worst))) + 1e-3
        return math.cos(theta) if theta < math.pi / 2 else -2.0

    def _outside(self, own_pos: NDArray, attitude: tuple[float, float, float], intr_pos: NDArray) -> bool:
        """True when the intruder is surely in no camera's image: further from the nose (body x axis,
        ``(cos(yaw) cos(pitch), sin(yaw) cos(pitch), -sin(pitch))`` in NED) than :meth:`_outside_cosine`'s
        angle (its 1 mrad margin covers this product's rounding)."""
        if self._cos_out < -1.0:
            return False
        _, pitch, yaw = attitude
        cp = math.cos(pitch)
        x, y, z = (float(intr_pos[0]) - float(own_pos[0]), float(intr_pos[1]) - float(own_pos[1]),
                   float(intr_pos[2]) - float(own_pos[2]))
        along = math.cos(yaw) * cp * x + math.sin(yaw) * cp * y - math.sin(pitch) * z
        return along < self._cos_out * math.sqrt(x * x + y * y + z * z)

    def _pixel(self, b: float, e: float) -> NDArray[np.float64]:
        """:meth:`Camera.los_to_pixel` of one line of sight."""
        cam = self.camera
        if self._pinhole:
            return np.array([cam.fx * float(np.tan(b)) + cam.cx, cam.fy * -float(np.tan(e)) + cam.cy])
        x, y = cam.los_to_pixel(b, e)
        return np.array([float(x), float(y)])

    def _camera_los(self, u: float, v: float, w: float) -> tuple[float, float, bool]:
        """:func:`saa.sim.closedloop_flight.camera_los` of the camera-frame direction (u, v, w)."""
        if w <= 1e-6:
            return math.nan, math.nan, False
        cam = self.camera
        if self._pinhole:
            x = cam.fx * (u / w) + cam.cx
            y = cam.fy * (v / w) + cam.cy
            vis = -0.5 <= x <= cam.width - 0.5 and -0.5 <= y <= cam.height - 0.5
            return math.atan2(u, w), math.atan2(-v, w), vis
        return camera_los(cam, np.array([u, v, w]))

    def step(self, time_s: float, own_pos: NDArray, own_vel: NDArray, attitude: tuple[float, float, float],
             intr_pos: NDArray, intr_vel: NDArray) -> Command:
        # out of every image: the line of sight is not needed (step uses it only when seen)
        b, e, r, vis = ((math.nan, math.nan, math.nan, False) if self._outside(own_pos, attitude, intr_pos)
                        else self.los(own_pos, attitude, intr_pos))
        u0, u1, u2 = self._u[min(int(round(time_s * self.fps)), self.n_frames)]
        if vis and u0 < float(np.interp(r, *self._pd_table) if self._pd_table else self.model.pd(r)):
            if math.isnan(self.t_first):
                self.t_first = time_s
            self.t_last = time_s
        tracks: list[Track] = []
        alerts: list[Alert] = []
        if vis and time_s - self.t_last <= self.model.coast_s:
            rho = self.model.angle_sd_rad * math.sqrt(-2 * math.log(max(u1, 1e-300)))
            b += rho * math.cos(2 * math.pi * u2)
            e += rho * math.sin(2 * math.pi * u2)
            tracks.append(Track(1, self._pixel(b, e), b, e, 0.0, 0.0, self._zeros2, "confirmed",
                                angle_std=self._nan2))
            tc, miss = _predicted_miss(own_pos, own_vel, intr_pos, intr_vel)
            if tc > 0:
                old = time_s - self.t_first >= self.model.latency_s
                level = "warning" if (miss < self.model.warn_miss_m and old) else "none"
                alerts.append(Alert(1, level, f"sensor model: predicted miss {miss:.0f} m", ttc_s=tc))
        return self.avoider.step(time_s, tracks, alerts)

    def first_warning(self, t: NDArray[np.float64], d_body: NDArray[np.float64],
                      v_rel: NDArray[np.float64]) -> int:
        """The first frame at which :meth:`step` would raise a warning, for a flight whose frames
        ``t`` hold the intruder at ``d_body`` (body frame, (K, 3)) with the relative velocity
        ``v_rel`` (NED, (K, 3)), the avoider idle until then; ``len(t)`` when none.

        :meth:`step`'s detection, coasting and warning rules, vectorised over the frames (the
        open loop: while no warning is raised the avoider commands nothing, so these frames are
        the open loop's). :meth:`resume_at` then sets the detection state of a later start.
        """
        r = np.linalg.norm(d_body, axis=1)
        vis = np.zeros(len(t), bool)
        for R in self._cam_from_body:
            d = d_body @ R.T
            vis |= self.camera.project(d)[2] & (d[:, 2] > 1e-6)
        u = self.draws[np.minimum(np.round(t * self.fps).astype(int), self.n_frames), 0]
        det = vis & (u < self.model.pd(r))
        self._det_t = t[det]
        if not det.any():
            return len(t)
        t_first = self._det_t[0]
        k_last = np.maximum.accumulate(np.where(det, np.arange(len(t)), -1))
        t_last = np.where(k_last >= 0, t[np.maximum(k_last, 0)], -math.inf)
        vh2 = v_rel[:, 0] ** 2 + v_rel[:, 1] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where(vh2 > 0, -(d_body[:, 0] * v_rel[:, 0] + d_body[:, 1] * v_rel[:, 1]) / vh2, -1.0)
            miss = np.hypot(d_body[:, 0] + v_rel[:, 0] * tc, d_body[:, 1] + v_rel[:, 1] * tc)
        warn = (vis & (t - t_last <= self.model.coast_s) & (tc > 0) & (miss < self.model.warn_miss_m)
                & (t - t_first >= self.model.latency_s))
        return int(np.argmax(warn)) if warn.any() else len(t)

    def resume_at(self, t0: float) -> None:
        """Detection state (first and last detection) of a flight resumed at time ``t0``, from
        :meth:`first_warning`'s frames before it."""
        before = self._det_t[self._det_t < t0]
        self.t_first = float(before[0]) if len(before) else math.nan
        self.t_last = float(before[-1]) if len(before) else -math.inf
