"""The morphology stage: the configured morphology (:mod:`saa.enhance.morphology`), then the
clutter front end (:mod:`saa.enhance.clutter`) when enabled."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .clutter import ClutterConfig, ClutterFilter
from .morphology import _FUNCS, _WANT, METHODS, SE_CHOICES, _morph

__all__ = ["EnhanceConfig", "Enhancer"]
from ..core.errors import ConfigError
from ..core.validate import check_choice, check_range


@dataclass(frozen=True)
class EnhanceConfig:
    """Morphology stage settings.

    Attributes
    ----------
    method : {"bottom_hat", "top_hat", "cmo"}
        Bottom-hat (default: distant aircraft are mostly darker than the sky,
        chapter section 10.5.1.1), top-hat, or close-minus-open (both signs).
    se : {"lines", "square"}
        Structuring element (see the module docstring).
    size_px : int
        Odd element length in pixels; features wider than this are removed.
    clutter : ClutterConfig
        Clutter front end (:mod:`saa.enhance.clutter`: edge gate, censored CFAR, border
        guard) applied to the morphology output when ``clutter.enabled``.
    """

    method: str = "bottom_hat"
    se: str = "lines"
    size_px: int = 5
    clutter: ClutterConfig = field(default_factory=ClutterConfig)

    def __post_init__(self) -> None:
        check_choice("method", self.method, METHODS)
        check_choice("se", self.se, SE_CHOICES)
        check_range("size_px", self.size_px, 1, 101, integer=True)
        if self.size_px % 2 == 0:
            raise ConfigError(f"size_px: must be an odd integer in [1, 101], got {self.size_px}")


class Enhancer:
    """Morphology stage: ``step(img) -> float32`` via :func:`enhance`, then the clutter front end
    when enabled (which may keep its gates from frame to frame: ``reset`` forgets them)."""

    def __init__(self, cfg: EnhanceConfig | None = None) -> None:
        self.cfg = cfg or EnhanceConfig()
        c = self.cfg
        # the coarse levels' morphology: a uint8 level stays uint8 (the same values; the
        # front end's products take it as it is, :func:`saa.enhance.clutter.levels._level_input`)
        morph = functools.partial(_morph, se=c.se, size_px=c.size_px, want=_WANT[c.method],
                                  as_float=False)
        self._clutter = (ClutterFilter(c.clutter, se=c.se, size_px=c.size_px, morph=morph)
                         if c.clutter.enabled else None)

    def step(self, img: NDArray, *, refresh: bool = False,
             out: NDArray[np.float32] | None = None) -> NDArray[np.float32]:
        """Enhance one frame (H, W) uint8/float -> (H, W) float32 >= 0; ``refresh``: the
        clutter front end computes new gates on this frame (the stabiliser re-based,
        :attr:`saa.enhance.clutter.ClutterConfig.gate_every`). With the clutter front end, ``out``
        (a C-contiguous float32 (H, W) array) receives the result, which is then ``out``
        itself (:meth:`saa.enhance.clutter.ClutterFilter.step`); otherwise it is ignored."""
        c = self.cfg
        if self._clutter is not None:
            # the clutter front end takes a uint8 frame's morphology as it is (the same z,
            # without a float copy of Y: saa.enhance.clutter.clutter_measure)
            Y = _morph(img, c.se, c.size_px, _WANT[c.method], as_float=False)
            return self._clutter.step(img, Y, refresh=refresh, out=out)
        return _FUNCS[c.method](img, se=c.se, size_px=c.size_px)

    def reset(self) -> None:
        """Forget the clutter front end's kept gates (the morphology keeps no state)."""
        if self._clutter is not None:
            self._clutter.reset()

    @property
    def clutter_enabled(self) -> bool:
        """Whether the clutter front end runs after the morphology (``cfg.clutter.enabled``)."""
        return self._clutter is not None

    @property
    def parallel(self) -> bool:
        """Whether the clutter front end splits its passes over two threads (the same
        results, :class:`saa.enhance.clutter.ClutterFilter`); always False without it."""
        return bool(self._clutter.parallel) if self._clutter is not None else False

    @parallel.setter
    def parallel(self, on: bool) -> None:
        if self._clutter is not None:
            self._clutter.parallel = on
