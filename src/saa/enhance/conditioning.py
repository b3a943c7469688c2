"""Conditioning the morphology output of compressed real video: codec block grid, polarity.

Three problems of real footage (H.264 video of the Halmstad dataset, for instance) that
synthetic skies do not have, each solved by a pure function plus a small stateful class.
Measured effects: ``docs/evaluation.md``.

**Block-grid artefacts.** A block codec quantises each 4x4 / 8x8 / 16x16 block on its own, so
the morphology output ``Y`` (>= 0) is systematically larger on some grid *phases*
``(r mod P, c mod P)`` and a block corner reads as a point target frame after frame.
:func:`phase_scale` measures each phase's response over the sky pixels and
:func:`normalise_phase` divides it out, so every phase has the same mean response::

    s(p, q) = mean{ Y(r, c)^2 : r = p mod P, c = q mod P, (r, c) in sky }^(1/2)
    s      <- s / mean_{p,q} s(p, q)
    Y'(r, c) = Y(r, c) / max(s(r mod P, c mod P), s_min)

(the root mean square weighs the tail, where false peaks live; ``kind="mean"``: the plain
mean). ``P = 16`` covers the 4-, 8- and 16-px grids at once; :class:`ArtefactSuppressor`
smooths ``s`` over frames (exponential memory).

**Contrast polarity.** Distant aircraft are darker than a bright sky, sunlit ones and every
target in thermal video brighter. :func:`balanced_polarity` scales the top-hat ``TH`` and the
bottom-hat ``BH`` (:mod:`saa.enhance.morphology`) by their own robust noise levels and keeps
the larger, ``Y = max(w_TH TH / sigma_TH, w_BH BH / sigma_BH) sigma_ref`` with
``sigma_ref = max(sigma_TH, sigma_BH)`` (grey-level units). Unlike ``CMO = TH + BH`` it takes
one sign per pixel, and with ``w < 1`` for the polarity that has recently shown the weaker
peaks (:class:`PolarityBalancer`, ``minor_weight``) the unused sign's noise rarely wins.

**Noise floor.** On compressed video the morphology output of a smooth sky is exactly zero on
most pixels (the codec removed the sensor noise), so the measurement model's sigma-clipped
scale (:mod:`saa.tbd.measurement`) collapses to its floor, every non-zero pixel saturates the
likelihood ratio and the belief sits on the most persistent weak speck. 8-bit video cannot
resolve less than one grey level anyway, so :class:`ConditionedEnhancer` adds a seeded
uniform dither ``U(0, sqrt(12) sigma_f)`` (``noise_floor``; eight precomputed fields used in
turn): the measurement scale becomes about ``sigma_f`` where the frame has no noise of its
own, and nothing changes where it has.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .enhancer import EnhanceConfig, Enhancer
from .morphology import bottom_hat, top_hat
from ..tbd.measurement import robust_scale
from ..core.validate import check_choice, check_range

POLARITIES = ("config", "both", "auto")


def phase_scale(Y: NDArray[np.float32], *, period_px: int = 16,
                mask: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """Mean of ``Y`` per block-grid phase, normalised to mean 1: ``(P, P)`` float64.

    Parameters
    ----------
    Y : (H, W) float
        Morphology output (>= 0).
    period_px : int
        Grid period ``P`` (pixels).
    mask : (H, W) bool, optional
        Pixels to use (the sky); all when None.

    Notes
    -----
    ``s(p, q) = mean{Y(r, c) : r = p mod P, c = q mod P, mask}``, then ``s / mean(s)``.
    Phases with no usable pixel get 1.

    Examples
    --------
    >>> Y = np.ones((32, 32), np.float32); Y[::8, :] = 3.0    # every 8th row is brighter
    >>> s = phase_scale(Y, period_px=8)
    >>> round(float(s[0, 0]), 3), round(float(s[1, 0]), 3)
    (2.4, 0.8)
    """
    if Y.ndim != 2:
        raise ValueError(f"phase_scale: Y must be 2-D, got shape {Y.shape}")
    P = int(period_px)
    if P < 1:
        raise ValueError(f"phase_scale: period_px must be >= 1, got {period_px}")
    H, W = Y.shape
    h, w = (H // P) * P, (W // P) * P
    if h == 0 or w == 0:
        return np.ones((P, P))
    y = np.asarray(Y[:h, :w], dtype=np.float32)
    if mask is None:
        s = y.reshape(h // P, P, w // P, P).sum(axis=(0, 2), dtype=np.float64) / ((h // P) * (w // P))
        n = np.full((P, P), (h // P) * (w // P), float)
    else:
        m = np.asarray(mask[:h, :w], dtype=np.float32)
        n = m.reshape(h // P, P, w // P, P).sum(axis=(0, 2), dtype=np.float64)
        tot = (y * m).reshape(h // P, P, w // P, P).sum(axis=(0, 2), dtype=np.float64)
        s = np.divide(tot, n, out=np.zeros((P, P)), where=n > 0)
    ok = n > 0
    if not ok.any() or s[ok].mean() <= 0:
        return np.ones((P, P))
    s = np.where(ok, s / s[ok].mean(), 1.0)
    return s


def normalise_phase(Y: NDArray[np.float32], scale: NDArray[np.float64], *, floor: float = 0.25) -> NDArray[np.float32]:
    """``Y(r, c) / max(scale(r mod P, c mod P), floor)`` as a new float32 image."""
    P = scale.shape[0]
    if scale.shape != (P, P):
        raise ValueError(f"normalise_phase: scale must be square (P, P), got {scale.shape}")
    H, W = Y.shape
    inv = (1.0 / np.maximum(scale, floor)).astype(np.float32)
    Yf = np.asarray(Y, dtype=np.float32)
    h, w = (H // P) * P, (W // P) * P
    if (h, w) != (H, W) or h == 0 or w == 0:
        tile = np.tile(inv, (H // P + 1, W // P + 1))[:H, :W]
        return cv2.multiply(Yf, np.ascontiguousarray(tile))
    out = np.empty((H, W), np.float32)
    np.multiply(Yf.reshape(H // P, P, W // P, P), inv[None, :, None, :], out=out.reshape(H // P, P, W // P, P))
    return out


def balanced_polarity(
    image: NDArray,
    *,
    se: str = "lines",
    size_px: int = 5,
    weights: tuple[float, float] = (1.0, 1.0),
) -> tuple[NDArray[np.float32], tuple[float, float], tuple[float, float]]:
    """Both contrast signs at equal noise level: ``max(w_TH TH/s_TH, w_BH BH/s_BH) * s_ref``.

    Returns
    -------
    Y : (H, W) float32 >= 0
        The combined response (target bright whatever its sign).
    sigmas : (float, float)
        Robust noise scales ``(s_TH, s_BH)``.
    peaks : (float, float)
        The largest normalised response of each sign, ``max TH/s_TH`` and ``max BH/s_BH``
        (what :class:`PolarityBalancer` remembers).
    """
    th = top_hat(image, se=se, size_px=size_px)
    bh = bottom_hat(image, se=se, size_px=size_px)
    s_t = robust_scale(th)[1]
    s_b = robust_scale(bh)[1]
    ref = max(s_t, s_b)
    a = cv2.multiply(th, weights[0] * ref / s_t)
    b = cv2.multiply(bh, weights[1] * ref / s_b)
    Y = cv2.max(a, b)
    peaks = (cv2.minMaxLoc(th)[1] / s_t, cv2.minMaxLoc(bh)[1] / s_b)
    return Y, (s_t, s_b), peaks


@dataclass(frozen=True)
class ArtefactConfig:
    """Real-footage conditioning of the morphology output.

    Attributes
    ----------
    grid : bool
        Divide out the per-phase mean of the block grid (:func:`phase_scale`).
    period_px : int
        Grid period ``P`` (16 covers the 4/8/16 px grids of H.264).
    kind : {"rms", "mean"}
        Phase statistic: root-mean-square (default) or mean of ``Y``.
    memory : float
        Exponential memory of the phase scales per frame (0 = this frame only).
    floor : float
        Smallest phase scale divided by.
    polarity : {"config", "both", "auto"}
        ``"config"``: the enhance config's own method; ``"both"``: balanced top-hat /
        bottom-hat maximum; ``"auto"``: the same with the weaker sign down-weighted
        (``minor_weight``) by its remembered peak.
    minor_weight : float
        Weight of the polarity whose recent peaks are weaker (1 = plain balanced max).
    polarity_memory : float
        Exponential memory of the per-sign peaks.
    noise_floor : float
        Standard deviation (grey levels) of the dither that floors the noise scale
        (module docstring); 0 = none.
    seed : int
        Seed of the dither (the sequence restarts on ``reset()``).
    """

    grid: bool = True
    period_px: int = 16
    kind: str = "rms"
    memory: float = 0.9
    floor: float = 0.25
    polarity: str = "config"
    minor_weight: float = 0.7
    polarity_memory: float = 0.95
    noise_floor: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        check_range("period_px", self.period_px, 1, 64, integer=True)
        check_choice("kind", self.kind, ("rms", "mean"))
        check_range("memory", self.memory, 0.0, 1.0, hi_open=True)
        check_range("floor", self.floor, 0.0, 1.0, lo_open=True)
        check_choice("polarity", self.polarity, POLARITIES)
        check_range("minor_weight", self.minor_weight, 0.0, 1.0)
        check_range("polarity_memory", self.polarity_memory, 0.0, 1.0, hi_open=True)
        check_range("noise_floor", self.noise_floor, 0.0, 100.0)
        check_range("seed", self.seed, 0, 2**32 - 1, integer=True)


class ArtefactSuppressor:
    """Stateful grid-phase normalisation: ``step(Y, mask=None) -> Y'`` (float32)."""

    def __init__(self, cfg: ArtefactConfig | None = None) -> None:
        self.cfg = cfg or ArtefactConfig()
        self.reset()

    def reset(self) -> None:
        self.scale: NDArray[np.float64] | None = None

    def step(self, Y: NDArray[np.float32], mask: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
        c = self.cfg
        if not c.grid:
            return np.asarray(Y, dtype=np.float32)
        if c.kind == "rms":
            s = np.sqrt(phase_scale(np.square(Y, dtype=np.float32), period_px=c.period_px, mask=mask))
        else:
            s = phase_scale(Y, period_px=c.period_px, mask=mask)
        self.scale = s if self.scale is None else c.memory * self.scale + (1.0 - c.memory) * s
        return normalise_phase(Y, self.scale, floor=c.floor)


class PolarityBalancer:
    """Balanced two-sign morphology with a remembered dominant sign (module docstring)."""

    def __init__(self, enhance: EnhanceConfig, cfg: ArtefactConfig | None = None) -> None:
        self.enhance = enhance
        self.cfg = cfg or ArtefactConfig(polarity="auto")
        self.reset()

    def reset(self) -> None:
        self.peaks: NDArray[np.float64] | None = None

    def weights(self) -> tuple[float, float]:
        """Current ``(w_TH, w_BH)``: 1 for the dominant sign, ``minor_weight`` for the other."""
        if self.cfg.polarity != "auto" or self.peaks is None:
            return (1.0, 1.0)
        w = self.cfg.minor_weight
        return (1.0, w) if self.peaks[0] >= self.peaks[1] else (w, 1.0)

    def step(self, image: NDArray) -> NDArray[np.float32]:
        e = self.enhance
        Y, _, peaks = balanced_polarity(image, se=e.se, size_px=e.size_px, weights=self.weights())
        p = np.asarray(peaks, float)
        m = self.cfg.polarity_memory
        self.peaks = p if self.peaks is None else m * self.peaks + (1.0 - m) * p
        return Y


class ConditionedEnhancer:
    """Drop-in for :class:`saa.enhance.enhancer.Enhancer` on real video: polarity, grid phases, floor.

    ``step(image) -> Y`` float32 >= 0; ``reset()``. With ``ArtefactConfig(grid=False,
    polarity="config", noise_floor=0)`` it returns exactly what ``Enhancer(enhance).step``
    returns.
    The phase scales are measured on the whole frame (the pipeline masks the ground after
    this stage).
    """

    def __init__(self, enhance: EnhanceConfig | None = None, cfg: ArtefactConfig | None = None) -> None:
        self.enhance_cfg = enhance or EnhanceConfig()
        self.cfg = cfg or ArtefactConfig()
        self.base = Enhancer(self.enhance_cfg)
        self.polarity = PolarityBalancer(self.enhance_cfg, self.cfg) if self.cfg.polarity != "config" else None
        self.grid = ArtefactSuppressor(self.cfg)
        self._dither: list[NDArray[np.float32]] = []
        self._k = 0

    def reset(self) -> None:
        """Forget every frame seen: the state right after construction."""
        self.base.reset()
        if self.polarity is not None:
            self.polarity.reset()
        self.grid.reset()
        self._k = 0

    def _dither_frame(self, shape: tuple[int, ...]) -> NDArray[np.float32]:
        """One of 8 precomputed seeded dither fields ``U(0, sqrt(12) sigma_f)``, in turn."""
        if not self._dither or self._dither[0].shape != shape:
            rng = np.random.default_rng(self.cfg.seed)
            a = np.float32(np.sqrt(12.0) * self.cfg.noise_floor)
            self._dither = [rng.random(shape, dtype=np.float32) * a for _ in range(8)]
        d = self._dither[self._k % len(self._dither)]
        self._k += 1
        return d

    @property
    def parallel(self) -> bool:
        """Whether the wrapped enhancer's clutter front end uses two threads (:attr:`Enhancer.parallel`)."""
        return self.base.parallel

    @parallel.setter
    def parallel(self, on: bool) -> None:
        self.base.parallel = on

    def step(self, image: NDArray, *, refresh: bool = False) -> NDArray[np.float32]:
        """One frame (H, W) -> ``Y`` (H, W) float32 >= 0 (``refresh``: :meth:`Enhancer.step`)."""
        Y = (self.polarity.step(image) if self.polarity is not None
             else self.base.step(image, refresh=refresh))
        if self.cfg.grid:
            Y = self.grid.step(Y)
        if self.cfg.noise_floor > 0:
            Y = cv2.add(np.asarray(Y, dtype=np.float32), self._dither_frame(Y.shape))
        return Y
