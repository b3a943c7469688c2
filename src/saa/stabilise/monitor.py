"""Checking the IMU against the image: agreement, verification and fault diagnosis.

On every frame with texture both the image and the IMU give the camera
rotation reference -> raw, as rotation vectors ``r_img`` and ``r_imu``
(:mod:`saa.stabilise.rotation`). Their disagreement at the principal point is
``d = |W (r_img - r_imu)|`` pixels with ``W = diag(f, f, rho)`` (pitch and yaw
move the principal point by ``f`` px/rad, roll moves a point at the RMS radius
``rho`` of the frame by ``rho`` px/rad), after removing a slowly learnt offset
``o`` (``o += 0.1 (e - o)`` on agreeing frames, ``e = r_img - r_imu``, reset with
each reference): drifting clouds and a small gyro bias move the image apart
from the IMU slowly, and that is no fault. ``d <= gate_px`` is an agreeing
frame, unless the offset grows faster than ``max_drift_dps`` (a gyro bias
beyond any plausible cloud drift), measured once the reference is 1 s old.

States: ``unverified`` until ``verify_frames`` agreeing frames; ``verified``
after; ``fault`` once ``fault_frames`` of the last ``fault_window`` textured
frames disagree (from either state); from then on the image is used. The
fault is diagnosed once ``diagnose_samples`` textured frames are stored, by the model that explains the disagreement best
(:func:`diagnose`), and reported once as a warning (``logging`` logger
``"saa"`` and :attr:`ImuMonitor.warnings`). Missing attitudes (dropped values)
are counted on every frame and reported the same way; attitudes repeated
exactly from the previous frame name a fault "frozen" when a disagreement comes
with them (a slow IMU also repeats values, and agrees).

Diagnosis models, each fitted by least squares to ``e = r_img - r_imu``:

- axes: ``r_img = A r_imu``; A's nearest orthogonal matrix, in body axes,
  names a sign error (det -1), a mounting rotation (a signed axis permutation)
  or a boresight error (a small rotation, its angle);
- time offset: ``r_img(t) = r_imu(t + delta)`` within each reference epoch
  (interpolated; ``delta`` on a 10 ms grid, > 0: the IMU lags);
- bias: ``e = b (t - t_ref)`` (an integrated gyro bias, rad/s).

A small mounting rotation (boresight error) stays within the gate; while the
IMU agrees it is fitted, ``r_img - r_imu = d x r_imu`` (:func:`mount_rotation`,
detrended per epoch), and warned about once when ``|d| >= mount_warn_deg`` and
``d^T C^-1 d >= mount_chi2`` (``C`` from the fit's residual), on motion of at
least ``mount_motion_px``; the IMU stays in use.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.geometry import R_BODY_FROM_CAM

LOG = logging.getLogger("saa")
STATES = ("unverified", "verified", "fault")
_AXES = ("roll", "pitch", "yaw")
OFFSET_GRID_S = np.round(np.arange(-0.3, 0.3001, 0.01), 3)   # time offsets tried by the diagnosis (s)


def _rms(e: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=-1)))) if e.size else 0.0


def _signed_permutation(O: NDArray[np.float64]) -> NDArray[np.float64] | None:
    P = np.round(O)
    ok = (np.abs(O - P).max() < 0.35 and np.all(np.abs(P).sum(axis=0) == 1)
          and np.all(np.abs(P).sum(axis=1) == 1))
    return P if ok else None


def name_axes(A: NDArray[np.float64]) -> str:
    """Words for a camera-axes correction ``r_img = A r_imu`` (see the module docstring)."""
    U, _, Vt = np.linalg.svd(A)
    O_cam = U @ Vt
    O = R_BODY_FROM_CAM @ O_cam @ R_BODY_FROM_CAM.T  # body axes
    P = _signed_permutation(O)
    if P is not None and np.array_equal(np.abs(P), np.eye(3)) and not np.array_equal(P, np.eye(3)):
        bad = [_AXES[i] for i in range(3) if P[i, i] < 0]
        return "sign error: " + " and ".join(bad) + " reversed"
    if np.linalg.det(O) < 0:
        return "sign error: axes reversed and permuted"
    ang = math.degrees(math.acos(float(np.clip((np.trace(O) - 1.0) / 2.0, -1.0, 1.0))))
    if P is None and ang > 20.0:
        return ""  # no plausible mount: neither an axis permutation nor a small boresight error
    if P is not None and not np.array_equal(P, np.eye(3)):
        w = np.array([O[2, 1] - O[1, 2], O[0, 2] - O[2, 0], O[1, 0] - O[0, 1]])
        ax = _AXES[int(np.argmax(np.abs(w)))] if np.linalg.norm(w) > 1e-6 else "an axis"
        return f"mounting rotation: axes permuted ({ang:.0f} deg about {ax})"
    return f"mounting (boresight) error of {ang:.1f} deg"


def diagnose(t: NDArray[np.float64], t_ref: NDArray[np.float64], epoch: NDArray[np.int64],
             r_img: NDArray[np.float64], r_imu: NDArray[np.float64], f_px: float) -> tuple[str, dict[str, float]]:
    """The fault that best explains ``r_img - r_imu`` over N samples, and each model's RMS (px).

    Returns ``(name, residuals)``; ``name`` is "" when no model explains at
    least half of the disagreement (then it says so with the RMS).
    """
    e = r_img - r_imu
    base = _rms(e) * f_px
    res: dict[str, float] = {"none": base}
    names: dict[str, str] = {}
    n = len(e)
    if n >= 6:
        A_t, *_ = np.linalg.lstsq(r_imu, r_img, rcond=None)
        A = A_t.T
        res["axes"] = _rms(r_img - r_imu @ A.T) * f_px
        if name_axes(A):
            names["axes"] = name_axes(A)
    # time offset: the IMU's rotation vectors re-sampled at t + delta within each reference epoch
    # (linear interpolation), for delta on a grid; each epoch is centred (the reference's own lag
    # is a constant per epoch); samples the shift takes outside their epoch keep their plain error
    best = (math.inf, 0.0)
    for delta in OFFSET_GRID_S:
        sq, m = 0.0, 0
        for ep in np.unique(epoch):
            i = np.flatnonzero(epoch == ep)
            ts = t[i] + delta
            inside = (ts >= t[i].min()) & (ts <= t[i].max())
            if len(i) >= 4 and inside.sum() >= 3:
                sh = np.column_stack([np.interp(ts[inside], t[i], r_imu[i, c]) for c in range(3)])
                ei = r_img[i][inside] - sh
                sq += float(np.sum((ei - ei.mean(axis=0)) ** 2))
                m += int(inside.sum())
        if m >= max(6, n // 2):
            rest = n - m
            val = (sq + float(np.sum(e ** 2)) * rest / n) / n
            if val < best[0]:
                best = (val, delta)
    if math.isfinite(best[0]) and best[1] != 0.0:
        res["offset"] = math.sqrt(best[0]) * f_px
        delta = best[1]
        lag = "IMU lags the camera" if delta > 0 else "IMU leads the camera"
        names["offset"] = f"time offset of about {1e3 * delta:+.0f} ms ({lag})"
    dt = (t - t_ref)[:, None]
    if n >= 6 and float(np.sum(dt ** 2)) > 0:
        b = (dt * e).sum(axis=0) / float(np.sum(dt ** 2))
        res["bias"] = _rms(e - dt * b) * f_px
        names["bias"] = f"bias: attitude drifting {math.degrees(float(np.linalg.norm(b))):.2f} deg/s"
    cands = [k for k in names if res[k] < 0.5 * base]
    if not cands:
        return "", res
    best = min(cands, key=lambda k: res[k])
    simple = [k for k in cands if k != "axes"]  # 1 or 3 parameters against 9: the axes must do much better
    if best == "axes" and simple and res["axes"] > 0.5 * min(res[k] for k in simple):
        best = min(simple, key=lambda k: res[k])
    return names[best], res


def _detrend(t: NDArray[np.float64], epoch: NDArray[np.int64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x`` less its least-squares line in ``t`` within each epoch; epochs of < 4 samples are dropped."""
    out = []
    for ep in np.unique(epoch):
        i = np.flatnonzero(epoch == ep)
        if len(i) < 4:
            continue
        G = np.column_stack([np.ones(len(i)), t[i] - t[i].mean()])
        coef, *_ = np.linalg.lstsq(G, x[i], rcond=None)
        out.append(x[i] - G @ coef)
    return np.concatenate(out) if out else np.zeros((0, 3))


