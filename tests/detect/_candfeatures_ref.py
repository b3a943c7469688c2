"""The candidate features written out candidate by candidate, from their definitions
(``saa.detect.candfeatures`` docstring): the slow, obvious reference of
:func:`saa.detect.candfeatures.features`."""

from __future__ import annotations

import numpy as np

from saa.detect.candfeatures import FEATURES, LAGS, MATCH_LAG, PATCH, R_IN, RAYS, RINGS, SEARCH

H = PATCH // 2


def _plane_residual(P: np.ndarray) -> tuple[np.ndarray, float]:
    """``(r, a0)``: the patch minus the least-squares plane through its border ring."""
    pts = [(i, j) for i in range(PATCH) for j in range(PATCH) if max(abs(i - H), abs(j - H)) >= H - 3]
    D = np.array([[1.0, j - H, i - H] for i, j in pts])
    a = np.linalg.lstsq(D, np.array([P[i, j] for i, j in pts]), rcond=None)[0]
    ii, jj = np.mgrid[0:PATCH, 0:PATCH]
    return P - (a[0] + a[1] * (jj - H) + a[2] * (ii - H)), float(a[0])


def _ring(a: np.ndarray) -> np.ndarray:
    return np.array([a[i, j] for i in range(PATCH) for j in range(PATCH) if max(abs(i - H), abs(j - H)) >= H - 3])


def reference(stack: np.ndarray, score: np.ndarray, statistic: float) -> np.ndarray:
    """The ``(N, len(FEATURES))`` features, one candidate and one pixel at a time."""
    out = np.full((len(stack), len(FEATURES)), -1.0)
    for n in range(len(stack)):
        f: dict[str, float] = {}
        r, a0 = _plane_residual(stack[n, 0].astype(float))
        rr = _ring(r)
        sigma = 1.4826 * np.median(np.abs(rr - np.median(rr)))
        s = 1.0 if r[H - 2:H + 3, H - 2:H + 3].mean() >= 0 else -1.0
        c = s * r
        A = max(c[H - 2:H + 3, H - 2:H + 3].max(), 1.0)
        rad = np.hypot(*(np.mgrid[0:PATCH, 0:PATCH] - H))
        f["logA"] = np.log1p(A)
        f["snr"] = min(A / max(sigma, 0.25), 200.0)
        f["ring_excess"] = min(np.abs(rr).max() / A, 20.0)
        f["reach"] = max([rad[i, j] for i in range(PATCH) for j in range(PATCH) if c[i, j] >= A / 4] + [0.0]) / H
        f["area12"] = sum(1 for i in range(PATCH) for j in range(PATCH) if c[i, j] >= A / 4 and rad[i, j] <= R_IN)
        gy, gx = np.gradient(c)                         # central differences inside the patch
        f["steepness"] = np.hypot(gx, gy)[H - 4:H + 5, H - 4:H + 5].max() / A
        levels = []
        for k in range(RAYS):
            t = 2 * np.pi * k / RAYS
            samples = []
            for rd in range(R_IN, H):
                vals = []
                for off in (-1, 0, 1):
                    x = int(np.rint(np.cos(t) * rd - np.sin(t) * off)) + H
                    y = int(np.rint(np.sin(t) * rd + np.cos(t) * off)) + H
                    vals.append(abs(c[min(max(y, 0), PATCH - 1), min(max(x, 0), PATCH - 1)]))
                samples.append(max(vals))
            levels.append(np.percentile(samples, 10))
        f["line"] = max(levels) / A
        f["log_score"] = np.log(score[n])
        f["score_rel"] = score[n] / score.max()
        f["rank"] = n
        f["log_stat"] = np.log1p(max(statistic, 0.0))
        for i, (lo, hi) in enumerate(zip(RINGS[:-1], RINGS[1:])):
            f[f"ring{i}"] = c[(rad >= lo) & (rad < hi)].mean() / A
        f["frac_pos"] = (c >= A / 2).mean()
        f["frac_neg"] = (c <= -A / 2).mean()
        ys, xs = np.nonzero(c >= A / 2)
        cov = np.cov(np.stack([xs, ys]).astype(float), bias=True) if len(xs) > 1 else np.zeros((2, 2))
        l2, l1 = np.linalg.eigvalsh(cov)
        f["elongation"] = np.sqrt((l1 + 0.25) / (max(l2, 0.0) + 0.25))
        f["polarity"] = s
        f["sky_level"] = a0 / 255.0
        f["sky_noise"] = sigma / 255.0
        for k, lag in enumerate(LAGS):
            old = stack[n, 1 + k]
            if not old.any():
                continue                                 # no history: -1
            co = s * _plane_residual(old.astype(float))[0]
            f[f"centre_lag{lag}"] = co[H - 2:H + 3, H - 2:H + 3].max() / A
            f[f"diff_lag{lag}"] = np.abs(c - co)[H - 4:H + 5, H - 4:H + 5].max() / A
            if lag == MATCH_LAG:                         # the old contrast's first largest 3 x 3 sum within +-SEARCH
                best, by, bx = -np.inf, 0, 0
                for dy in range(-SEARCH, SEARCH + 1):
                    for dx in range(-SEARCH, SEARCH + 1):
                        v = co[H + dy - 1:H + dy + 2, H + dx - 1:H + dx + 2].sum()     # its 3 x 3 sum
                        if v > best:
                            best, by, bx = v, dy, dx
                f[f"shift_lag{lag}"] = np.hypot(bx, by)
                t = c[H - 4:H + 5, H - 4:H + 5].ravel()
                w = co[H + by - 4:H + by + 5, H + bx - 4:H + bx + 5].ravel()
                t, w = t - t.mean(), w - w.mean()
                den = np.sqrt((t * t).sum() * (w * w).sum())
                f[f"ncc_lag{lag}"] = (t * w).sum() / den if den > 0 else 0.0
        for name, v in f.items():
            out[n, FEATURES.index(name)] = v
    return out
