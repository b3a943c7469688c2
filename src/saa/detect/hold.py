r"""Hold a high-contrast confirmed target on its blob when the temporal filter drops it (flight core).

The clutter front end (:mod:`saa.enhance.clutter`) treats anything that reaches beyond its
resolved-object levels (about 33 px) as structure, so a closing aircraft is gated out a few
seconds before closest approach (``saa demo``: from 41 px, 263 m and 5.3 s to go), just when
the avoidance needs it most. Such a target is not a dim-target problem: it stands tens of grey
levels off the sky. So, for every confirmed track measured on the previous frame with contrast
``A_prev >= min_contrast_grey`` (or already eligible on the frame before) that no detection of
this frame claims (none within ``g = gate_px`` of the prediction), the target is measured at

.. math::

    \hat p = \arg\max_{\lVert p - p_{pred} \rVert_\infty \le g}
              \lvert \bar I_{3 \times 3}(p) - \operatorname{med}_W I \rvert ,
    \qquad p_{pred} = p_k + v,\ v = p_k - p_{k-1}\ (0 \text{ if } \lVert v \rVert < 2),

the densest part of the silhouette (the 3x3 mean peaks on the fuselage; ``W`` the search
window; slow targets are not extrapolated), and kept when its contrast
(:func:`saa.detect.photometry.blob_photometry`) is ``A >= max(f A_prev, A_min / 2)``,
``f = keep_fraction``. The position reported is the contrast-weighted centroid of the
silhouette's core, the 8-connected pixels of contrast ``c >= k A`` (``k = core_fraction``) that
touch ``\hat p`` (:func:`saa.detect.photometry.core_centroid`; ``\hat p`` itself when the core
reaches its window's edge or the centroid leaves the gate). The chain breaks on the first frame
the test fails, so a target that leaves the image, enters a cloud or fades is not held; dim
targets are never held, so the hold adds nothing on target-free skies. Held detections carry
``branch = HELD_BRANCH`` and the detector threshold as their score.

This is the usual hand-over from detection to tracking of a resolved target (measure the blob
the track predicts rather than search the image for it; Blackman & Popoli, "Design and Analysis
of Modern Tracking Systems", 1999, ch. 6 on extended targets and gated measurement).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .photometry import blob_photometry, core_centroid
from ..core.types import Detections, Track, Transform
from ..core.validate import check_range

__all__ = ["HELD_BRANCH", "HoldConfig", "ResolvedHold"]

#: ``Detections.branch`` of a detection made by :class:`ResolvedHold`.
HELD_BRANCH = -1


@dataclass(frozen=True)
class HoldConfig:
    """Settings of :class:`ResolvedHold` (module docstring).

    Attributes
    ----------
    min_contrast_grey : float
        ``A_min``: only tracks measured at least this contrast on the previous frame are
        held (grey levels; 0 switches the hold off). An SNR-4 point target is 5-15 grey
        levels on this sensor model; a resolved aircraft 20-70.
    keep_fraction : float
        ``f``: the blob is kept while its contrast is at least this fraction of the last.
    gate_px : float
        ``g``: largest distance of the blob's centroid from the predicted position (px).
    core_fraction : float
        ``k``: the reported position is the contrast-weighted centroid of the silhouette's
        core, the pixels of contrast ``>= k A`` connected to the anchor (module docstring).
    """

    min_contrast_grey: float = 20.0
    keep_fraction: float = 0.5
    gate_px: float = 8.0
    core_fraction: float = 0.7

    def __post_init__(self) -> None:
        check_range("min_contrast_grey", self.min_contrast_grey, 0.0, 255.0)
        check_range("keep_fraction", self.keep_fraction, 0.0, 1.0)
        check_range("gate_px", self.gate_px, 0.5, 200.0)
        check_range("core_fraction", self.core_fraction, 0.0, 1.0, lo_open=True)

    @property
    def enabled(self) -> bool:
        return self.min_contrast_grey > 0


class ResolvedHold:
    """Stage object: ``step(image, transform, detections, threshold) -> detections`` before the
    tracker, ``update(tracks)`` after it (module docstring)."""

    def __init__(self, cfg: HoldConfig | None = None) -> None:
        self.cfg = cfg or HoldConfig()
        self.reset()

    def reset(self) -> None:
        # track id -> (position raw px, previous position raw px or None, contrast)
        self._held: dict[int, tuple[np.ndarray, np.ndarray | None, float]] = {}

    def step(self, image: np.ndarray, transform: Transform, detections: Detections,
             score: float) -> Detections:
        """This frame's detections (raw-frame pixels) plus the held blobs of unclaimed tracks."""
        c = self.cfg
        if not c.enabled or not self._held:
            return detections
        det = np.asarray(detections.xy, dtype=float).reshape(-1, 2)
        xy_new, amp_new, size_new = [], [], []
        for xy, prev, amp in self._held.values():
            v = np.zeros(2) if prev is None else xy - prev
            pred = xy + v if np.hypot(*v) >= 2.0 else xy  # slow: the estimate's jitter dominates
            # claimed: a detection within the gate of the prediction (or, for a fast target,
            # within twice its last step, anywhere between the last position and the prediction)
            if len(det) and np.min(np.hypot(*(det - pred).T)) <= max(c.gate_px, 2.0 * np.hypot(*v)):
                continue                                # the filter has it: nothing to hold
            p_ref = transform.to_ref(pred[None])
            if not np.all(np.isfinite(p_ref)):
                continue
            q = _extremum(image, p_ref[0], c.gate_px)[None]
            a, s = blob_photometry(image, q)
            if not (np.isfinite(a[0]) and a[0] >= max(c.keep_fraction * amp, 0.5 * c.min_contrast_grey)):
                continue
            m = core_centroid(image, q, fraction=c.core_fraction)
            if float(np.hypot(*(m[0] - p_ref[0]))) > c.gate_px:
                m = q                                # centroid out of the gate: keep the anchor
            xy_new.append(transform.to_raw(m)[0])
            amp_new.append(float(a[0]))
            size_new.append(float(s[0]))
        if not xy_new:
            return detections
        n = len(xy_new)
        return Detections(
            np.vstack([det, np.asarray(xy_new)]),
            np.concatenate([detections.score, np.full(n, float(score))]),
            detections.statistic,
            np.concatenate([detections.branch, np.full(n, HELD_BRANCH, np.int64)]),
            np.concatenate([detections.amplitude, amp_new]),
            np.concatenate([detections.size_px, size_new]),
        )

    def update(self, tracks: list[Track]) -> None:
        """Remember the confirmed tracks measured on this frame with enough contrast."""
        c = self.cfg
        held: dict[int, tuple[np.ndarray, np.ndarray | None, float]] = {}
        for t in tracks:
            # measured on this frame (a hit: status "confirmed"), bright enough or already held
            if t.status != "confirmed" or not np.isfinite(t.amplitude):
                continue
            if t.amplitude < c.min_contrast_grey and t.track_id not in self._held:
                continue
            last = self._held.get(t.track_id)
            held[t.track_id] = (np.asarray(t.xy, dtype=float).copy(), None if last is None else last[0],
                                float(t.amplitude))
        self._held = held


def _extremum(image: np.ndarray, p: np.ndarray, radius: float) -> np.ndarray:
    """The pixel (x, y) within ``radius`` of ``p`` whose 3x3 mean deviates most from the
    window's median (either polarity); ``p`` itself when the window leaves the image."""
    h, w = image.shape
    g = int(np.ceil(radius))
    x0, y0 = int(round(float(p[0]))), int(round(float(p[1])))
    if not (g <= x0 < w - g and g <= y0 < h - g):
        return np.asarray(p, dtype=float)
    win = image[y0 - g:y0 + g + 1, x0 - g:x0 + g + 1].astype(np.float32)
    dev = np.abs(cv2.blur(win, (3, 3)) - np.float32(np.median(win)))
    iy, ix = np.unravel_index(int(np.argmax(dev)), dev.shape)
    return np.array([x0 - g + ix, y0 - g + iy], dtype=float)