def mount_rotation(t: NDArray[np.float64], epoch: NDArray[np.int64], r_img: NDArray[np.float64],
                   r_imu: NDArray[np.float64], W: NDArray[np.float64]) -> tuple[float, float, float]:
    """The small rotation ``d`` (rotation vector) that best maps ``r_imu`` onto ``r_img``,
    ``r_img - r_imu = d x r_imu``, fitted by weighted least squares (weights ``W``, as the gate
    weighs) on the vectors detrended per epoch: ``(angle_deg, chi2, motion_px)``, where
    ``chi2 = d^T C^-1 d`` with ``C`` the covariance of ``d`` from the fit's own residual and
    ``motion_px`` the RMS of ``W r_imu`` detrended (the motion the fit has to work with)."""
    a, b = _detrend(t, epoch, r_imu), _detrend(t, epoch, r_img)
    n = len(a)
    if n < 6:
        return 0.0, 0.0, 0.0
    # d x a = -[a]x d: rows of J_k = -[a_k]x, weighted by W
    J = np.zeros((n, 3, 3))
    J[:, 0, 1], J[:, 0, 2] = a[:, 2], -a[:, 1]
    J[:, 1, 0], J[:, 1, 2] = -a[:, 2], a[:, 0]
    J[:, 2, 0], J[:, 2, 1] = a[:, 1], -a[:, 0]
    Jw = (W[None, :, None] * J).reshape(-1, 3)
    ew = (W * (b - a)).reshape(-1)
    d, *_ = np.linalg.lstsq(Jw, ew, rcond=None)
    res = ew - Jw @ d
    dof = max(len(ew) - 3, 1)
    s2 = float(res @ res) / dof
    N = Jw.T @ Jw
    chi2 = float(d @ N @ d) / s2 if s2 > 0 else 0.0
    return math.degrees(float(np.linalg.norm(d))), chi2, _rms(W * a)


