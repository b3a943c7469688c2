"""Ad-hoc Viterbi track-before-detect filter (chapter Algorithm 10.2).

Four branches r in (right, left, down, up) (:data:`saa.tbd.base.DIRECTIONS`,
unit motion d_r), each allowing the target to stay or to move forward by at
most ``R`` (``viterbi_reach_px``) pixels inside a 90-degree cone about d_r::

    P_r = {(a, b) : 0 <= along <= R,  |across| <= along}        (moves a down, b right)
    along = (a, b) . d_r,   across = (a, b) x d_r

For R = 1 the "right" branch allows (0, 0), (-1, 1), (0, 1), (1, 1): its
target stays or steps one column right, the compass-direction branches of
Barniv and of Gandhi et al.

Equations implemented (Y_k: morphology output)::

    z_k(i, j)   = Y_k(i, j) / sigma_k        (sigma_k: the frame's robust noise scale,
                                              :func:`saa.tbd.measurement.robust_scale`)
    0.  F_0^r(i, j) = 0
    2a. F_k^r(i, j) = beta max_{(a,b) in P_r} F_{k-1}^r(i - a, j - b) + (1 - beta) z_k(i, j)
                      (predecessors outside the image are ignored)
    2b. F_k(i, j)   = max_r F_k^r(i, j)
    3.  gamma_k     = max_{i,j} F_k(i, j)

with beta = 0.75 (chapter). The chapter uses the raw grey level Y_k; dividing
by sigma_k makes the statistic, and so its threshold, independent of the
camera's noise level (in units of noise standard deviations). There is no
probabilistic normaliser (``log_norm`` is NaN).

The max over the allowed predecessors is a grey dilation of F with the
branch's footprint (``cv2.dilate`` with the reflected cone and an off-centre
anchor).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from .base import DIRECTIONS, TBDConfig, TBDFilter, TBDOutput, check_frame, check_shape, warp_state
from .measurement import robust_scale

__all__ = ["ViterbiFilter", "predecessor_offsets"]


def predecessor_offsets(direction: tuple[int, int], reach_px: int = 1) -> list[tuple[int, int]]:
    """Allowed moves ``(a, b)`` (a down, b right) of the branch with unit motion ``direction``.

    Examples
    --------
    >>> sorted(predecessor_offsets((0, 1)))
    [(-1, 1), (0, 0), (0, 1), (1, 1)]
    """
    dy, dx = direction
    R = reach_px
    out = []
    for a in range(-R, R + 1):
        for b in range(-R, R + 1):
            along = a * dy + b * dx
            across = a * dx - b * dy
            if 0 <= along <= R and abs(across) <= along:
                out.append((a, b))
    return out


def _footprint(direction: tuple[int, int], R: int) -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """Kernel and anchor so that ``cv2.dilate`` gives max over predecessors.

    ``cv2.dilate`` computes ``dst(i, j) = max_{K(u,v)} src(i + u - ay, j + v - ax)``;
    we need ``src(i - a, j - b)`` for every allowed (a, b).
    """
    offs = predecessor_offsets(direction, R)
    us = [-a for a, _ in offs]
    vs = [-b for _, b in offs]
    u0, v0 = min(us), min(vs)
    kernel = np.zeros((max(us) - u0 + 1, max(vs) - v0 + 1), np.uint8)
    for u, v in zip(us, vs):
        kernel[u - u0, v - v0] = 1
    return kernel, (-v0, -u0)  # anchor is (x, y)


class ViterbiFilter(TBDFilter):
    """Four-branch ad-hoc Viterbi filter (Algorithm 10.2); see module docstring.

    Examples
    --------
    >>> f = ViterbiFilter(TBDConfig(filter="viterbi"), (12, 16))
    >>> rng = np.random.default_rng(0)
    >>> for k in range(8):
    ...     Y = rng.random((12, 16), dtype=np.float32); Y[5, 2 + k] += 3.0   # moving right
    ...     out = f.step(Y)
    >>> out.location_xy, out.branch
    ((9.0, 5.0), 0)
    """

    def __init__(self, cfg: TBDConfig | None = None, shape: tuple[int, int] = (768, 1024)) -> None:
        self.cfg = cfg or TBDConfig(filter="viterbi")
        self.shape = check_shape(shape)
        self.beta = float(self.cfg.viterbi_beta)
        self._fp = [_footprint(d, self.cfg.viterbi_reach_px) for _, d in DIRECTIONS]
        self._F = [np.zeros(self.shape, np.float32) for _ in DIRECTIONS]
        self._tmp = np.empty(self.shape, np.float32)
        self._z = np.empty(self.shape, np.float32)

    def reset(self) -> None:
        for F in self._F:
            F[...] = 0.0

    def shift(self, matrix_2x3: NDArray) -> None:
        for F in self._F:
            F[...] = warp_state(F, matrix_2x3)

    def step(self, Y: NDArray) -> TBDOutput:
        Y = check_frame(Y, self.shape)
        if not np.isfinite(cv2.sumElems(Y)[0]):
            raise ValueError("Y contains NaN or inf")
        c = self.cfg.measurement
        _, sigma = robust_scale(Y, stride_px=c.stride_px, clip_sigma=c.clip_sigma)
        z = cv2.multiply(Y, (1.0 - self.beta) / sigma, dst=self._z)
        tmp = self._tmp
        for F, (kernel, anchor) in zip(self._F, self._fp):
            # default border value of cv2.dilate: pixels outside are ignored
            cv2.dilate(F, kernel, dst=tmp, anchor=anchor, borderType=cv2.BORDER_CONSTANT)
            cv2.scaleAdd(tmp, self.beta, z, dst=F)
        comb = self._F[0].copy()
        for F in self._F[1:]:
            cv2.max(comb, F, dst=comb)
        _, gamma, _, loc = cv2.minMaxLoc(comb)
        x, y = loc
        branch = int(np.argmax([F[y, x] for F in self._F]))
        return TBDOutput(float(gamma), comb, (float(x), float(y)), branch, float("nan"))
