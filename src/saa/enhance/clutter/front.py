"""The clutter front end assembled: :func:`clutter_measure` and the stage :class:`ClutterFilter`.

Per frame: the full level's gates (:mod:`.gates`), CFAR gain (:mod:`.cfar`) and border
guard, and the resolved-object levels (:mod:`.levels`), combined as in
:mod:`saa.enhance.clutter`. :class:`ClutterFilter` keeps the gates of one frame for the
next ones (``ClutterConfig.gate_every``) and may run the coarse levels on a worker thread.
"""

from __future__ import annotations

import dataclasses
import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from ...core.buffers import Reusable
from ..morphology import bottom_hat
from .cfar import _Mask
from .config import ClutterConfig
from .gates import _level_mask
from .levels import _add_resolved, _coarse_levels, _level_input, _level_z

__all__ = ["ClutterFilter", "clutter_measure"]


def clutter_measure(img: NDArray, Y: NDArray, cfg: ClutterConfig | None = None, *,
                    se: str = "lines", size_px: int = 5,
                    morph: Callable[[NDArray], NDArray[np.float32]] | None = None,
                    _buf: dict | None = None,
                    _pool: ThreadPoolExecutor | None = None) -> NDArray[np.float32]:
    """The clutter-normalised output ``z`` of frame ``img`` with morphology output ``Y``.

    Parameters
    ----------
    img : (H, W) uint8 or float
        The (stabilised) frame the morphology was computed on.
    Y : (H, W) float32 or uint8
        Its morphology output (bottom-hat / top-hat / CMO, >= 0; uint8 as the morphology
        of a uint8 frame gives it before its float conversion: the same result).
    cfg : ClutterConfig
        Settings.
    se, size_px : str, int
        The enhancer's element (used by the multi-scale check and, when ``morph`` is
        None, by the resolved-object channels as a bottom-hat).
    morph : callable, optional
        The enhancer's morphology ``img -> Y`` (for the channels ``l >= 1``).

    Returns
    -------
    (H, W) float32, >= 0 (a new array)

    Notes
    -----
    ``z = g(p) Y'(p)`` with the gain ``g = B(p) m(p) / max(s(p), s_floor)``,
    ``Y' = max(0, 2 Y - BH_large)`` when ``large_px > 0`` else ``Y``, ``m`` the edge
    gate, ``s`` the censored CFAR scale and ``B`` the border guard (:mod:`saa.enhance.clutter`).
    With ``scales = L > 0`` the result is ``max(z_0, up_0(P(a_1)) - delta)`` with
    ``a_L = z_L`` and ``a_l = max(z_l, up(a_{l+1}))`` (``P``: :func:`saa.enhance.clutter.levels._peaks`; ``up``:
    bilinear, ``up_0``: nearest-neighbour resize), where ``z_l`` is this function with
    :meth:`ClutterConfig.level_config` applied to ``q_l``, the frame reduced ``l`` times
    by ``cv2.pyrDown`` (uint8 frames stay uint8), and its morphology ``morph(q_l)``
    (levels stop before a side would fall below 16 px). :class:`ClutterFilter` can keep
    the gates of one frame for the next ones (``gate_every``).
    """
    c = cfg or ClutterConfig()
    return _front(img, Y, c, morph, se, size_px, _buf, _pool, None)[0]


@dataclass(frozen=True)
class _Kept:
    """What :class:`ClutterFilter` keeps between gate updates: the gates of the full level
    and of the coarse levels (``gate_every``; ``coarse`` None: compute them on this frame),
    and the resolved-object levels' strongest contribution to ``z`` on the frame
    (``max P(a_1) - delta``, 0 if none; above ``gate_refresh_z`` the next frame computes
    new coarse gates)."""

    mask0: "_Mask"
    coarse: list["_Mask"] | None
    resolved_z: float = 0.0


