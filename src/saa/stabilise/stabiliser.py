"""The stabilise stage: pick a method, correct the frame, keep the reference fresh.

``Stabiliser(StabiliseConfig, camera).step(frame) -> (stabilised uint8 image, Transform)``.

Selection (``method``):

- ``"prc"``, ``"flow"``: the image method alone; a frame it cannot match keeps
  the last trusted correction and is flagged ``ok=False``.
- ``"imu"``: the attitude relative to the reference attitude.
- ``"auto"``: the image method ``auto_image`` when its confidence reaches
  ``min_confidence``; otherwise the inertial estimate (featureless blue sky,
  cloud-free frames, a lost match). Where both exist, the image estimate must
  agree with the inertial one: ``d = m_img - (m_imu + b)`` with ``b`` a slowly
  learnt offset (``b += 0.1 (m_img - m_imu - b)`` on agreeing frames; it absorbs
  IMU bias and cloud drift) and ``|d_t| <= auto_gate_px``, else the image match
  is taken for a false one and the inertial estimate is used. With ``combine``
  the two are fused by inverse-variance weights, ``w_img = conf /
  image_sigma_px^2`` and ``w_imu = 1 / imu_sigma_px^2``, per parameter (tx, ty,
  theta), the inertial one corrected by ``b``.
- ``"none"``: identity.

Reference update. All methods compare each frame with one shared reference
frame (image projections, features and attitude of the same frame). It is
re-based to the current frame when the accumulated motion exceeds
``rebase_shift_px`` or ``rebase_angle_deg`` (slow turns, drift), when an image
method's confidence falls below ``rebase_confidence`` (the scene has changed)
or after ``max_failures`` frames in a row that no method could match. On that
frame ``Transform.matrix`` is the identity (the frame *is* the new reference)
and ``Transform.rebase`` maps old-reference pixels to new-reference pixels, the
inverse of the raw -> old-reference estimate, so that temporal filters can move
their belief rather than restart. After failures that relation is only the
last trusted estimate and the transform says ``ok=False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.frame import Frame
from ..core.types import Transform
from ..core.validate import check_choice, check_range
from .base import Estimator, Motion, invert, rigid_raw_to_ref, warp_to_reference
from .flow import FlowEstimator
from .imu import AttitudeLog, IMUEstimator
from .prc import PRCEstimator

METHODS = ("auto", "prc", "flow", "imu", "none")


@dataclass(frozen=True)
class StabiliseConfig:
    """Configuration of :class:`Stabiliser` (units in the names; validated on construction).

    Attributes
    ----------
    method : {"auto", "prc", "flow", "imu", "none"}
        The estimator (see the module docstring).
    auto_image : {"prc", "flow"}
        The image method that ``"auto"`` uses.
    combine : bool
        In ``"auto"``, fuse the image and inertial estimates where both exist.
    min_confidence : float
        Image estimates below this confidence are not used (0..1).
    min_texture_snr : float
        Reference structure / noise (:func:`~saa.stabilise.base.texture_snr`) at or
        below which a sky is featureless; about 1 on blue sky, tens with clouds.
    prc_rotation : bool
        Projection correlation: estimate the rotation as well (from strips of the image).
    prc_strips : int
        Projection correlation: strips per axis for the rotation estimate.
    prc_min_ncc : float
        Projection correlation: a strip whose normalised correlation is at or below this is unmatched.
    max_shift_px : float
        Largest shift the correlation searches (px).
    detrend_sigma_px : float
        High-pass scale of the projections before they are correlated (px).
    flow_level : int
        Optical flow: the pyramid level the features are tracked on.
    flow_features : int
        Optical flow: corners detected on the reference.
    flow_win_px : int
        Optical flow: side of the Lucas-Kanade window (px).
    flow_inlier_px : float
        Optical flow: consensus threshold of a motion vector (full-resolution px).
    flow_min_inliers : int
        Optical flow: fewest consistent vectors for a valid estimate.
    imu_offset_s : float
        IMU time minus camera time of the same instant (s).
    image_sigma_px : float
        Fusion: one-sigma error of an image estimate at confidence 1 (px).
    imu_sigma_px : float
        Fusion: one-sigma error of the inertial estimate (px).
    auto_gate_px : float
        Largest disagreement of the image and inertial estimates (after the learnt offset)
        before the image match is rejected (px).
    rebase_shift_px : float
        Accumulated shift that re-bases the reference (px).
    rebase_angle_deg : float
        Accumulated rotation that re-bases the reference (deg).
    rebase_confidence : float
        An image confidence below this re-bases the reference (the scene has changed).
    max_failures : int
        A run of this many frames no method could match re-bases the reference.
    """

    method: str = "auto"
    auto_image: str = "prc"
    combine: bool = True
    min_confidence: float = 0.3
    min_texture_snr: float = 2.0
    # projection correlation
    prc_rotation: bool = True
    prc_strips: int = 3
    prc_min_ncc: float = 0.5
    max_shift_px: float = 64.0
    detrend_sigma_px: float = 24.0
    # optical flow
    flow_level: int = 1
    flow_features: int = 150
    flow_win_px: int = 15
    flow_inlier_px: float = 1.0
    flow_min_inliers: int = 12
    # inertial
    imu_offset_s: float = 0.0
    image_sigma_px: float = 0.1
    imu_sigma_px: float = 0.3
    auto_gate_px: float = 2.0
    # reference update
    rebase_shift_px: float = 32.0
    rebase_angle_deg: float = 2.0
    rebase_confidence: float = 0.3
    max_failures: int = 5

    def __post_init__(self) -> None:
        p = "stabilise."
        check_choice(p + "method", self.method, METHODS)
        check_choice(p + "auto_image", self.auto_image, ("prc", "flow"))
        check_choice(p + "combine", self.combine, (True, False))
        check_choice(p + "prc_rotation", self.prc_rotation, (True, False))
        check_range(p + "min_confidence", self.min_confidence, 0, 1)
        check_range(p + "min_texture_snr", self.min_texture_snr, 0, None)
        check_range(p + "prc_strips", self.prc_strips, 1, 16, integer=True)
        check_range(p + "prc_min_ncc", self.prc_min_ncc, -1, 1, hi_open=True)
        check_range(p + "max_shift_px", self.max_shift_px, 1, 1000)
        check_range(p + "detrend_sigma_px", self.detrend_sigma_px, 0, 1000)
        check_range(p + "flow_level", self.flow_level, 0, 4, integer=True)
        check_range(p + "flow_features", self.flow_features, 4, 5000, integer=True)
        check_range(p + "flow_win_px", self.flow_win_px, 5, 101, integer=True)
        check_range(p + "flow_inlier_px", self.flow_inlier_px, 0, 100, lo_open=True)
        check_range(p + "flow_min_inliers", self.flow_min_inliers, 2, 5000, integer=True)
        check_range(p + "imu_offset_s", self.imu_offset_s, -1, 1)
        check_range(p + "image_sigma_px", self.image_sigma_px, 0, None, lo_open=True)
        check_range(p + "imu_sigma_px", self.imu_sigma_px, 0, None, lo_open=True)
        check_range(p + "auto_gate_px", self.auto_gate_px, 0, None, lo_open=True)
        check_range(p + "rebase_shift_px", self.rebase_shift_px, 0, None, lo_open=True)
        check_range(p + "rebase_angle_deg", self.rebase_angle_deg, 0, 180, lo_open=True)
        check_range(p + "rebase_confidence", self.rebase_confidence, 0, 1)
        check_range(p + "max_failures", self.max_failures, 1, None, integer=True)


def _fuse(a: Motion, wa: float, b: Motion, wb: float) -> tuple[float, float, float]:
    s = wa + wb
    return ((wa * a.tx + wb * b.tx) / s, (wa * a.ty + wb * b.ty) / s, (wa * a.theta + wb * b.theta) / s)


class Stabiliser:
    """The stabilise stage (see the module docstring).

    Parameters
    ----------
    config : StabiliseConfig
        Method and knobs.
    camera : Camera
        The camera: image size, principal point (rotation centre), focal length.
    state : AttitudeLog, optional
        An attitude log (e.g. :class:`saa.io.source.StateLog`) for time-aligned
        interpolation; without it ``Frame.attitude`` is used.

    Examples
    --------
    >>> import numpy as np
    >>> from saa.core.camera import Camera
    >>> from saa.core.frame import Frame
    >>> st = Stabiliser(StabiliseConfig(method="none"), Camera.from_hfov(51, 64, 48))
    >>> img, tf = st.step(Frame(0, 0.0, np.zeros((48, 64), np.uint8)))
    >>> img.shape, tf.ok, tf.method
    ((48, 64), True, 'none')
    """

    def __init__(self, config: StabiliseConfig, camera: Camera, state: AttitudeLog | None = None) -> None:
        self.config = config
        self.camera = camera
        self.centre = (camera.cx, camera.cy)
        c = config
        self._img: Estimator | None = None
        self._imu: IMUEstimator | None = None
        image_method = c.method if c.method in ("prc", "flow") else (c.auto_image if c.method == "auto" else None)
        if image_method == "prc":
            self._img = PRCEstimator(self.centre, rotation=c.prc_rotation, n_strips=c.prc_strips,
                                     max_shift_px=c.max_shift_px, detrend_sigma_px=c.detrend_sigma_px,
                                     min_ncc=c.prc_min_ncc, min_texture_snr=c.min_texture_snr)
        elif image_method == "flow":
            self._img = FlowEstimator(self.centre, level=c.flow_level, max_features=c.flow_features,
                                      win_px=c.flow_win_px, inlier_px=c.flow_inlier_px,
                                      min_inliers=c.flow_min_inliers, min_texture_snr=c.min_texture_snr)
        if c.method in ("imu", "auto"):
            self._imu = IMUEstimator(camera, log=state, offset_s=c.imu_offset_s)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the reference: the next frame becomes the new reference."""
        for e in (self._img, self._imu):
            if e is not None:
                e.reset()
        self._has_ref = False
        self._held = np.eye(2, 3)
        self._failures = 0
        self._offset = np.zeros(3)
        self.n_rebases = 0
        self.n_gated = 0
        self.n_failed = 0
        self.last_choice = "none"

    @property
    def reference_set(self) -> bool:
        return self._has_ref

    def _set_reference(self, frame: Frame) -> None:
        for e in (self._img, self._imu):
            if e is not None:
                e.set_reference(frame)
        self._has_ref = True
        self._held = np.eye(2, 3)
        self._failures = 0
        self._offset = np.zeros(3)  # learnt image - inertial offset (tx, ty, theta)

    def _check(self, frame: Frame) -> None:
        img = frame.image
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 2:
            raise ValueError(f"Stabiliser: frame {frame.name or frame.index}: image must be a 2-D uint8 array")
        if img.shape != self.camera.shape:
            raise ValueError(f"Stabiliser: frame {frame.name or frame.index}: image is {img.shape[1]}x{img.shape[0]}, "
                             f"camera is {self.camera.width}x{self.camera.height}")

    # ------------------------------------------------------------------ step
    def estimate(self, frame: Frame) -> Transform:
        """The raw -> reference transform of ``frame`` (updates the reference); no warp."""
        self._check(frame)
        c = self.config
        if c.method == "none":
            self.last_choice = "none"
            return Transform.identity("none")
        if not self._has_ref:
            self._set_reference(frame)
            self.last_choice = "reference"
            return Transform(np.eye(2, 3), True, 1.0, self._method_name())
        m_img = self._img.measure(frame) if self._img is not None else Motion()
        m_imu = self._imu.measure(frame) if self._imu is not None else Motion()
        img_ok = m_img.ok and m_img.confidence >= c.min_confidence
        both = img_ok and c.method == "auto" and m_imu.ok
        if both:  # gross-error check of the image match against the inertial estimate
            d = np.array([m_img.tx - m_imu.tx, m_img.ty - m_imu.ty, m_img.theta - m_imu.theta]) - self._offset
            if math.hypot(d[0], d[1]) > c.auto_gate_px:
                img_ok = both = False
                self.n_gated += 1
            else:
                self._offset += 0.1 * d
        chosen: tuple[float, float, float] | None = None
        conf = 0.0
        name = self._method_name()
        if img_ok:
            assert self._img is not None
            chosen, conf, name = (m_img.tx, m_img.ty, m_img.theta), m_img.confidence, self._img.name
            if both and c.combine:
                w_img = m_img.confidence / c.image_sigma_px ** 2
                w_imu = 1.0 / c.imu_sigma_px ** 2
                o = self._offset
                imu_c = Motion(m_imu.tx + o[0], m_imu.ty + o[1], m_imu.theta + o[2], 1.0, True)
                chosen = _fuse(m_img, w_img, imu_c, w_imu)
                name = f"{self._img.name}+imu"
        elif m_imu.ok:
            o = self._offset
            chosen, conf, name = (m_imu.tx + o[0], m_imu.ty + o[1], m_imu.theta + o[2]), m_imu.confidence, "imu"
        self.last_choice = name if chosen is not None else "failed"
        if chosen is None:
            self._failures += 1
            self.n_failed += 1
            if self._failures >= c.max_failures:  # lost: start again from this frame, best guess relation
                rebase = invert(self._held)
                self._set_reference(frame)
                self.n_rebases += 1
                return Transform(np.eye(2, 3), False, 0.0, name, rebase)
            return Transform(self._held.copy(), False, 0.0, name)
        M = rigid_raw_to_ref(*chosen, self.centre)
        self._held = M
        self._failures = 0
        tx, ty, th = chosen
        low_conf = img_ok and m_img.confidence < c.rebase_confidence
        if (math.hypot(tx, ty) > c.rebase_shift_px or abs(th) > math.radians(c.rebase_angle_deg) or low_conf):
            self._set_reference(frame)
            self.n_rebases += 1
            return Transform(np.eye(2, 3), True, conf, name, invert(M))
        return Transform(M, True, conf, name)

    def step(self, frame: Frame) -> tuple[NDArray[np.uint8], Transform]:
        """Stabilised image (the frame warped into the reference) and its transform."""
        tf = self.estimate(frame)
        return warp_to_reference(frame.image, tf.matrix), tf

    def _method_name(self) -> str:
        m = self.config.method
        if m == "auto":
            return self._img.name if self._img is not None else "imu"
        return m
