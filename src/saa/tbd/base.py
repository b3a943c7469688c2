"""The track-before-detect interface, its output record, its config and the patches.

Every filter (:class:`~saa.tbd.hmm.HMMFilter`, :class:`~saa.tbd.viterbi.ViterbiFilter`,
:class:`~saa.tbd.bank.HMMFilterBank`) is built for one image shape and offers

* ``step(Y) -> TBDOutput``: one frame of morphology output ``Y`` (H, W), float32 >= 0;
* ``reset()``: forget everything (the state after construction);
* ``shift(matrix_2x3)``: move the belief by an affine map when the stabiliser
  re-bases its reference frame (old-reference pixels -> new-reference pixels),
  so the filter does not restart.

Transition patches
------------------
``T(a, b)`` is the probability that the target moves ``a`` pixels down and ``b``
pixels right in one frame, ``-h <= a, b <= h`` with ``h = patch_px // 2``
(chapter Figure 10.5). All patches here are separable, ``T(a, b) = k_v(a) k_h(b)``,
with discretised Gaussian 1-D kernels::

    k(o; c, s) = exp(-(o - c)^2 / (2 s^2)) / sum_o exp(-(o - c)^2 / (2 s^2)),  o = -h..h

* the HMM filter: ``k_v = k_h = k(o; 0, spread_px)`` (no preferred direction);
* bank branch r in (right, left, down, up): along the branch direction
  ``k(o; +-bias_px, along_px)``, across it ``k(o; 0, across_px)``.

The chapter's (and [15]'s) optimised patch values are not published; these are
tunable stand-ins with the stated structure.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from ..core.registry import Registry, Spec
from ..core.validate import as_float32, check_choice, check_range
from ._kernels import gaussian_kernel
from .measurement import MeasurementConfig

__all__ = [
    "DIRECTIONS",
    "FILTERS",
    "TBDConfig",
    "TBDFilter",
    "TBDOutput",
    "TemporalFilter",
    "branch_kernels",
    "gaussian_kernel",
]

#: Branch order of the bank and of the Viterbi filter: (name, unit motion (dy, dx)).
DIRECTIONS: tuple[tuple[str, tuple[int, int]], ...] = (
    ("right", (0, 1)), ("left", (0, -1)), ("down", (1, 0)), ("up", (-1, 0)),
)

#: The temporal filters by name, with the default detection threshold of each statistic
#: (:mod:`saa.detect.detector` says how they were calibrated; ``local``: per tile) and
#: whether its chain runs behind the clutter front end; plug-ins: entry-point group
#: ``saa.filters`` (:mod:`saa.core.registry`). A filter class is built as ``cls(cfg, shape)``.
FILTERS = Registry("saa.filters", "filter", (
    Spec("hmm", "saa.tbd.hmm:HMMFilter", 4.76),
    Spec("viterbi", "saa.tbd.viterbi:ViterbiFilter", 6.95),
    Spec("bank", "saa.tbd.bank:HMMFilterBank", 4.81),
    Spec("local", "saa.tbd.local:LocalHMMFilter", 4.0, clutter_front_end=True),
))


@dataclass(frozen=True)
class TBDOutput:
    """One frame of track-before-detect output.

    Attributes
    ----------
    statistic : float
        Test statistic gamma_k (bank: max over branches; Viterbi: max of F).
    posterior : (H, W) float32
        HMM: normalised belief alpha_k (sums to 1). Bank: the best branch's.
        Viterbi: ``max_r F_k^r`` (not a probability).
    location_xy : (float, float)
        Argmax pixel of ``posterior``, x right, y down (filter image coordinates).
    branch : int
        Branch with the largest statistic (0 for the single HMM filter).
    log_norm : float
        ``ln N_k`` of this step (best branch for the bank); NaN for Viterbi.
    """

    statistic: float
    posterior: NDArray[np.float32]
    location_xy: tuple[float, float]
    branch: int = 0
    log_norm: float = float("nan")


@dataclass(frozen=True)
class TBDConfig:
    """Settings of the temporal filters (one config for all three).

    Attributes
    ----------
    filter : str
        Which filter :func:`saa.tbd.make_filter` builds: "hmm", "viterbi", "bank", "local"
        (the tile-local filter, the flight default) or a plug-in's (:data:`FILTERS`).
    beta : float
        HMM / bank statistic weighting, gamma_k = beta gamma_{k-1} + (1 - beta) ln N_k
        (chapter: 0.9).
    viterbi_beta : float
        Viterbi forgetting factor (chapter: 0.75).
    patch_px : int
        Odd side of the transition patch (chapter: 5).
    spread_px : float
        Standard deviation of the HMM filter's symmetric patch kernel (px/frame).
    bias_px : float
        Bank: mean motion along each branch direction (px/frame).
    along_px, across_px : float
        Bank: kernel standard deviations along and across the branch direction.
    mixing : float
        Per-frame probability that the target jumps anywhere (uniform "birth");
        keeps every belief value > 0 so the filter never locks up.
    viterbi_reach_px : int
        Viterbi: largest step along the branch direction and across it.
    measurement : MeasurementConfig
        Measurement model B (HMM and bank) and the Viterbi input scale.
    tile_px : int
        ``filter="local"``: side of the tiles that keep their own normaliser and
        statistic (:mod:`saa.tbd.local`).
    local_patch : {"hmm", "bank"}
        ``filter="local"``: the symmetric HMM patch or the four bank patches.
    local_skip_empty : bool
        ``filter="local"``: tile rows above the first and below the last tile row that holds a
        non-zero input pixel (ground zeroed by the sky mask, fully gated cloud) are not
        propagated: their belief is held at the prior and their ``N^t`` is that of the prior
        (:mod:`saa.tbd.local`, "Empty tile rows").
    """

    filter: str = "local"
    beta: float = 0.9
    viterbi_beta: float = 0.75
    patch_px: int = 5
    spread_px: float = 0.7
    bias_px: float = 0.5
    along_px: float = 0.7
    across_px: float = 0.5
    mixing: float = 1e-3
    viterbi_reach_px: int = 1
    measurement: MeasurementConfig = field(default_factory=MeasurementConfig)
    tile_px: int = 64
    local_patch: str = "hmm"
    local_skip_empty: bool = False

    def __post_init__(self) -> None:
        FILTERS.check("filter", self.filter)
        check_range("beta", self.beta, 0, 1, lo_open=True, hi_open=True)
        check_range("viterbi_beta", self.viterbi_beta, 0, 1, lo_open=True, hi_open=True)
        check_range("patch_px", self.patch_px, 1, 15, integer=True)
        if self.patch_px % 2 == 0:
            raise ConfigError(f"patch_px: must be an odd integer in [1, 15], got {self.patch_px}")
        check_range("spread_px", self.spread_px, 0.05, 10)
        check_range("bias_px", self.bias_px, 0, self.patch_px // 2)
        check_range("along_px", self.along_px, 0.05, 10)
        check_range("across_px", self.across_px, 0.05, 10)
        check_range("mixing", self.mixing, 0, 0.5, lo_open=True)
        check_range("viterbi_reach_px", self.viterbi_reach_px, 1, 7, integer=True)
        check_range("tile_px", self.tile_px, 8, 4096, integer=True)
        check_choice("local_patch", self.local_patch, ("hmm", "bank"))
        check_choice("local_skip_empty", self.local_skip_empty, (True, False))
        if not isinstance(self.measurement, MeasurementConfig):
            raise ConfigError(f"measurement: must be a MeasurementConfig, got {self.measurement!r}")


def branch_kernels(cfg: TBDConfig) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The bank's four ``(k_v, k_h)`` pairs, in :data:`DIRECTIONS` order.

    ``T_r(a, b) = k_v[a + h] * k_h[b + h]``: probability of moving a down, b right.
    """
    n = cfg.patch_px
    across = gaussian_kernel(n, 0.0, cfg.across_px)
    out = []
    for _, (dy, dx) in DIRECTIONS:
        if dy == 0:
            out.append((across, gaussian_kernel(n, dx * cfg.bias_px, cfg.along_px)))
        else:
            out.append((gaussian_kernel(n, dy * cfg.bias_px, cfg.along_px), across))
    return out


