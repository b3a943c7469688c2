"""Benchmark of the detection core at 1024x768: morphology, B, the three filters, detection.

Every row has a baseline: the same work done the obvious way with
``scipy.ndimage`` and numpy (float64 where scipy chooses it), timed in the same
run on the same frames. The filter rows include the measurement model B
(``step(Y)`` computes it). The note gives the process CPU time per frame
and the best single call too: on a shared machine the median wall time
includes waiting for a core.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.ndimage as ndi

from . import BenchRow, time_ms
from ..detect.detector import Detector, DetectorConfig
from ..enhance.morphology import bottom_hat, close_minus_open
from ..tbd import TBDConfig, make_filter
from ..tbd.base import DIRECTIONS, branch_kernels, gaussian_kernel
from ..tbd.measurement import Measurement
from ..tbd.viterbi import predecessor_offsets

H, W = 768, 1024
GROUP = "core"


def _frames(n: int = 8, seed: int = 0) -> list[np.ndarray]:
    """uint8 sky: gradient, Gaussian noise sigma 3, a dark 3-sigma dot moving right."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    base = 120.0 + 60.0 * yy / H + 20.0 * xx / W
    out = []
    for k in range(n):
        img = base + rng.normal(0.0, 3.0, (H, W))
        img[400, 500 + k] -= 9.0
        out.append(np.clip(np.round(img), 0, 255).astype(np.uint8))
    return out


# ----------------------------------------------------------------- scipy baselines
def _sp_morph(img: np.ndarray, kind: str) -> np.ndarray:
    x = img.astype(np.float64)
    parts = []
    for size in ((1, 5), (5, 1)):
        c = ndi.grey_closing(x, size=size, mode="nearest")
        if kind == "bh":
            parts.append(c - x)
        else:
            parts.append(c - ndi.grey_opening(x, size=size, mode="nearest"))
    return np.minimum(parts[0], parts[1])


def _sp_b(Y: np.ndarray, mu: float = 3.0) -> tuple[np.ndarray, float]:
    s = Y[::4, ::4].ravel().astype(np.float64)
    m, sd = s.mean(), s.std()
    for _ in range(2):
        keep = s[np.abs(s - m) <= 4 * sd]
        m, sd = keep.mean(), keep.std()
    z = (Y - m) / sd
    return np.exp(np.clip(mu * z - mu * mu / 2, -40, 40)), sd


class _SpHMM:
    def __init__(self, patches: list[np.ndarray], eps: float = 1e-3, beta: float = 0.9) -> None:
        self.T = patches
        self.eps, self.beta = eps, beta
        self.alpha = [np.full((H, W), 1.0 / (H * W)) for _ in patches]
        self.gamma = [0.0] * len(patches)

    def step(self, Y: np.ndarray) -> tuple[float, np.ndarray]:
        b, _ = _sp_b(Y)
        for r, T in enumerate(self.T):
            pred = (1 - self.eps) * ndi.convolve(self.alpha[r], T, mode="constant") \
                + self.eps / (H * W)
            u = b * pred
            N = u.sum()
            self.alpha[r] = u / N
            self.gamma[r] = self.beta * self.gamma[r] + (1 - self.beta) * np.log(N)
        r = int(np.argmax(self.gamma))
        return self.gamma[r], self.alpha[r]


class _SpViterbi:
    def __init__(self, beta: float = 0.75) -> None:
        self.beta = beta
        self.F = [np.zeros((H, W)) for _ in DIRECTIONS]
        self.fp = []
        for _, d in DIRECTIONS:
            fp = np.zeros((3, 3), bool)
            for a, b in predecessor_offsets(d, 1):
                fp[1 + a, 1 + b] = True   # grey_dilation reflects the footprint
            self.fp.append(fp)

    def step(self, Y: np.ndarray) -> tuple[float, np.ndarray]:
        _, s = _sp_b(Y)
        z = Y / s
        for r, fp in enumerate(self.fp):
            self.F[r] = self.beta * ndi.grey_dilation(self.F[r], footprint=fp, mode="constant",
                                                      cval=0.0) + (1 - self.beta) * z
        comb = np.maximum.reduce(self.F)
        return float(comb.max()), comb


