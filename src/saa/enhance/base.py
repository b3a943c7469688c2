"""The enhance stage's role: one frame in, the morphology output ``Y`` out.

An enhancer offers::

    step(image, *, refresh=False) -> Y     # (H, W) uint8 -> (H, W) float32 >= 0, the caller's
    reset()                                # forget every frame seen
    parallel                               # bool: may split its work over two threads

``Y`` belongs to the caller (a new array, or one handed out before that no caller holds any
more: :class:`saa.core.buffers.Reusable`). ``refresh`` says the stabiliser re-based its
reference on this frame (an enhancer that keeps per-scene state, such as the clutter front
end's gates, computes it again).
``parallel`` gives the same results either way; the pipeline sets it (off while it runs
the front stages one frame ahead). Implementations: :class:`saa.enhance.enhancer.Enhancer`
and :class:`saa.enhance.conditioning.ConditionedEnhancer` (compressed video).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["EnhancerProtocol"]


@runtime_checkable
class EnhancerProtocol(Protocol):
    """The role of an enhancer (see the module docstring)."""

    parallel: bool

    def step(self, image: NDArray, *, refresh: bool = False) -> NDArray[np.float32]:
        """``Y`` (H, W) float32 >= 0 of one frame (H, W)."""
        ...

    def reset(self) -> None:
        """Forget every frame seen: the state right after construction."""
        ...
