"""Declaration persistence: a new point is declared once it has been seen in place on k of n frames.

On real footage a good share of the false declarations last one frame (a codec speck, a
leaf, a glint that passes every image test once), while a target's declarations run for
tens of frames with gaps of one or two (``docs/evaluation.md``). A point that is *new* (no
declared object near it) is therefore declared only when it has been a sighting on at least
``k`` of the last ``n`` frames, this one included, within ``R`` px; from then on it is an
*object*, declared on every frame it is sighted again within ``R`` px of its last position,
with gaps of at most ``g`` frames, without waiting again. A target that flickers thus pays
``k - 1`` frames once, not on every return.

Formally, with sightings ``S_t`` (the points the gate passes on frame ``t``) and objects
``O`` (position ``o``, last frame ``t_o``), at frame ``t`` for each ``p in S_t``, best first:

* objects with ``t - t_o > g`` are dropped;
* if ``min_o |p - o| <= R``: ``p`` is declared and that nearest object moves to ``p``,
  ``t_o = t``;
* else if ``1 + #{s in t-n+1 .. t-1 : min_{q in S_s} |p - q| <= R} >= k``: ``p`` is declared
  and becomes an object;
* else ``p`` is not declared (it stays a sighting for the frames after).

``k = 1`` declares every sighting (off).

:class:`saa.pipeline.pipeline.Pipeline` applies the rule to every frame's declarations (after the
declaration gate, when it is on), with ``detect.confirm_*`` of
:class:`saa.detect.detector.DetectorConfig`: 2 of 3 frames, 12 px, gaps up to 15 frames, on every
chain (the false declarations beside a simulated target are single frames too, ``docs/clutter.md``).

Positions are in one image frame: when the
stabiliser re-bases its reference, :meth:`Persistence.shift` maps the sightings and objects
into the new one (a panning camera re-bases often, and forgetting would make every target
confirm again).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.types import affine_points
from ..core.validate import check_range

__all__ = ["Persistence"]


class Persistence:
    """k-of-n confirmation of new points, with hysteresis for confirmed objects (module docstring).

    Parameters
    ----------
    frames : int
        ``k``: least frames with a sighting in place, this one included (1: off).
    window_frames : int
        ``n``: the frames looked at, this one included (``>= k``).
    radius_px : float
        ``R``: largest distance between sightings of one point, and of an object's steps (px).
    gap_frames : int
        ``g``: most frames an object may go unseen and still be continued.

    Examples
    --------
    >>> p = Persistence(2, 3, 5.0, 5)
    >>> [p.step([[10, 10]]).tolist() for _ in range(3)]
    [[False], [True], [True]]
    >>> p.step(np.empty((0, 2))).tolist(), p.step([[12, 11], [90, 90]]).tolist()
    ([], [True, False])
    """

    def __init__(self, frames: int, window_frames: int, radius_px: float, gap_frames: int) -> None:
        check_range("confirm_frames", frames, 1, 1000, integer=True)
        check_range("confirm_window_frames", window_frames, frames, 1000, integer=True)
        check_range("confirm_px", radius_px, 0, 10_000)
        check_range("confirm_gap_frames", gap_frames, 0, 100_000, integer=True)
        self.k, self.n, self.r2, self.gap = int(frames), int(window_frames), float(radius_px) ** 2, int(gap_frames)
        self._history: deque[NDArray[np.float64]] = deque(maxlen=max(self.n - 1, 1))   # n - 1 frames
        self._objects = np.empty((0, 3))            # x, y, last frame
        self._frame = 0

    def reset(self) -> None:
        """Forget the sightings and objects (new image coordinates)."""
        self._history.clear()
        self._objects = np.empty((0, 3))

    def shift(self, matrix_2x3: ArrayLike) -> None:
        """Map the sightings and objects by the affine map old-reference -> new-reference px."""
        self._history = deque((affine_points(matrix_2x3, q) for q in self._history), maxlen=self._history.maxlen)
        if len(self._objects):
            self._objects = np.column_stack([affine_points(matrix_2x3, self._objects[:, :2]), self._objects[:, 2]])

    def step(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """The declared flags of this frame's sightings ``xy`` ``(m, 2)``, given best first."""
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        self._frame += 1
        if self.k == 1:
            return np.ones(len(pts), bool)
        f = self._frame
        obj = self._objects[f - self._objects[:, 2] <= self.gap] if len(self._objects) else self._objects
        ok = np.zeros(len(pts), bool)
        for i, p in enumerate(pts):
            if len(obj):
                d2 = ((obj[:, :2] - p) ** 2).sum(axis=1)
                j = int(np.argmin(d2))
                if d2[j] <= self.r2:
                    obj[j] = (p[0], p[1], f)
                    ok[i] = True
                    continue
            # the history holds the n - 1 frames before this one (k >= 2, so n >= 2)
            seen = 1 + sum(bool(len(q)) and bool((((q - p) ** 2).sum(axis=1) <= self.r2).any())
                           for q in self._history)
            if seen >= self.k:
                ok[i] = True
                obj = np.vstack([obj, (p[0], p[1], f)])
        self._objects = obj
        self._history.append(pts.copy())
        return ok
