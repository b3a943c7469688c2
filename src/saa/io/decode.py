"""Decoding in a worker process of its own: a recording's frames read while the pipeline works.

:func:`decoded_ahead` iterates a file source (flight folder, image folder, video, recording)
in a child made by ``fork`` (:class:`saa.pipeline.forked.Forked`) and hands its frames over
in order; each image travels through a shared-memory slot and is copied out once. With the
pipeline's front stages in their own worker (:meth:`saa.pipeline.pipeline.Pipeline.iterate`)
a run then has three processes, decode, front and back, and the kernel spreads them over the
two cores; decoding on a thread of the main process instead (:func:`saa.io.prefetch.prefetch`)
or in turn adds its time to the back's, which shares that core. Decoding in the front's worker
would add it to the longer half. The worker costs CPU of its own (the third process, the
copies through shared memory), which cheap frames do not repay: :func:`chosen` times the
decoding of the source's first frames (:func:`decode_cost_ms`) and takes the worker only from
:data:`DECODE_AHEAD_MIN_MS` up. Figures: ``saa bench --only scale`` (rows ``decode`` and
``e2e``), ``docs/clutter.md``.

The frames, their order, and every error and warning are those of the source iterated here:
an error is raised in its frame's turn, after the frames before it; a warning logged by the
source in the child (a skipped frame) is logged again here, in its turn, so that it reaches
stderr and ``run.json`` once. When the iteration ends the source's ``skipped`` and ``missing``
are those the child counted (when it ends early, as far as it had read). Leaving early
(``close()``, an exception, Ctrl-C: the child ignores SIGINT) ends the child.
"""

from __future__ import annotations

import dataclasses
import logging
import statistics
import time
from typing import Any, Iterable, Iterator

import numpy as np
from numpy.typing import NDArray

from ..core.frame import Frame
from .source import ImageFolderSource, RecordingSource, Source, VideoSource

__all__ = ["DECODE_AHEAD_MIN_MS", "DecodedAhead", "chosen", "decode_cost_ms", "decoded_ahead",
           "decodes_ahead", "pays"]

#: The source attributes the child's iteration changes (copied back at the end).
_COUNTS = ("skipped", "missing")

#: Least CPU time per frame of decoding (ms) for which :func:`chosen` decodes in a worker.
#: ``saa bench --only scale`` on the idle 2-core VM: PNG at 1024x768 (8 ms per frame) runs
#: 0.92x as fast with the worker as decoding in turn; FFV1 at 1024x768 (20 ms) 1.09x, PNG
#: at 2448x2048 1.06x (``docs/clutter.md``).
DECODE_AHEAD_MIN_MS = 12.0


def decodes_ahead(source: object) -> bool:
    """Whether :func:`decoded_ahead` takes ``source``: a file source (not a live camera) on a
    system with a usable ``fork`` (:func:`saa.pipeline.forked.available`)."""
    from ..pipeline.forked import available

    return (isinstance(source, (ImageFolderSource, VideoSource, RecordingSource))
            and not getattr(source, "live", False) and available())


