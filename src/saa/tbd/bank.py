"""HMM filter bank track-before-detect (chapter Algorithm 10.3).

Four HMM filters (branches r in right, left, down, up; :data:`saa.tbd.base.DIRECTIONS`)
run side by side on the same measurement, each with its own directionally
biased 5x5 transition patch ``T_r(a, b) = k_v^r(a) k_h^r(b)``
(:func:`saa.tbd.base.branch_kernels`). With ``b_k`` the likelihood ratio of
:mod:`saa.tbd.measurement`, computed once per frame and shared::

    0.  alpha_0^r = 1 / (H W),  gamma_0^r = 0
    1.  abar_k^r(i, j) = (1 - eps) sum_{a,b} T_r(a, b) alpha_{k-1}^r(i - a, j - b) + eps / (H W)
    2a. u_k^r   = b_k abar_k^r
    2b. N_k^r   = sum_{i,j} u_k^r(i, j),   alpha_k^r = u_k^r / N_k^r
    3.  gamma_k^r = beta gamma_{k-1}^r + (1 - beta) ln N_k^r
        gamma_k   = max_r gamma_k^r                   (the bank's test statistic)

``N_k^r`` is branch r's one-step predictive likelihood ratio (see
:mod:`saa.tbd.hmm`), so ``gamma_k`` rises when a target that moves roughly like
one of the branches is present. The output posterior and location are those
of the branch with the largest ``gamma_k^r``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .base import TBDConfig, TBDFilter, TBDOutput, branch_kernels, check_frame, check_shape
from .hmm import _Branch
from .measurement import Measurement

__all__ = ["HMMFilterBank"]


class HMMFilterBank(TBDFilter):
    """Four-branch HMM filter bank (Algorithm 10.3); see module docstring.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> f = HMMFilterBank(TBDConfig(), (12, 16))
    >>> for k in range(10):
    ...     Y = rng.random((12, 16), dtype=np.float32); Y[6, 2 + k // 2] += 1.5
    ...     out = f.step(Y)
    >>> out.location_xy, out.branch                      # moving right: branch 0
    ((6.0, 6.0), 0)
    """

    def __init__(self, cfg: TBDConfig | None = None, shape: tuple[int, int] = (768, 1024)) -> None:
        self.cfg = cfg or TBDConfig(filter="bank")
        self.shape = check_shape(shape)
        self._branches = [
            _Branch(self.shape, kv, kh, mixing=self.cfg.mixing, beta=self.cfg.beta)
            for kv, kh in branch_kernels(self.cfg)
        ]
        self._meas = Measurement(self.cfg.measurement)

    @property
    def patches(self) -> list[NDArray[np.float64]]:
        """The four transition patches ``T_r(a, b)`` (rows a down, columns b right)."""
        return [np.outer(kv, kh) for kv, kh in branch_kernels(self.cfg)]

    @property
    def gammas(self) -> list[float]:
        """Per-branch statistics gamma_k^r after the last step."""
        return [br.gamma for br in self._branches]

    def reset(self) -> None:
        for br in self._branches:
            br.reset()

    def shift(self, matrix_2x3: NDArray) -> None:
        for br in self._branches:
            br.shift(matrix_2x3)

    def step(self, Y: NDArray) -> TBDOutput:
        Y = check_frame(Y, self.shape)
        b = self._meas(Y)
        # a NaN/inf frame makes every b non-finite, so branch 0 raises before any
        # branch has changed its state
        for br in self._branches:
            br.step(b)
        r = int(np.argmax([br.gamma for br in self._branches]))
        best = self._branches[r]
        return TBDOutput(best.gamma, best.posterior(), best.argmax_xy(), r, best.log_norm)
