"""The stabilise stage: pick a method, correct the frame, keep the reference fresh.

``Stabiliser(StabiliseConfig, camera).step(frame) -> (stabilised uint8 image, Transform)``. Motion model (``model``): ``"rotation"`` (default) corrects by the homography
``H = K R^T K^-1`` of a 3-DOF camera rotation (:mod:`.rotation`; exact for a
distant scene at any field of view); every method feeds it: flow fits ``R``
to its vectors, the IMU gives ``R`` itself, projection correlation's
translation and roll become the rotation that moves the principal point and
rolls about it; under this model projection correlation measures the frame
reduced by 2 (``prc_level``) after warping it by the previous frame's rotation, or in
``auto`` the verified IMU's (``prc_prealign``, :mod:`.prc_aligned`), so that it
only sees a small residual, which projections measure well (the perspective
and roll of a large motion smear them). ``"rigid"`` keeps the 2x3 translation + roll map (the
chapter's; cheaper to warp), exact enough while ``f a (r/f)^2`` stays small
(turn ``a``, radius ``r``): the ``floor`` column of ``saa stabilisation``.

Selection (``method``):

- ``"prc"``, ``"flow"``: the image method alone; a frame it cannot match keeps
  the last trusted correction and is flagged ``ok=False``.
- ``"imu"``: the attitude relative to the reference attitude.
- ``"auto"``: fusion that verifies (:mod:`.monitor`). On frames with texture
  (image confidence >= ``min_confidence``) the IMU rotation is compared with
  the image one; agreeing, the two are fused by inverse-variance weights
  (``combine``: ``w_img = conf / image_sigma_px^2``, ``w_imu = 1 /
  imu_sigma_px^2``, per parameter, the inertial one corrected by a slowly
  learnt offset ``b += 0.1 (m_img - m_imu - b)``); an isolated disagreement
  with a verified IMU rejects the image match (``|d| > auto_gate_px``, the
  previous textured frame agreed); a second in a row does not; persistent
  disagreement is an IMU fault, diagnosed and warned about once, and from then
  on the image estimate is used. On featureless frames the IMU is used alone:
  "verified" when it agreed earlier, "unverified" when it never could be
  checked, not at all after a fault. ``Transform.reason`` says which and why.
- ``"none"``: identity.

Reference update: every method compares each frame with one shared reference, re-based to
the current frame when the accumulated motion exceeds ``rebase_shift_px`` or
``rebase_angle_deg``, when image confidence falls below ``rebase_confidence`` or after
``max_failures`` unmatched frames. On that frame ``Transform.matrix`` is the identity and
``Transform.rebase`` maps old-reference to new-reference pixels, so the temporal filters move
their belief rather than restart (after failures it is the last trusted estimate, ``ok=False``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.errors import ConfigError
from ..core.frame import Frame
from ..core.types import Transform
from ..core.validate import check_choice, check_range, note_allowed
from .base import Estimator, Motion, rigid_raw_to_ref, warp_to_reference
from .flow import FlowEstimator
from .imu import AttitudeLog, IMUEstimator
from .monitor import ImuMonitor
from .prc import PRCEstimator
from .prc_aligned import AlignedPRC
from .rotation import (
    raw_to_ref,
    rigid_of_rotation,
    rotation_from_rigid,
    rotation_from_rotvec,
    rotvec,
)

METHODS = ("auto", "prc", "flow", "imu", "none")
MODELS = ("rotation", "rigid")
IDENTITY_MOUNT = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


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
    prc_prealign : bool
        Under the rotation model, measure projection correlation on the frame warped by the
        previous frame's rotation (in ``auto`` by the verified IMU's, where there is one).
    prc_passes : int
        Projection correlation passes: again (up to ``prc_passes - 1`` times) on the frame
        warped by the new estimate while the last pass moved it by 1 px or more (0.3 px of
        residual at ``prc_level = 0``).
    prc_level : int
        Pre-aligned projection correlation: most reductions of the frame by 2 (area average) before
        it is warped and measured (:mod:`.prc_aligned`); 0 warps and measures the full frame.
    prc_min_width_px : int
        Fewer reductions while the reduced frame would be narrower than this: a smaller frame is
        cheap to measure whole, and the reduction's error grows as the frame shrinks.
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
    model : {"rotation", "rigid"}
        The motion model (see the module docstring).
    imu_offset_s : float
        IMU time minus camera time of the same instant (s).
    imu_mount : 9 floats
        Camera-from-IMU correction of rotation vectors, row-major 3x3 orthogonal (det -1
        allowed: a reversed axis); from ``saa calibrate-imu``.
    imu_bias_rad_s : 3 floats
        Gyro bias removed from the inertial rotation (rad/s, camera axes).
    verify_gate_px : float
        IMU check (:class:`~saa.stabilise.monitor.ImuMonitor`): agreement gate (px).
    verify_frames : int
        IMU check: agreeing frames that verify the IMU.
    fault_frames : int
        IMU check: disagreeing frames of the last 12 that declare a fault.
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
    model: str = "rotation"
    auto_image: str = "prc"
    combine: bool = True
    min_confidence: float = 0.3
    min_texture_snr: float = 2.0
    # projection correlation
    prc_rotation: bool = True
    prc_prealign: bool = True
    prc_passes: int = 2
    prc_level: int = 1
    prc_min_width_px: int = 512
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
    imu_mount: tuple[float, ...] = IDENTITY_MOUNT
    imu_bias_rad_s: tuple[float, ...] = (0.0, 0.0, 0.0)
    verify_gate_px: float = 2.0
    verify_frames: int = 10
    fault_frames: int = 8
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
        check_choice(p + "model", self.model, MODELS)
        check_choice(p + "auto_image", self.auto_image, ("prc", "flow"))
        check_choice(p + "combine", self.combine, (True, False))
        check_choice(p + "prc_rotation", self.prc_rotation, (True, False))
        check_choice(p + "prc_prealign", self.prc_prealign, (True, False))
        check_range(p + "prc_passes", self.prc_passes, 1, 4, integer=True)
        check_range(p + "prc_level", self.prc_level, 0, 4, integer=True)
        check_range(p + "prc_min_width_px", self.prc_min_width_px, 16, 100000, integer=True)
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
        check_range(p + "verify_gate_px", self.verify_gate_px, 0, None, lo_open=True)
        check_range(p + "verify_frames", self.verify_frames, 1, 10000, integer=True)
        check_range(p + "fault_frames", self.fault_frames, 1, 12, integer=True)
        note_allowed(p + "imu_mount", "9 finite numbers: an orthogonal 3x3 matrix, row-major")
        note_allowed(p + "imu_bias_rad_s", "3 finite numbers, norm in [0, 1] rad/s")
        object.__setattr__(self, "imu_mount", _floats(p + "imu_mount", self.imu_mount, 9))
        object.__setattr__(self, "imu_bias_rad_s", _floats(p + "imu_bias_rad_s", self.imu_bias_rad_s, 3))
        check_range(p + "imu_bias_rad_s (norm)", float(np.linalg.norm(self.imu_bias_rad_s)), 0, 1)
        M = np.array(self.imu_mount).reshape(3, 3)
        err = float(np.abs(M @ M.T - np.eye(3)).max())
        if err > 1e-3:
            raise ConfigError(f"{p}imu_mount: must be an orthogonal 3x3 matrix (M M^T = I within 1e-3), "
                              f"got {list(self.imu_mount)} (error {err:.3g})")

    @property
    def mount_matrix(self) -> NDArray[np.float64]:
        """``imu_mount`` as a 3x3 array."""
        return np.array(self.imu_mount, dtype=np.float64).reshape(3, 3)


def _floats(name: str, value: object, n: int) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a list of {n} numbers, got {value!r}") from None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise ConfigError(f"{name}: must be a list of {n} finite numbers, got {value!r}")
    return v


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

    Attributes
    ----------
    warnings : list of str
        One line per IMU fault found (also logged once on logger ``"saa"``).
    monitor : ImuMonitor or None
        The IMU check of ``method="auto"``.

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
        self.K = camera.K
        self.rotation = config.model == "rotation"
        c = config
        self._img: Estimator | None = None
        self._imu: IMUEstimator | None = None
        image_method = c.method if c.method in ("prc", "flow") else (c.auto_image if c.method == "auto" else None)
        self.prc_level = c.prc_level  # the reductions this camera gets
        while self.prc_level > 0 and camera.width < c.prc_min_width_px * 2 ** self.prc_level:
            self.prc_level -= 1
        if image_method == "prc" and self.rotation and c.prc_prealign and self.prc_level > 0 and c.prc_rotation:
            self._img = AlignedPRC(self.K, level=self.prc_level, n_strips=c.prc_strips, max_shift_px=c.max_shift_px,
                                   detrend_sigma_px=c.detrend_sigma_px, min_ncc=c.prc_min_ncc,
                                   min_texture_snr=c.min_texture_snr, passes=c.prc_passes)
        elif image_method == "prc":
            self._img = PRCEstimator(self.centre, rotation=c.prc_rotation, n_strips=c.prc_strips,
                                     max_shift_px=c.max_shift_px, detrend_sigma_px=c.detrend_sigma_px,
                                     min_ncc=c.prc_min_ncc, min_texture_snr=c.min_texture_snr)
        elif image_method == "flow":
            self._img = FlowEstimator(self.centre, level=c.flow_level, max_features=c.flow_features,
                                      win_px=c.flow_win_px, inlier_px=c.flow_inlier_px,
                                      min_inliers=c.flow_min_inliers, min_texture_snr=c.min_texture_snr,
                                      K=self.K if self.rotation else None)
        if c.method in ("imu", "auto"):
            self._imu = IMUEstimator(camera, log=state, offset_s=c.imu_offset_s, mount=c.mount_matrix,
                                     bias_rad_s=np.array(c.imu_bias_rad_s))
        rho = math.sqrt((camera.width ** 2 + camera.height ** 2) / 12.0)
        self.monitor = (ImuMonitor(camera.fx, roll_px=rho, gate_px=c.verify_gate_px, verify_frames=c.verify_frames,
                                   fault_frames=c.fault_frames) if c.method == "auto" else None)
        self.reset()

    @property
    def warnings(self) -> list[str]:
        return list(self.monitor.warnings) if self.monitor is not None else []

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the reference and the IMU check: the next frame becomes the new reference."""
        for e in (self._img, self._imu):
            if e is not None:
                e.reset()
        if self.monitor is not None:
            self.monitor.reset()
        self._has_ref = False
        self._held = self._eye()
        self._failures = 0
        self._offset = np.zeros(3)
        self._last_p = np.zeros(3)
        self._ref_t = 0.0
        self._epoch = 0
        self._last_disagree = False
        self.n_rebases = 0
        self.n_gated = 0
        self.n_failed = 0
        self.last_choice = "none"

    def _eye(self) -> NDArray[np.float64]:
        return np.eye(3) if self.rotation else np.eye(2, 3)

    @property
    def reference_set(self) -> bool:
        return self._has_ref

    def _set_reference(self, frame: Frame) -> None:
        for e in (self._img, self._imu):
            if e is not None:
                e.set_reference(frame)
        self._has_ref = True
        self._held = self._eye()
        self._failures = 0
        self._offset = np.zeros(3)  # learnt image - inertial offset (parameter space)
        self._last_p = np.zeros(3)
        self._ref_t = frame.time_s
        self._epoch += 1

    def _check(self, frame: Frame) -> None:
        img = frame.image
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 2:
            raise ValueError(f"Stabiliser: frame {frame.name or frame.index}: image must be a 2-D uint8 array")
        if img.shape != self.camera.shape:
            raise ValueError(f"Stabiliser: frame {frame.name or frame.index}: image is {img.shape[1]}x{img.shape[0]}, "
                             f"camera is {self.camera.width}x{self.camera.height}")

    # ------------------------------------------------------------------ parameters
    def _rot(self, m: Motion) -> NDArray[np.float64]:
        """Rotation vector of a motion (its R, or the rotation of its rigid part)."""
        R = m.R if m.R is not None else rotation_from_rigid(m.tx, m.ty, m.theta, self.K)
        return rotvec(R)

    def _params(self, m: Motion) -> NDArray[np.float64]:
        """The model's parameters: the rotation vector, or (tx, ty, theta)."""
        return self._rot(m) if self.rotation else np.array([m.tx, m.ty, m.theta])

    def _px(self, d: NDArray[np.float64]) -> float:
        """Size of a parameter difference in pixels at the principal point."""
        return float(self.camera.fx * np.linalg.norm(d)) if self.rotation else math.hypot(d[0], d[1])

    def _matrix(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.rotation:
            return raw_to_ref(self.K, rotation_from_rotvec(p))
        return rigid_raw_to_ref(float(p[0]), float(p[1]), float(p[2]), self.centre)

    def _rigid(self, p: NDArray[np.float64]) -> tuple[float, float, float]:
        if self.rotation:
            return rigid_of_rotation(rotation_from_rotvec(p), self.K)
        return float(p[0]), float(p[1]), float(p[2])

    # ------------------------------------------------------------------ step
    def _choose(self, frame: Frame, m_img: Motion, m_imu: Motion
                ) -> tuple[NDArray[np.float64] | None, float, str, str]:
        """(parameters, confidence, method name, reason) of this frame's estimate."""
        c = self.config
        img_ok = m_img.ok and m_img.confidence >= c.min_confidence
        img_name = self._img.name if self._img is not None else "none"
        if c.method != "auto":
            if img_ok:
                return self._params(m_img), m_img.confidence, img_name, ""
            if m_imu.ok:
                return self._params(m_imu), m_imu.confidence, "imu", ""
            return None, 0.0, self._method_name(), "no match" if self._img is not None else "no attitude"
        mon = self.monitor
        assert mon is not None
        if img_ok and m_imu.ok:
            p_img, p_imu = self._params(m_img), self._params(m_imu)
            agree = mon.compare(frame.time_s, self._ref_t, self._epoch, self._rot(m_img), self._rot(m_imu))
            if mon.state == "fault":
                return p_img, m_img.confidence, img_name, f"imu fault: {mon.fault or 'persistent disagreement'}"
            d = p_img - p_imu - self._offset
            isolated = not self._last_disagree
            self._last_disagree = not agree
            if not agree and isolated and mon.state == "verified" and self._px(d) > c.auto_gate_px:
                self.n_gated += 1
                return p_imu + self._offset, m_imu.confidence, "imu", "image rejected: disagrees with verified imu"
            if not agree:
                return p_img, m_img.confidence, img_name, f"imu disagrees ({mon.state})"
            self._offset += 0.1 * d
            if c.combine:
                w_img = m_img.confidence / c.image_sigma_px ** 2
                w_imu = 1.0 / c.imu_sigma_px ** 2
                p = (w_img * p_img + w_imu * (p_imu + self._offset)) / (w_img + w_imu)
                return p, m_img.confidence, f"{img_name}+imu", f"imu agrees ({mon.state})"
            return p_img, m_img.confidence, img_name, f"imu agrees ({mon.state})"
        if img_ok:
            return self._params(m_img), m_img.confidence, img_name, "no imu attitude"
        if m_imu.ok:
            if mon.state == "fault":
                return None, 0.0, "imu", f"featureless; imu not used (fault: {mon.fault or 'persistent disagreement'})"
            return (self._params(m_imu) + self._offset, m_imu.confidence, "imu",
                    "featureless; imu verified" if mon.state == "verified" else "featureless; imu unverified")
        return None, 0.0, self._method_name(), "featureless; no imu attitude"

    def _measure_image(self, frame: Frame, m_imu: Motion) -> Motion:
        """The image method's motion; projection correlation pre-aligned under the rotation model,
        starting from the verified IMU's rotation where there is one (``auto``), else from the
        previous frame's."""
        img = self._img
        if img is None:
            return Motion()
        if isinstance(img, AlignedPRC):
            start = self._last_p
            if m_imu.ok and self.monitor is not None and self.monitor.state == "verified":
                start = self._params(m_imu) + self._offset
            return img.measure_rotation(frame.image, rotation_from_rotvec(start))
        if not (isinstance(img, PRCEstimator) and self.rotation and self.config.prc_prealign):
            return img.measure(frame)
        R0 = rotation_from_rotvec(self._last_p)
        aligned = frame.image if not self._last_p.any() else warp_to_reference(frame.image, raw_to_ref(self.K, R0))
        m = img.measure_aligned(aligned)
        if not m.ok:
            return m
        R = R0 @ rotation_from_rigid(m.tx, m.ty, m.theta, self.K)  # raw = R0 (aligned), aligned = Rm (ref)
        for _ in range(self.config.prc_passes - 1):
            if math.hypot(m.tx, m.ty) < 0.3:  # a residual this small leaves < 0.03 px of perspective
                break
            m2 = img.measure_aligned(warp_to_reference(frame.image, raw_to_ref(self.K, R)))
            if not m2.ok:
                break
            m = m2
            R = R @ rotation_from_rigid(m2.tx, m2.ty, m2.theta, self.K)
        tx, ty, th = rigid_of_rotation(R, self.K)
        return Motion(tx, ty, th, m.confidence, True, R=R)

    def estimate(self, frame: Frame) -> Transform:
        """The raw -> reference transform of ``frame`` (updates the reference); no warp."""
        self._check(frame)
        c = self.config
        if c.method == "none":
            self.last_choice = "none"
            return Transform.identity("none")
        if self.monitor is not None and self._imu is not None:
            att = self._imu.attitude(frame)
            self.monitor.observe_attitude(None if att is None else (att.roll, att.pitch, att.yaw))
        if not self._has_ref:
            self._set_reference(frame)
            self.last_choice = "reference"
            return Transform(self._eye(), True, 1.0, self._method_name(), reason="reference")
        m_imu = self._imu.measure(frame) if self._imu is not None else Motion()
        m_img = self._measure_image(frame, m_imu)
        chosen, conf, name, reason = self._choose(frame, m_img, m_imu)
        self.last_choice = name if chosen is not None else "failed"
        if chosen is None:
            self._failures += 1
            self.n_failed += 1
            if self._failures >= c.max_failures:  # lost: start again from this frame, best guess relation
                rebase = _inverse(self._held)
                self._set_reference(frame)
                self.n_rebases += 1
                return Transform(self._eye(), False, 0.0, name, rebase, reason)
            return Transform(self._held.copy(), False, 0.0, name, reason=reason)
        M = self._matrix(chosen)
        self._held = M
        self._last_p = np.asarray(chosen, dtype=np.float64).copy()
        self._failures = 0
        tx, ty, th = self._rigid(chosen)
        low_conf = name != "imu" and m_img.ok and m_img.confidence < c.rebase_confidence
        if (math.hypot(tx, ty) > c.rebase_shift_px or abs(th) > math.radians(c.rebase_angle_deg) or low_conf):
            self._set_reference(frame)
            self.n_rebases += 1
            return Transform(self._eye(), True, conf, name, _inverse(M), reason)
        return Transform(M, True, conf, name, reason=reason)

    def step(self, frame: Frame) -> tuple[NDArray[np.uint8], Transform]:
        """Stabilised image (the frame warped into the reference) and its transform."""
        tf = self.estimate(frame)
        return warp_to_reference(frame.image, tf.matrix), tf

    def _method_name(self) -> str:
        m = self.config.method
        if m == "auto":
            return self._img.name if self._img is not None else "imu"
        return m


def _inverse(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a (2, 3) affine or (3, 3) homography (same shape, ``H[2, 2] = 1``)."""
    if M.shape == (2, 3):
        return np.linalg.inv(np.vstack([M, [0.0, 0.0, 1.0]]))[:2]
    inv = np.linalg.inv(M)
    return inv / inv[2, 2]