def _front(img: NDArray, Y: NDArray, c: ClutterConfig,
           morph: Callable[[NDArray], NDArray[np.float32]] | None, se: str, size_px: int,
           buf: dict | None, pool: ThreadPoolExecutor | None, kept: _Kept | None,
           out: NDArray[np.float32] | None = None) -> tuple[NDArray[np.float32], _Kept]:
    """``(z, kept)`` of :func:`clutter_measure`: the gates of every level computed on this
    frame when ``kept`` is None, else those given (the caller checks their shapes); the
    CFAR scales always on this frame; ``z`` written into ``out`` when it fits (:func:`saa.enhance.clutter.levels._level_z`)."""
    def level0(p: ThreadPoolExecutor | None) -> tuple[NDArray[np.float32], _Mask]:
        Yl = _level_input(img, Y, c, se, size_px)
        m0 = _level_mask(img, Yl.shape, c) if kept is None else kept.mask0
        return _level_z(Yl, m0, c, buf, p, out), m0

    if not c.scales:
        z, m0 = level0(pool)
        return z, _Kept(m0, [])
    if morph is None:
        morph = functools.partial(bottom_hat, se=se, size_px=size_px)
    coarse = None if kept is None else kept.coarse
    if pool is None:
        z, m0 = level0(None)
        acc, gl = _coarse_levels(img, c, morph, se, size_px, buf, coarse)
    else:
        # the coarse levels (their own scratch buffers) on the worker while the full level
        # runs here: independent until the combination below, so the same result
        job = pool.submit(_coarse_levels, img, c, morph, se, size_px, buf, coarse)
        try:
            z, m0 = level0(None)
        finally:
            acc, gl = job.result()
    resolved = 0.0 if acc is None else _add_resolved(z, acc, float(c.scale_offset))
    return z, _Kept(m0, gl, resolved)


class ClutterFilter:
    """Stage object: ``step(img, Y) -> z`` via :func:`clutter_measure`, reusing scratch buffers.

    With ``cfg.gate_every = n > 1`` (default 4) the gates of every level (edge and texture
    gates, border) are computed on every ``n``-th frame, and on any frame with
    ``refresh=True`` (the stabiliser re-based its reference), and kept for the frames
    between; the censored CFAR scales are computed on every frame (kept, they cost faint
    targets detections). The coarse levels' gates are also computed anew after a frame
    where those levels saw a resolved object stronger than ``cfg.gate_refresh_z``: a
    resolved aircraft growing near closest approach outgrows kept gates and is declared on
    its rim. The cost saved and the detection figures are in ``docs/clutter.md`` ("Front
    end: the figures behind its settings"). ``gate_updates`` counts the frames that
    computed every level's gates.

    ``parallel = True`` runs the coarse levels, and half the rows of the full-resolution
    element-wise passes, on a worker thread (the same result; :class:`saa.pipeline.pipeline.Pipeline`
    decides, default False).
    """

    def __init__(self, cfg: ClutterConfig | None = None, *, se: str = "lines", size_px: int = 5,
                 morph: Callable[[NDArray], NDArray[np.float32]] | None = None,
                 parallel: bool = False) -> None:
        self.cfg = cfg or ClutterConfig()
        self.se, self.size_px, self.morph = se, size_px, morph
        self.parallel = parallel
        self._buf: dict = {}
        self._z = Reusable()                      # the output z, reused once let go
        self._pool: ThreadPoolExecutor | None = None
        self.reset()

    def step(self, img: NDArray, Y: NDArray, *, refresh: bool = False,
             out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """The clutter-normalised output of one frame: written into ``out`` when it is a
        C-contiguous float32 array of the shape (no copy), else into an array that no caller
        holds (:class:`saa.core.buffers.Reusable`: the caller owns it until it lets it go);
        ``refresh`` forces new gates (``gate_every``)."""
        Y = np.asarray(Y)
        if out is None:
            out = self._z.get(Y.shape[:2])
        par = bool(self.parallel)
        if par and self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="saa-clutter")
        kept = self._kept
        if refresh or kept is None or self._age >= self.cfg.gate_every or self._shape != Y.shape[:2]:
            kept = None
        elif kept.resolved_z > self.cfg.gate_refresh_z:
            kept = dataclasses.replace(kept, coarse=None)     # a resolved object: new coarse gates
        z, self._kept = _front(img, Y, self.cfg, self.morph, self.se, self.size_px, self._buf,
                               self._pool if par else None, kept, out)
        self._shape = Y.shape[:2]
        self._age = 1 if kept is None else self._age + 1
        self.gate_updates += kept is None
        return z

    def __getstate__(self) -> dict:
        """Picklable (:class:`saa.pipeline.forked.Forked` hands the state back): without the worker pool."""
        state = self.__dict__.copy()
        state["_pool"] = None
        state["_buf"] = {}                        # scratch only: made again on first use
        return state

    def reset(self) -> None:
        """Forget the kept gates (the next frame computes new ones) and zero ``gate_updates``."""
        self._kept: _Kept | None = None
        self.gate_updates = 0
        self._age = 0
        self._shape: tuple[int, ...] = ()
