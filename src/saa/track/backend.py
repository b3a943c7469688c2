"""Predict-associate-update back ends: lean numpy, and Stone Soup.

Both solve the same problem for all live tracks of one frame and return the
same answer (a test checks they agree): predict every track by ``dt`` with the
constant-velocity model, gate by Mahalanobis distance in pixels, assign
detections by global nearest neighbour, group by group (confirmed tracks
first, then tentative ones on what is left), and apply the extended Kalman
update to the assigned tracks.

The Stone Soup back end uses ``KalmanPredictor`` with
``CombinedLinearGaussianTransitionModel([ConstantVelocity(q)] * 2)``,
``ExtendedKalmanUpdater`` with :class:`PixelMeasurementModel` (written here:
Stone Soup has no camera model), ``DistanceHypothesiser`` with the
``Mahalanobis`` measure and ``GNNWith2DAssignment``. Its types stay inside this
module.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from . import kalman
from .associate import gnn_assign
from .los import angles_to_cam, cam_to_pixels

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def measure_fn(camera: Camera, r_ned_from_cam: F64 | None):
    """The measurement function ``h: (k, 4) states -> (k, 2) pixels`` for one frame."""

    def h(x: F64) -> F64:
        return cam_to_pixels(camera, angles_to_cam(x[:, 0], x[:, 2], r_ned_from_cam))

    return h


@dataclass(frozen=True)
class StepOutput:
    """Result of one predict-associate-update pass over ``n`` tracks."""

    x: F64  # (n, 4) posterior (predicted where missed)
    P: F64  # (n, 4, 4)
    assign: I64  # (n,) detection index or -1
    distance: F64  # (n,) Mahalanobis distance of the assigned detection (NaN where missed)


class LeanBackend:
    """Batched numpy implementation (the default: fast enough for real time)."""

    name = "lean"

    def __init__(self, q: float, sigma_px: float) -> None:
        self.q = q
        self.R = np.eye(2) * sigma_px ** 2

    def step(self, x: F64, P: F64, dt: float, z: F64, camera: Camera,
             r_ned_from_cam: F64 | None, groups: Sequence[I64], gate: float,
             q_scale: F64 | None = None) -> StepOutput:
        n = len(x)
        assign = np.full(n, -1, np.int64)
        if n == 0:
            return StepOutput(x.copy(), P.copy(), assign, np.zeros(0))
        qs = np.ones(n) if q_scale is None else np.asarray(q_scale, dtype=float)
        xp, Pp = kalman.predict(x, P, dt, self.q * qs)
        h = measure_fn(camera, r_ned_from_cam)
        zhat, H, S = kalman.innovation_stats(xp, Pp, self.R, h)
        dist = kalman.mahalanobis(zhat, S, z)
        free = np.ones(len(z), bool)
        for g in groups:
            if len(g) == 0 or not free.any():
                continue
            cols = np.flatnonzero(free)
            a = gnn_assign(dist[np.ix_(g, cols)], gate)
            hit = a >= 0
            assign[g[hit]] = cols[a[hit]]
            free[cols[a[hit]]] = False
        hit = np.flatnonzero(assign >= 0)
        if len(hit):
            xu, Pu = kalman.update(xp[hit], Pp[hit], z[assign[hit]], zhat[hit], H[hit], S[hit])
            xp[hit] = xu
            Pp[hit] = Pu
        dist_out = np.full(n, np.nan)
        dist_out[hit] = dist[hit, assign[hit]]
        return StepOutput(xp, Pp, assign, dist_out)


# ----------------------------------------------------------------------------- Stone Soup
_EPOCH = _dt.datetime(2000, 1, 1)


def _stamp(t: float) -> _dt.datetime:
    return _EPOCH + _dt.timedelta(seconds=float(t))


def _pixel_model_class():  # built lazily so that importing saa.track stays cheap
    from stonesoup.base import Property
    from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement
    from stonesoup.types.array import StateVector, StateVectors

    class PixelMeasurementModel(NonLinearGaussianMeasurement):
        """Angles ``[a, a_dot, e, e_dot]`` to raw-frame pixels through :class:`saa.core.camera.Camera`."""

        camera: Camera = Property(doc="The project's camera model")
        r_ned_from_cam: np.ndarray = Property(default=None, doc="Attitude rotation, None: camera angles")

        @property
        def ndim_meas(self) -> int:
            return 2

        def function(self, state, noise=False, **kwargs):
            sv = np.asarray(state.state_vector, dtype=float)
            px = cam_to_pixels(self.camera, angles_to_cam(sv[0], sv[2], self.r_ned_from_cam)).T
            if noise is True:
                px = px + np.asarray(self.rvs(num_samples=px.shape[1], **kwargs))
            elif noise is not False:
                px = px + np.asarray(noise)
            return StateVectors(px) if px.shape[1] > 1 else StateVector(px)

    return PixelMeasurementModel


class _PerTrackPredictor:
    """Routes each Stone Soup track to the KalmanPredictor of its own process-noise level."""

    def __init__(self, table: dict[int, object]) -> None:
        self.table = table

    def predict(self, prior, timestamp=None, **kwargs):  # type: ignore[no-untyped-def]
        return self.table[id(prior)].predict(prior, timestamp=timestamp, **kwargs)  # type: ignore[attr-defined]


class StoneSoupBackend:
    """The same pass built from Stone Soup components (slower per step; see ``saa bench``)."""

    name = "stonesoup"

    def __init__(self, q: float, sigma_px: float) -> None:
        from stonesoup.models.transition.linear import (
            CombinedLinearGaussianTransitionModel, ConstantVelocity)
        from stonesoup.predictor.kalman import KalmanPredictor
        from stonesoup.updater.kalman import ExtendedKalmanUpdater

        self.q = q
        self.R = np.eye(2) * sigma_px ** 2
        self._model_cls = _pixel_model_class()
        self._cv = lambda qq: CombinedLinearGaussianTransitionModel(
            [ConstantVelocity(qq), ConstantVelocity(qq)])
        self._predictor_cls = KalmanPredictor
        self._predictors: dict[float, object] = {}
        self.updater = ExtendedKalmanUpdater(measurement_model=None)

    def _predictor(self, qq: float):  # one KalmanPredictor per process-noise level
        if qq not in self._predictors:
            self._predictors[qq] = self._predictor_cls(self._cv(qq))
        return self._predictors[qq]

    def step(self, x: F64, P: F64, dt: float, z: F64, camera: Camera,
             r_ned_from_cam: F64 | None, groups: Sequence[I64], gate: float,
             q_scale: F64 | None = None) -> StepOutput:
        from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
        from stonesoup.hypothesiser.distance import DistanceHypothesiser
        from stonesoup.measures import Mahalanobis
        from stonesoup.types.detection import Detection
        from stonesoup.types.state import GaussianState
        from stonesoup.types.track import Track as SSTrack

        n = len(x)
        assign = np.full(n, -1, np.int64)
        xo = x.copy()
        Po = P.copy()
        dist_out = np.full(n, np.nan)
        if n == 0:
            return StepOutput(xo, Po, assign, dist_out)
        qs = np.ones(n) if q_scale is None else np.asarray(q_scale, dtype=float)
        t0, t1 = _stamp(0.0), _stamp(dt)
        model = self._model_cls(ndim_state=4, mapping=(0, 2), noise_covar=self.R,
                                camera=camera, r_ned_from_cam=r_ned_from_cam)
        self.updater.measurement_model = model
        tracks = [SSTrack([GaussianState(x[i].reshape(4, 1), P[i], timestamp=t0)]) for i in range(n)]
        dets = [Detection(z[j].reshape(2, 1), timestamp=t1, measurement_model=model) for j in range(len(z))]
        index = {id(d): j for j, d in enumerate(dets)}
        free = set(range(len(dets)))
        per_track = {id(tracks[i]): self._predictor(self.q * float(qs[i])) for i in range(n)}
        hyp = DistanceHypothesiser(_PerTrackPredictor(per_track), self.updater, Mahalanobis(),
                                   missed_distance=gate)
        assoc = GNNWith2DAssignment(hyp)
        for g in groups:
            if len(g) == 0:
                continue
            pool = {dets[j] for j in free}
            result = assoc.associate({tracks[i] for i in g}, pool, t1)
            for i in g:
                h = result[tracks[i]]
                if h:  # a detection
                    j = index[id(h.measurement)]
                    assign[i] = j
                    dist_out[i] = float(h.distance)
                    free.discard(j)
                    post = self.updater.update(h)
                else:
                    post = h.prediction
                xo[i] = np.asarray(post.state_vector, dtype=float).ravel()
                Po[i] = np.asarray(post.covar, dtype=float)
        # tracks in no group are predicted only
        grouped = np.zeros(n, bool)
        for g in groups:
            grouped[g] = True
        for i in np.flatnonzero(~grouped):
            pred = per_track[id(tracks[i])].predict(tracks[i], timestamp=t1)
            xo[i] = np.asarray(pred.state_vector, dtype=float).ravel()
            Po[i] = np.asarray(pred.covar, dtype=float)
        return StepOutput(xo, Po, assign, dist_out)


def make_backend(name: str, q: float, sigma_px: float) -> LeanBackend | StoneSoupBackend:
    """Back end by name: ``'lean'`` or ``'stonesoup'``."""
    if name == "stonesoup":
        return StoneSoupBackend(q, sigma_px)
    return LeanBackend(q, sigma_px)