def check_frame(Y: NDArray, shape: tuple[int, int]) -> NDArray[np.float32]:
    """The morphology output as float32 of the filter's shape (:func:`saa.core.validate.as_float32`),
    or a clear ValueError."""
    arr = as_float32(Y, name="Y")
    if arr.shape != tuple(shape):
        raise ValueError(f"Y has shape {arr.shape}, but the filter was built for {tuple(shape)}")
    return arr


def check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """Validate a filter image shape (H, W) of positive integers."""
    try:
        H, W = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be (H, W), got {shape!r}") from None
    if H < 1 or W < 1:
        raise ValueError(f"shape must be positive (H, W), got {shape!r}")
    return H, W


@runtime_checkable
class TemporalFilter(Protocol):
    """The role of a temporal (track-before-detect) filter over an (H, W) pixel grid.

    ``parallel`` asks a filter that can split its work over a second thread to do so (the
    same results); a filter without threads ignores it.
    """

    shape: tuple[int, int]
    parallel: bool

    def step(self, Y: NDArray) -> TBDOutput:
        """Process one frame of morphology output ``Y`` (H, W) float32 >= 0."""
        ...

    def reset(self) -> None:
        """Return to the state right after construction."""
        ...

    def shift(self, matrix_2x3: NDArray) -> None:
        """Move the state by the affine map old-reference -> new-reference pixels."""
        ...


class TBDFilter(abc.ABC):
    """Base class of the built-in filters (:class:`TemporalFilter`), over an (H, W) pixel grid."""

    shape: tuple[int, int]
    #: Single-threaded filters ignore it (:class:`saa.tbd.local.LocalHMMFilter` does not).
    parallel: bool = False

    @abc.abstractmethod
    def step(self, Y: NDArray) -> TBDOutput:
        """Process one frame of morphology output ``Y`` (H, W) float32 >= 0."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Return to the state right after construction."""

    @abc.abstractmethod
    def shift(self, matrix_2x3: NDArray) -> None:
        """Move the state by the map old-reference -> new-reference pixels ((2, 3) affine or (3, 3)
        homography, see :func:`warp_state`)."""


def warp_state(img: NDArray[np.float32], matrix: NDArray) -> NDArray[np.float32]:
    """``out(p) = img(M^-1 p)``: bilinear, zero outside (shared by the filters' ``shift``).

    ``matrix`` is a (2, 3) affine map (:func:`cv2.warpAffine`, the fast path) or a
    (3, 3) homography (:func:`cv2.warpPerspective`; one with last row ``[0, 0, 1]``
    takes the affine path, bit for bit the same as its 2x3 form).
    """
    import cv2

    M = np.asarray(matrix, dtype=np.float64)
    if M.shape not in ((2, 3), (3, 3)) or not np.isfinite(M).all():
        raise ValueError(f"matrix must be a finite (2, 3) affine map or (3, 3) homography, got shape {M.shape}")
    H, W = img.shape
    if M.shape == (3, 3):
        if M[2, 0] == 0.0 and M[2, 1] == 0.0 and M[2, 2] != 0.0:
            M = M[:2] / M[2, 2]
        else:
            return cv2.warpPerspective(img, M, (W, H), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
