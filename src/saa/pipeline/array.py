"""A camera array (flight core): several cameras on the airframe, a pipeline each, one avoider.

Camera ``i`` is mounted turned ``yaw_i`` from the nose (positive right; no roll or
pitch between them), so ``R_body_from_cam_i = Rz(yaw_i) R_BODY_FROM_CAM``
(:func:`saa.core.geometry.body_from_cam`). :func:`array_yaws_deg` lays ``n`` cameras of
one lens edge to edge, centred on the nose: ``yaw_k = (k - (n - 1) / 2) hfov``, so
three 51-degree cameras see +-76.5 degrees of azimuth without a gap.

Each camera's pipeline runs to its tracks and alerts (its own avoider off). Its
stabiliser is told the mount: the attitude record is the airframe's, and a rotation
vector in the forward camera's axes is one in camera ``i``'s axes after
``M_i = R_cam_i_from_body R_body_from_cam_0`` (the ``imu_mount`` correction, exact:
``R_i = M_i R_0 M_i^T`` for the relative rotation of two attitudes).

Fusion (:func:`fuse_tracks`): a track's bearing in the body frame is its camera
bearing plus ``yaw_i`` (exact for the camera frame's tangent-plane bearing
``atan(X / Z)`` under a yaw mount: it is an azimuth about the body z axis); its
elevation stays the camera's ``atan(-Y / Z)``; rates are unchanged (a constant yaw
offset). Track ids become ``i * ID_STRIDE + id``. Where the fields abut, one aircraft
can hold a track in two cameras: tracks within ``gate_rad`` of each other in body
bearing and elevation are one, and the one with the higher alert level, then the
more central in its camera, is kept. The single avoider (:class:`saa.avoid.Avoider`)
acts on the fused body-frame tracks and alerts; with one camera at yaw 0 the fused
tracks are the camera's own and the command is the single pipeline's.

The error function ``Gamma = Phi_max exp(-c lambda^2)`` is shaped for one camera's field
(``c = 15 / rad^2``: 5 % of ``Phi_max`` at a 51-degree camera's edge). An array of ``n``
cameras edge to edge sees ``n`` times as wide; :func:`array_avoid_config` divides ``c`` by
``n^2`` so that ``Gamma`` falls to the same fraction at the array's edge. Otherwise a target
35 degrees or more off the nose (``Gamma < 0.4 %`` of ``Phi_max``) gets no turn at all,
only the vertical escape.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..avoid.avoider import AvoidConfig, Avoider
from ..core.camera import Camera
from ..core.frame import Frame
from ..core.geometry import R_BODY_FROM_CAM, body_from_cam
from ..core.types import Alert, Command, Track
from .config import PipelineConfig

#: Fused track ids: camera index times this, plus the camera pipeline's id.
ID_STRIDE = 1_000_000
_RANK = {"none": 0, "advisory": 1, "warning": 2}


def array_yaws_deg(n: int, hfov_deg: float) -> tuple[float, ...]:
    """Mount yaws (deg, positive right) of ``n`` cameras of ``hfov_deg`` laid edge to edge on the nose.

    Examples
    --------
    >>> array_yaws_deg(1, 51.0), array_yaws_deg(3, 51.0)
    ((0.0,), (-51.0, 0.0, 51.0))
    """
    if n < 1:
        raise ValueError(f"a camera array needs at least one camera, got {n}")
    return tuple(float((k - (n - 1) / 2.0) * hfov_deg) for k in range(n))


def imu_mount_for(yaw_rad: float) -> tuple[float, ...]:
    """The stabiliser's ``imu_mount`` (row-major) of a camera turned ``yaw_rad`` from the nose:
    ``body_from_cam(yaw)^T R_BODY_FROM_CAM`` (identity at yaw 0)."""
    M = body_from_cam(yaw_rad).T @ R_BODY_FROM_CAM
    return tuple(float(v) for v in np.where(np.abs(M) < 1e-15, 0.0, M).ravel())


def track_to_body(track: Track, camera_index: int, yaw_rad: float) -> Track:
    """A camera's track in the body frame: bearing + ``yaw_rad``, id ``camera_index * ID_STRIDE + id``."""
    if camera_index == 0 and yaw_rad == 0.0:
        return track
    return dataclasses.replace(track, track_id=camera_index * ID_STRIDE + track.track_id,
                               bearing=track.bearing + yaw_rad)


