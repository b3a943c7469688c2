"""HMM track-before-detect filter (chapter Algorithm 10.1).

One hidden state per pixel ``(i, j)`` of an ``H x W`` image; the target moves
by the transition patch ``T(a, b)`` (:mod:`saa.tbd.base`) and, with the small
probability ``eps`` (``TBDConfig.mixing``), jumps to a uniformly random pixel.

Equations implemented (alpha: normalised belief, b_k: measurement
likelihood ratio of :mod:`saa.tbd.measurement`)::

    0.  alpha_0(i, j) = 1 / (H W),   gamma_0 = 0
    1.  prediction   abar_k(i, j) = (1 - eps) sum_{a,b} T(a, b) alpha_{k-1}(i - a, j - b)
                                    + eps / (H W)          (alpha = 0 outside the image)
    2a. update       u_k(i, j)   = b_k(i, j) abar_k(i, j)
    2b. normaliser   N_k         = sum_{i,j} u_k(i, j)
                     alpha_k     = u_k / N_k
    3.  statistic    gamma_k     = beta gamma_{k-1} + (1 - beta) ln N_k

Sign of ln N_k: because ``b`` is the ratio p(Y | target at (i,j)) / p(Y | no
target), ``N_k = sum_ij b_k(i,j) P(x_k = (i,j) | Y_1..Y_{k-1})`` is the one-step
*predictive likelihood ratio* p(Y_k | Y_{1:k-1}, target) / p(Y_k | noise). It is
about 1 (ln N_k about 0) on target-free frames and grows when the belief has
locked onto a persistent bright pixel, so gamma_k rises when a target is
present. (The chapter's N_k may denote the reciprocal; we use the sum.)

Numerics: the belief is normalised every step; ``eps > 0`` keeps every
``abar`` >= eps / (H W) and ``b`` is clipped to [e^-40, e^40], so ``u`` never
underflows to zero nor overflows in float32, over any number of frames.

Implementation: the patch is separable, so the prediction is one
``cv2.sepFilter2D`` (correlation with the flipped 1-D kernels); the previous
step's ``1 / N_{k-1}`` and ``(1 - eps)`` are folded into the horizontal
kernel and ``eps / (H W)`` is the filter's ``delta``, so the belief is kept
unnormalised (``u``) and normalisation costs nothing.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from .base import TBDConfig, TBDFilter, TBDOutput, check_frame, check_shape, gaussian_kernel, warp_state
from ._buffers import aligned_empty
from .measurement import Measurement

__all__ = ["HMMFilter"]


class _Branch:
    """One HMM recursion with a separable patch ``T(a, b) = k_v(a) k_h(b)``.

    State: the unnormalised belief ``u`` of the last step and its sum ``N``.
    """

    def __init__(self, shape: tuple[int, int], kv: NDArray, kh: NDArray,
                 *, mixing: float, beta: float) -> None:
        self.shape = shape
        # correlation with the flipped kernels = convolution with T
        self._kv = np.ascontiguousarray(np.asarray(kv, np.float64)[::-1], dtype=np.float32)
        self._kh64 = np.ascontiguousarray(np.asarray(kh, np.float64)[::-1])
        self.mixing = float(mixing)
        self.beta = float(beta)
        self._n = shape[0] * shape[1]
        self._spare = aligned_empty(shape)
        self.u = aligned_empty(shape)
        self.reset()

    def reset(self) -> None:
        self.u[...] = 1.0 / self._n
        self.N = 1.0
        self.gamma = 0.0
        self.log_norm = float("nan")

    def step(self, b: NDArray[np.float32]) -> None:
        """One predict-update-normalise step with likelihood ratio ``b``."""
        kh = (self._kh64 * ((1.0 - self.mixing) / self.N)).astype(np.float32)
        out = self._spare
        cv2.sepFilter2D(self.u, cv2.CV_32F, kh, self._kv, dst=out,
                        delta=self.mixing / self._n, borderType=cv2.BORDER_CONSTANT)
        cv2.multiply(out, b, dst=out)
        N = cv2.sumElems(out)[0]
        if not (N > 0.0 and math.isfinite(N)):
            raise ValueError("Y gives a non-finite likelihood (does it contain NaN or inf?)")
        self._spare, self.u = self.u, out
        self.N = N
        self.log_norm = math.log(N)
        self.gamma = self.beta * self.gamma + (1.0 - self.beta) * self.log_norm

    def posterior(self) -> NDArray[np.float32]:
        """The normalised belief ``alpha_k = u_k / N_k`` (a new array)."""
        return cv2.multiply(self.u, 1.0 / self.N)

    def argmax_xy(self) -> tuple[float, float]:
        _, _, _, loc = cv2.minMaxLoc(self.u)
        return float(loc[0]), float(loc[1])

    def shift(self, matrix_2x3: NDArray) -> None:
        """Warp the belief (bilinear) and renormalise it to sum 1.

        Mass pushed out of the image is lost and the rest scaled up; a belief
        pushed out entirely restarts uniform. gamma is kept.
        """
        w = warp_state(self.u, matrix_2x3)
        s = cv2.sumElems(w)[0]
        if s <= 0.0 or not math.isfinite(s):
            w[...] = 1.0 / self._n
        else:
            cv2.multiply(w, 1.0 / s, dst=w)
        self.u[...] = w
        self.N = 1.0


class HMMFilter(TBDFilter):
    """Single HMM filter with a symmetric patch (Algorithm 10.1); see module docstring.

    Parameters
    ----------
    cfg : TBDConfig
        ``beta``, ``patch_px``, ``spread_px``, ``mixing`` and ``measurement`` are used.
    shape : (H, W)
        Image shape the filter runs on.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> f = HMMFilter(TBDConfig(filter="hmm"), (12, 16))
    >>> for k in range(10):
    ...     Y = rng.random((12, 16), dtype=np.float32); Y[5, 7] += 1.5
    ...     out = f.step(Y)
    >>> out.location_xy, out.statistic > 0
    ((7.0, 5.0), True)
    """

    def __init__(self, cfg: TBDConfig | None = None, shape: tuple[int, int] = (768, 1024)) -> None:
        self.cfg = cfg or TBDConfig(filter="hmm")
        self.shape = check_shape(shape)
        k = gaussian_kernel(self.cfg.patch_px, 0.0, self.cfg.spread_px)
        self._branch = _Branch(self.shape, k, k, mixing=self.cfg.mixing, beta=self.cfg.beta)
        self._meas = Measurement(self.cfg.measurement)

    @property
    def patch(self) -> NDArray[np.float64]:
        """The transition patch ``T(a, b)``, rows a = -h..h (down), columns b (right)."""
        k = gaussian_kernel(self.cfg.patch_px, 0.0, self.cfg.spread_px)
        return np.outer(k, k)

    def reset(self) -> None:
        self._branch.reset()

    def shift(self, matrix_2x3: NDArray) -> None:
        self._branch.shift(matrix_2x3)

    def step(self, Y: NDArray) -> TBDOutput:
        Y = check_frame(Y, self.shape)
        br = self._branch
        br.step(self._meas(Y))
        return TBDOutput(br.gamma, br.posterior(), br.argmax_xy(), 0, br.log_norm)
