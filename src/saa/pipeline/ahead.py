"""The front stages of :meth:`saa.pipeline.pipeline.Pipeline.iterate` run ahead of the back.

(``pipe``: that pipeline, whose ``_front`` and stage attributes these helpers of its own drive.)

:class:`ThreadAhead` runs them on a worker thread, :class:`ForkAhead` in a forked process
(:mod:`saa.pipeline.forked`) whose stage state comes back to the pipeline when it closes;
:func:`opencv_threads_per_process` shares OpenCV's threads out between the two processes.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.frame import Frame
from ..core.types import Transform

@dataclass
class Front:
    """What :meth:`Pipeline._front` hands to :meth:`Pipeline._back` for one frame."""

    image: NDArray[np.uint8]
    transform: Transform
    Y: NDArray[np.float32]
    sky_fraction: float | None          # None: the sky mask is left to the back (ahead)
    ms: dict[str, float]


class ThreadAhead:
    """:meth:`Pipeline.iterate`'s front stages ahead on a worker thread."""

    def __init__(self, pipe: Any) -> None:
        self._pipe = pipe
        self._jobs: list[Future[Front]] = []

    def submit(self, frame: Frame) -> None:
        self._jobs.append(self._pipe._worker("front").submit(self._pipe._front, frame))

    def result(self) -> Front:
        return self._jobs.pop(0).result()

    def close(self) -> None:
        for job in self._jobs:
            job.cancel() or job.exception()
        self._jobs.clear()


def cpus() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def opencv_threads_per_process(cpus: int) -> int:
    """OpenCV's threads in each of the forked pipeline's two processes: the CPUs shared between
    them. Each process keeping OpenCV's default pool (one thread per CPU) puts two threads on
    every core, whose hand-offs cost more than they gain: on two cores, one thread per process
    gave ``saa detect`` 5-20 % less CPU time and a 4 % (1024x768) to 13 % (2448x2048) higher
    median end-to-end rate (``docs/clutter.md``, "Cost by frame size: OpenCV's own threads").

    >>> [opencv_threads_per_process(n) for n in (1, 2, 3, 8)]
    [1, 1, 1, 4]
    """
    return max(1, cpus // 2)


class ForkAhead:
    """:meth:`Pipeline.iterate`'s front stages ahead in a forked process
    (:class:`saa.pipeline.forked.Forked`): the frame goes in and the stabilised image and ``Y`` come
    back through shared memory. On :meth:`close` the pipeline takes over the child's front
    stages (stabiliser, enhancer, and the sky mask when it ran there), so their state is the
    one they would have had on a thread."""

    def __init__(self, pipe: Any) -> None:
        from .forked import Forked

        self._pipe = pipe
        shape = pipe.camera.shape
        self._fk = Forked(self._call, [(shape, np.uint8)], [(shape, np.uint8), (shape, np.float32)],
                          final=self._state, name="saa-front")

    def _call(self, frame: Frame, arrays: list[Any], outs: list[NDArray]
              ) -> tuple[Any, list[Any]]:                                         # in the child
        f = self._pipe._front(dataclasses.replace(frame, image=arrays[0]), out=outs[1])
        return (f.transform, f.sky_fraction, f.ms), [f.image, f.Y]

    def _state(self) -> tuple[Any, ...]:                                          # in the child
        p = self._pipe
        return p.stabiliser, None if p.mask_in_back else p.skymasker, p.enhancer

    def submit(self, frame: Frame) -> None:
        self._fk.submit(dataclasses.replace(frame, image=None), [frame.image])

    def result(self) -> Front:
        (transform, sky, ms), (image, Y) = self._fk.result()
        # the image is the back's to keep (the hold, the gate); Y lives in its slot until a
        # frame is submitted after the next result: iterate's back is done with it by then
        return Front(image.copy(), transform, Y, sky, ms)

    def close(self) -> None:
        state = self._fk.close()
        if state is not None:
            p = self._pipe
            p.stabiliser, mask, p.enhancer = state
            if mask is not None:                     # the sky mask ran in the child
                p.skymasker = mask