class ImuMonitor:
    """Verification state of the IMU against the image (see the module docstring).

    Parameters
    ----------
    f_px : float
        Focal length (px): turns rotation vectors into pixels.
    roll_px : float
        RMS radius of the frame (px): the size of a roll difference.
    gate_px : float
        Largest agreeing disagreement.
    verify_frames : int
        Agreeing textured frames that verify the IMU.
    fault_frames, fault_window : int
        A fault is declared when ``fault_frames`` of the last ``fault_window`` textured
        frames disagree.
    diagnose_samples : int
        Textured frames stored before the fault is named and reported.
    max_drift_dps : float
        Largest drift of image against IMU (deg/s) that is not a fault.
    missing_frac, missing_window : float, int
        Dropped or frozen values are reported when they make up ``missing_frac`` of the
        last ``missing_window`` frames.
    mount_warn_deg, mount_chi2, mount_every : float, float, int
        The mounting-rotation check (module docstring): smallest angle reported, the
        significance it needs (the residuals are correlated in time, so the bound sits
        well above the 3-dof 0.1 % point, 16.3), and how often (textured frames) it runs.
    mount_motion_px : float
        Least RMS motion (px, detrended) the mount check needs: against a pixel or two of motion,
        the image estimate's own errors (its scale, its sub-pixel bias) fit as a rotation of
        several degrees; a boresight error is measurable only on motion of several pixels.
    """

    def __init__(self, f_px: float, *, roll_px: float | None = None, gate_px: float = 2.0, verify_frames: int = 10, fault_frames: int = 8,
                 fault_window: int = 12, missing_frac: float = 0.1, missing_window: int = 30,
                 keep: int = 120, diagnose_samples: int = 45, max_drift_dps: float = 0.2,
                 mount_warn_deg: float = 1.0, mount_chi2: float = 25.0, mount_every: int = 15,
                 mount_motion_px: float = 3.0) -> None:
        self.f_px = float(f_px)
        self.W = np.array([f_px, f_px, f_px if roll_px is None else roll_px], dtype=np.float64)
        self.gate_px = gate_px
        self.verify_frames = verify_frames
        self.fault_frames = fault_frames
        self.missing_frac = missing_frac
        self.keep = keep
        self.diagnose_samples = diagnose_samples
        self.max_drift = math.radians(max_drift_dps)
        self.mount_warn_deg, self.mount_chi2, self.mount_every = mount_warn_deg, mount_chi2, mount_every
        self.mount_motion_px = mount_motion_px
        self._recent: deque[bool] = deque(maxlen=fault_window)
        self._avail: deque[int] = deque(maxlen=missing_window)   # 0 fine, 1 missing, 2 repeated
        self.reset()

    def reset(self) -> None:
        self.state = "unverified"
        self.fault = ""
        self.n_agree = 0
        self.n_compared = 0
        self.warnings: list[str] = []
        self._recent.clear()
        self._avail.clear()
        self._samples: deque[tuple[float, float, int, NDArray[np.float64], NDArray[np.float64]]] = \
            deque(maxlen=self.keep)
        self._last_att: tuple[float, float, float] | None = None
        self._reported: set[str] = set()
        self.residuals: dict[str, float] = {}
        self._o = np.zeros(3)
        self._o_epoch = -1
        self.mount_deg = self.mount_significance = 0.0

    def _warn(self, key: str, text: str) -> None:
        if key in self._reported:
            return
        self._reported.add(key)
        msg = f"stabilise: IMU {text}"
        self.warnings.append(msg)
        LOG.warning(msg)

    def observe_attitude(self, att: tuple[float, float, float] | None) -> None:
        """Count a frame's IMU record: missing (None or NaN), repeated exactly, or fine. Records
        missing before the first one arrives are not counted (a source without an IMU)."""
        if att is None or not np.isfinite(att).all():
            if self._last_att is None:
                return  # no IMU record yet (a source without one): nothing is dropped
            code = 1
        elif self._last_att is not None and tuple(att) == self._last_att:
            code = 2
        else:
            code = 0
        if code != 1 and att is not None:
            self._last_att = tuple(float(a) for a in att)  # type: ignore[assignment]
        self._avail.append(code)
        n = len(self._avail)
        if n >= self._avail.maxlen:  # type: ignore[operator]
            miss = sum(1 for c in self._avail if c == 1)
            if miss >= self.missing_frac * n:
                self._warn("dropout", f"fault: dropped values ({miss} of the last {n} frames without attitude); "
                                      "the image estimate is used where they are missing")

    def compare(self, t: float, t_ref: float, epoch: int, r_img: NDArray[np.float64],
                r_imu: NDArray[np.float64]) -> bool:
        """Record one textured frame; True when the two agree. May declare a fault."""
        e = np.asarray(r_img, float) - np.asarray(r_imu, float)
        if epoch != self._o_epoch:
            self._o, self._o_epoch = np.zeros(3), epoch
        d = float(np.linalg.norm(self.W * (e - self._o)))
        agree = d <= self.gate_px
        if agree:
            self._o += 0.1 * (e - self._o)
        age = t - t_ref
        if age >= 1.0 and float(np.linalg.norm(self._o)) > self.max_drift * age:
            agree = False
        self.n_compared += 1
        self._samples.append((t, t_ref, epoch, np.asarray(r_img, float), np.asarray(r_imu, float)))
        self._recent.append(not agree)
        if agree:
            self.n_agree += 1
        if self.state == "unverified" and self.n_agree >= self.verify_frames and sum(self._recent) == 0:
            self.state = "verified"
        if self.state != "fault" and sum(self._recent) >= self.fault_frames:
            self.state = "fault"
            self._n_at_fault = len(self._samples)
        if self.state == "fault" and not self.fault and (
                len(self._samples) >= self.diagnose_samples or len(self._samples) == self.keep):
            self._declare()
        elif (self.state == "verified" and "mount" not in self._reported and self.n_compared % self.mount_every == 0
              and len(self._samples) >= self.diagnose_samples):
            self._check_mount()
        return agree

    def _check_mount(self) -> None:
        s = list(self._samples)
        t, ep = np.array([x[0] for x in s]), np.array([x[2] for x in s], dtype=np.int64)
        ri, rm = np.array([x[3] for x in s]), np.array([x[4] for x in s])
        ang, chi2, motion = mount_rotation(t, ep, ri, rm, self.W)
        if motion < self.mount_motion_px:
            return   # the image estimate's own errors on motion this small look like a large rotation
        self.mount_deg, self.mount_significance = ang, chi2
        if self.mount_warn_deg <= ang <= 20.0 and chi2 >= self.mount_chi2:
            self._warn("mount", f"mounting (boresight) error of about {ang:.1f} deg (the IMU agrees within the gate "
                                "and stays in use); see `saa calibrate-imu`")


    def _declare(self) -> None:
        s = list(self._samples)
        t, tr, ep = (np.array([x[i] for x in s]) for i in range(3))
        ri, rm = np.array([x[3] for x in s]), np.array([x[4] for x in s])
        name, self.residuals = diagnose(t, tr, ep.astype(np.int64), ri, rm, self.f_px)
        rep = sum(1 for c in self._avail if c == 2)
        if rep >= max(3, 0.5 * sum(self._recent)):  # the disagreement comes with a stuck record
            name = f"frozen values ({rep} of the last {len(self._avail)} frames repeat the previous attitude)"
        if not name:
            name = f"disagrees with the image (RMS {self.residuals['none']:.1f} px, cause not identified)"
        self.fault = name
        self._warn("fault", f"fault: {name}; using the image estimate (see `saa calibrate-imu`)")

    def summary(self) -> dict[str, Any]:
        """State, fault and counts (for run reports)."""
        return {"state": self.state, "fault": self.fault, "compared": self.n_compared, "agreed": self.n_agree,
                "residuals_px": dict(self.residuals), "mount_deg": round(self.mount_deg, 3)}