class _Capture(logging.Handler):
    """In the child: the ``saa`` loggers' records, kept to be sent to the parent."""

    def __init__(self) -> None:
        super().__init__(level=logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        record.msg, record.args = record.getMessage(), None      # the text: it pickles
        record.exc_info = record.exc_text = None
        self.records.append(record)

    def take(self) -> list[logging.LogRecord]:
        out, self.records = self.records, []
        return out


class DecodedAhead:
    """The frames of ``source``, decoded up to ``depth`` ahead in a worker process (module
    docstring). Iterate once; ``close()`` (or leaving a ``with`` block) ends the worker."""

    def __init__(self, source: Source, depth: int = 3) -> None:
        if depth < 1:
            raise ValueError(f"depth: must be at least 1, got {depth}")
        self.source = source
        self.depth = depth
        self._it: Iterator[Frame] | None = None          # in the child
        self._capture: _Capture | None = None            # in the child
        self._fk: Any = None                             # None: not started; False: ended

    # ------------------------------------------------------------------ in the child
    def _next(self, meta: Any, arrays: list[Any], outs: list[NDArray]) -> tuple[Any, list[Any]]:
        if self._it is None:
            self._capture = _Capture()
            saa = logging.getLogger("saa")
            for h in list(saa.handlers):             # the parent's handlers: the records go there
                saa.removeHandler(h)
            saa.addHandler(self._capture)
            saa.propagate = False
            self._it = iter(self.source)
        assert self._capture is not None
        try:
            frame = next(self._it, None)
        except Exception as exc:                         # raised in the parent, in its turn
            from ..pipeline.forked import picklable

            return (None, self._capture.take(), picklable(exc)), []
        if frame is None:
            return (None, self._capture.take(), None), []
        return (dataclasses.replace(frame, image=None), self._capture.take(), None), [frame.image]

    def _counts(self) -> dict[str, Any]:
        return {k: getattr(self.source, k) for k in _COUNTS if hasattr(self.source, k)}

    # ------------------------------------------------------------------ in the parent
    def __iter__(self) -> Iterator[Frame]:
        from ..pipeline.forked import Forked

        if self._fk is not None:
            raise RuntimeError("DecodedAhead: iterated once only")
        self._fk = False
        w, h = self.source.frame_size()
        self._fk = fk = Forked(self._next, [], [((h, w), np.uint8)], final=self._counts,
                               slots=self.depth + 1, name="saa-decode")
        try:
            for _ in range(self.depth):
                fk.submit(None)
            while True:
                (frame, records, exc), arrays = fk.result()
                for rec in records:
                    logging.getLogger(rec.name).handle(rec)
                if exc is not None:
                    raise exc
                if frame is None:
                    break
                image = np.array(arrays[0], copy=True)   # the slot is written again after submit
                fk.submit(None)
                yield dataclasses.replace(frame, image=image)
        finally:
            self.close()

    def close(self) -> None:
        """End the worker, the source's counts copied back from it (nothing when it has
        ended)."""
        fk, self._fk = self._fk, False
        if not fk:
            return
        try:
            counts = fk.close()                  # waits for the frames in flight (at most depth)
        except Exception:                        # noqa: BLE001 - the worker is gone: no counts
            counts = None
        for k, v in (counts or {}).items():
            setattr(self.source, k, v)

    def __enter__(self) -> "DecodedAhead":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def decoded_ahead(source: Source, depth: int = 3) -> DecodedAhead:
    """``source``'s frames decoded ``depth`` ahead in a worker process (:class:`DecodedAhead`).

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> from pathlib import Path
    >>> from saa.io.source import open_source
    >>> d = Path(tempfile.mkdtemp())
    >>> for k in range(3):
    ...     _ = cv2.imwrite(str(d / f"{k:03d}.png"), np.full((8, 8), k, np.uint8))
    >>> [int(f.image[0, 0]) for f in decoded_ahead(open_source(d))]
    [0, 1, 2]
    """
    return DecodedAhead(source, depth)


def decode_cost_ms(source: Source, frames: int = 8, budget_ms: float = 100.0) -> float | None:
    """The CPU time per frame (ms, this process's and its threads', :func:`time.process_time`)
    of decoding ``source``'s frames from the second on, read by an iteration of its own: up to
    ``frames`` of them, or fewer once ``budget_ms`` is spent. The first frame is left out (a
    video's includes opening the file); a decoder's threads working ahead are counted with the
    frames read. None when fewer than two frames decode.

    The source is left as it was: its counts (``skipped``, ``missing``) are restored, and what
    it logs or raises meanwhile is dropped (the run's own iteration meets it in its turn).
    """
    saved = {k: (list(v) if isinstance(v, list) else v) for k in _COUNTS if (v := getattr(source, k, None)) is not None}
    was = logging.root.manager.disable
    logging.disable(logging.CRITICAL)
    n, spent = 0, 0.0
    it = iter(source)
    try:
        if next(it, None) is not None:
            t0 = time.process_time()
            while n < frames and spent < budget_ms and next(it, None) is not None:
                n += 1
                spent = (time.process_time() - t0) * 1e3
    except Exception:                                    # noqa: BLE001 - the run reports it
        pass
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
        logging.disable(was)
        for k, v in saved.items():
            setattr(source, k, v)
    return spent / n if n else None


def chosen(source: Source, min_ms: float | None = None) -> tuple[Iterable[Frame], float | None]:
    """``(frames, cost)``: ``source`` decoded in a worker (:func:`decoded_ahead`) when it can be
    (:func:`decodes_ahead`) and its decoding costs ``min_ms`` (default
    :data:`DECODE_AHEAD_MIN_MS`) or more per frame (:func:`decode_cost_ms`, the ``cost``
    returned; None when not measured), else ``source`` itself, decoded in turn."""
    if not decodes_ahead(source):
        return source, None
    cost = decode_cost_ms(source)
    return (decoded_ahead(source) if pays(cost, min_ms) else source), cost


def pays(cost_ms: float | None, min_ms: float | None = None) -> bool:
    """Whether a decoding of ``cost_ms`` per frame (:func:`decode_cost_ms`; None: not measured)
    goes to a worker: from ``min_ms`` (default :data:`DECODE_AHEAD_MIN_MS`) up."""
    return cost_ms is not None and cost_ms >= (DECODE_AHEAD_MIN_MS if min_ms is None else min_ms)