def _sp_detect(P: np.ndarray, k: int = 5, sep: int = 8) -> list[tuple[float, float, float]]:
    mx = ndi.maximum_filter(P, size=2 * sep + 1, mode="constant", cval=-np.inf)
    ys, xs = np.nonzero((P == mx) & (P > 0))
    order = np.argsort(P[ys, xs])[::-1][:k]
    out = []
    for i in order:
        y, x = int(ys[i]), int(xs[i])
        w = P[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].astype(np.float64)
        gy, gx = np.mgrid[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2]
        out.append(((w * gx).sum() / w.sum(), (w * gy).sum() / w.sum(), float(P[y, x])))
    return out


def _cpu_best_ms(fn, repeat: int) -> tuple[float, float]:
    """Process CPU time per call (all threads) and the best wall time of one call.

    On a shared machine the median wall time includes waiting for a core; the
    CPU time and the best call show what the code itself costs.
    """
    t0 = time.process_time()
    best = float("inf")
    for _ in range(repeat):
        w0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - w0)
    return (time.process_time() - t0) * 1000.0 / repeat, best * 1000.0


# ----------------------------------------------------------------- the benchmark
def run(quick: bool = False) -> list[BenchRow]:
    rep = 5 if quick else 30
    brep = 2 if quick else 5
    frames = _frames()
    Ys = [close_minus_open(f) for f in frames]
    Yb = [bottom_hat(f) for f in frames]
    it = {"i": 0}

    def nxt(seq: list) -> np.ndarray:
        it["i"] = (it["i"] + 1) % len(seq)
        return seq[it["i"]]

    rows: list[BenchRow] = []

    def row(name: str, fast, slow, note: str = "") -> float:
        ms = time_ms(fast, repeat=rep)
        cpu, best = _cpu_best_ms(fast, rep)
        base = time_ms(slow, repeat=brep, warmup=1)
        note = f"cpu {cpu:.2f}, best {best:.2f} ms" + (f"; {note}" if note else "")
        rows.append(BenchRow(GROUP, name, ms, base, note))
        return ms

    row("CMO 1x5+5x1 (uint8 in)", lambda: close_minus_open(nxt(frames)),
        lambda: _sp_morph(nxt(frames), "cmo"), "cv2 vs ndimage grey_closing/opening")
    row("bottom-hat 1x5+5x1 (uint8 in)", lambda: bottom_hat(nxt(frames)),
        lambda: _sp_morph(nxt(frames), "bh"))
    meas = Measurement()
    row("measurement B (likelihood ratio)", lambda: meas(nxt(Ys)), lambda: _sp_b(nxt(Ys)))

    k = gaussian_kernel(5, 0.0, 0.7)
    hmm = make_filter(TBDConfig(filter="hmm"), (H, W))
    sp_hmm = _SpHMM([np.outer(k, k)])
    row("HMM filter (5x5 patch, incl. B)", lambda: hmm.step(nxt(Ys)),
        lambda: sp_hmm.step(nxt(Ys)), "vs ndimage.convolve + numpy")
    vit = make_filter(TBDConfig(filter="viterbi"), (H, W))
    sp_vit = _SpViterbi()
    row("Viterbi filter (4 branches)", lambda: vit.step(nxt(Ys)),
        lambda: sp_vit.step(nxt(Ys)), "vs ndimage.grey_dilation")
    bank = make_filter(TBDConfig(filter="bank"), (H, W))
    sp_bank = _SpHMM([np.outer(kv, kh) for kv, kh in branch_kernels(TBDConfig())])
    row("HMM filter bank (4 branches, incl. B)", lambda: bank.step(nxt(Ys)),
        lambda: sp_bank.step(nxt(Ys)))

    outs = [bank.step(Y) for Y in Ys]
    det = Detector(DetectorConfig(threshold=-1e9), filter="bank")   # always declares

    def fast_det() -> None:
        o = nxt(outs)
        det.step(o)
        det.candidates(o)

    row("detection (declare + 5 candidates)", fast_det,
        lambda: _sp_detect(nxt(outs).posterior.astype(np.float64)),
        "vs ndimage.maximum_filter peaks")

    bank2 = make_filter(TBDConfig(filter="bank"), (H, W))
    sp_bank2 = _SpHMM([np.outer(kv, kh) for kv, kh in branch_kernels(TBDConfig())])

    def fast_total() -> None:
        o = bank2.step(close_minus_open(nxt(frames)))
        det.step(o)
        det.candidates(o)

    def slow_total() -> None:
        _, P = sp_bank2.step(_sp_morph(nxt(frames), "cmo"))
        _sp_detect(P)

    row("total: CMO + bank + detection", fast_total, slow_total, "the headline figure")
    return rows