def fuse_tracks(per_camera: Sequence[tuple[Sequence[Track], Sequence[Alert]]], yaws_rad: Sequence[float],
                gate_rad: float = math.radians(1.0)) -> tuple[list[Track], list[Alert]]:
    """Body-frame tracks and alerts of every camera, one per aircraft (see the module notes)."""
    cands: list[tuple[tuple[int, float], Track, Alert | None]] = []
    for i, ((tracks, alerts), yaw) in enumerate(zip(per_camera, yaws_rad)):
        by_id = {a.track_id: a for a in alerts}
        for t in tracks:
            a = by_id.get(t.track_id)
            bt = track_to_body(t, i, yaw)
            aa = None if a is None else (a if bt is t else dataclasses.replace(a, track_id=bt.track_id))
            cands.append(((-_RANK.get(a.level, 0) if a is not None else 1, abs(t.bearing)), bt, aa))
    if len(per_camera) == 1:
        return [c[1] for c in cands], [c[2] for c in cands if c[2] is not None]
    cands.sort(key=lambda c: c[0])
    kept: list[tuple[tuple[int, float], Track, Alert | None]] = []
    for c in cands:
        t = c[1]
        if not any(abs(t.bearing - k[1].bearing) <= gate_rad and abs(t.elevation - k[1].elevation) <= gate_rad
                   for k in kept):
            kept.append(c)
    return [c[1] for c in kept], [c[2] for c in kept if c[2] is not None]


def array_avoid_config(avoid: AvoidConfig, n_cameras: int) -> AvoidConfig:
    """The avoidance law of an array of ``n_cameras`` edge to edge: ``c / n^2`` (module notes)."""
    return avoid if n_cameras == 1 else dataclasses.replace(avoid, c_per_rad2=avoid.c_per_rad2 / n_cameras**2)


@dataclass(frozen=True)
class ArrayResult:
    """One frame of the array: the fused tracks and alerts, the command, each camera's result."""

    tracks: list[Track]
    alerts: list[Alert]
    command: Command
    per_camera: list[object]


class ArrayPipeline:
    """Pipelines of several cameras (one lens) at mount yaws, fused, one avoider.

    ``step(frames)`` takes one frame per camera (same exposure time, the array's order)
    and returns an :class:`ArrayResult`.
    """

    def __init__(self, cfg: PipelineConfig, camera: Camera, yaws_deg: Sequence[float]) -> None:
        from .pipeline import Pipeline

        self.yaws_rad = tuple(math.radians(y) for y in yaws_deg)
        self.camera = camera
        off = dataclasses.replace(cfg, avoid_enabled=False)
        self.pipelines = [Pipeline(off.with_stage("stabilise", imu_mount=imu_mount_for(y))
                                   if y else off, camera) for y in self.yaws_rad]
        self.avoider = (Avoider(array_avoid_config(cfg.avoid, len(self.yaws_rad)), camera)
                        if cfg.track_enabled and cfg.avoid_enabled else None)

    def reset(self) -> None:
        for p in self.pipelines:
            p.reset()
        if self.avoider is not None:
            self.avoider.reset()

    def step(self, frames: Sequence[Frame]) -> ArrayResult:
        if len(frames) != len(self.pipelines):
            raise ValueError(f"{len(self.pipelines)} cameras, got {len(frames)} frames")
        results = [p.step(f) for p, f in zip(self.pipelines, frames)]
        tracks, alerts = fuse_tracks([(r.tracks, r.alerts) for r in results], self.yaws_rad)
        cmd = self.avoider.step(frames[0].time_s, tracks, alerts) if self.avoider is not None else Command()
        return ArrayResult(tracks, alerts, cmd, results)

