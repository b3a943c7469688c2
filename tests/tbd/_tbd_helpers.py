"""Plain-loop reference implementations of the chapter's TBD equations (tests only)."""

from __future__ import annotations

import math

import numpy as np

from saa.tbd.measurement import robust_scale


def loop_b(Y: np.ndarray, *, snr: float = 3.0, clip: float = 40.0, llr_max: float = 9.0,
           stride_px: int = 4, sigma_floor: float = 0.5) -> np.ndarray:
    """b = exp(min(max(mu (Y - m) / sigma - mu^2 / 2, -clip), llr_max)), pixel by pixel,
    with sigma = max(robust scale, sigma_floor)."""
    m, s = robust_scale(Y, stride_px=stride_px)
    s = max(s, sigma_floor)
    H, W = Y.shape
    b = np.empty((H, W))
    for i in range(H):
        for j in range(W):
            e = snr * (float(Y[i, j]) - m) / s - 0.5 * snr * snr
            b[i, j] = math.exp(min(max(e, -clip), min(clip, llr_max)))
    return b


def loop_predict(alpha: np.ndarray, T: np.ndarray, eps: float, uniform: float | None = None) -> np.ndarray:
    """abar(i,j) = (1-eps) sum_{a,b} T(a,b) alpha(i-a, j-b) + eps u, alpha = 0 outside;
    ``u = uniform``, or ``1/(HW)`` (the whole image's uniform belief)."""
    H, W = alpha.shape
    h = T.shape[0] // 2
    out = np.zeros((H, W))
    for i in range(H):
        for j in range(W):
            s = 0.0
            for a in range(-h, h + 1):
                for b in range(-h, h + 1):
                    ii, jj = i - a, j - b
                    if 0 <= ii < H and 0 <= jj < W:
                        s += T[a + h, b + h] * alpha[ii, jj]
            out[i, j] = (1.0 - eps) * s + eps * (1.0 / (H * W) if uniform is None else uniform)
    return out


class LoopHMM:
    """Algorithm 10.1 with plain loops (float64)."""

    def __init__(self, shape, T, *, eps=1e-3, beta=0.9, snr=3.0):
        self.T, self.eps, self.beta, self.snr = np.asarray(T, float), eps, beta, snr
        H, W = shape
        self.alpha = np.full((H, W), 1.0 / (H * W))
        self.gamma = 0.0

    def step(self, Y):
        abar = loop_predict(self.alpha, self.T, self.eps)
        u = loop_b(Y, snr=self.snr) * abar
        N = float(u.sum())
        self.alpha = u / N
        self.gamma = self.beta * self.gamma + (1 - self.beta) * math.log(N)
        return self.gamma, self.alpha, math.log(N)


def moving_dot_frames(shape, n, *, start_xy, velocity_xy, amplitude, sigma, rng):
    """Morphology-like frames: |N(0, sigma)| noise plus a bright dot moving at constant velocity."""
    H, W = shape
    frames, truth = [], []
    for k in range(n):
        Y = np.abs(rng.normal(0.0, sigma, (H, W))).astype(np.float32)
        x = start_xy[0] + velocity_xy[0] * k
        y = start_xy[1] + velocity_xy[1] * k
        xi, yi = int(round(x)), int(round(y))
        if amplitude and 0 <= xi < W and 0 <= yi < H:
            Y[yi, xi] += amplitude
        frames.append(Y)
        truth.append((xi, yi))
    return frames, truth
