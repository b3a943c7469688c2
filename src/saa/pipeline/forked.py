"""One stage of a two-stage software pipeline in a forked worker process, calls queued ahead.

:meth:`saa.pipeline.pipeline.Pipeline.iterate` runs the next frames' front stages (stabilise,
enhance) while frame ``k``'s back stages run. On a worker *thread* the two stages
share one interpreter lock: every OpenCV or NumPy call releases it and has to take it back,
and while the other stage runs Python between its calls, it waits. On the 2-core
development VM the front takes 27-33 % longer per frame on a thread beside the back than
alone, the back 38-43 % longer, while two *processes* slow each other by 2-9 % (memory;
``docs/clutter.md``). :class:`Forked` gives the stage its own interpreter: a child
made by ``fork`` (so it starts with a copy of the stage's state, nothing pickled), fed
through a pipe; the large arrays in and out travel through shared memory (an anonymous
shared mapping made before the fork, so no named segments are left behind by a crash).

Protocol: :meth:`Forked.submit` ``(meta, arrays)``; the child calls ``fn(meta, arrays, outs)``
(the input arrays are its own copies; ``outs``: the call's shared output buffers, which
``fn`` may fill and return as they are, saving a copy) and sends back ``(meta_out,
arrays_out)``;
:meth:`Forked.result` returns them in submission order. Arrays whose shape and dtype match
their place in ``in_spec`` / ``out_spec`` go through one of ``slots`` shared buffers; any
other array is pickled. An output array in a slot is a view into shared memory, valid until a
call is submitted after the next :meth:`~Forked.result` (then the child may write that slot
again): use it, or copy it, before then. An exception in ``fn`` is raised by the
:meth:`~Forked.result` of its call. :meth:`Forked.close` runs ``final()`` in the child and
returns what it returns (the stage's state after the last call), then ends the child.

Only on Linux, and not inside a daemonic process (a pool worker, which may not have
children): :func:`available`.
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import pickle
import signal
import sys
import warnings
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Forked", "available", "picklable"]

Spec = Sequence[tuple[tuple[int, ...], Any]]

#: The workers of this process: a child closes its copies of the others' pipe ends, so that a
#: worker still sees its pipe end when its parent closes it (one worker forked beside another:
#: decoding and the front stages, :mod:`saa.io.decode`).
_LIVE: "weakref.WeakSet[Forked]" = weakref.WeakSet()


def available() -> bool:
    """Whether :class:`Forked` can run here: on Linux (elsewhere ``fork`` is missing, or unsafe
    with the system's frameworks, as on macOS, whose Python defaults to ``spawn``) and in a
    process that may have children (not a daemonic pool worker)."""
    return (sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()
            and not mp.current_process().daemon)


class _Slots:
    """``n`` sets of shared arrays of the shapes and dtypes of ``spec``, in one mapping."""

    def __init__(self, mem: mmap.mmap, offset: int, spec: Spec, n: int) -> None:
        self.spec = [(tuple(int(s) for s in shape), np.dtype(dt)) for shape, dt in spec]
        self.arrays: list[list[NDArray]] = []
        for _ in range(n):
            row = []
            for shape, dt in self.spec:
                size = int(np.prod(shape)) * dt.itemsize
                row.append(np.ndarray(shape, dt, buffer=mem, offset=offset))
                offset += -(-size // 64) * 64                 # 64-byte aligned
            self.arrays.append(row)
        self.end = offset

    @staticmethod
    def nbytes(spec: Spec, n: int) -> int:
        return n * sum(-(-int(np.prod(s)) * np.dtype(d).itemsize // 64) * 64 for s, d in spec)

    def put(self, slot: int, arrays: Sequence[Any]) -> list[Any]:
        """Copy the fitting arrays into ``slot``; the others stay in the returned list (the
        fitting ones become None there)."""
        rest: list[Any] = list(arrays)
        for i, a in enumerate(arrays):
            if i < len(self.spec) and _fits(a, self.spec[i]):
                if a is not self.arrays[slot][i]:           # written there already: no copy
                    np.copyto(self.arrays[slot][i], a)
                rest[i] = None
        return rest

    def get(self, slot: int, rest: Sequence[Any], *, copy: bool) -> list[Any]:
        """The arrays of ``put``: the slot's (copies when ``copy``) where ``rest`` has None."""
        out = list(rest)
        for i, a in enumerate(rest):
            if a is None and i < len(self.spec):
                v = self.arrays[slot][i]
                out[i] = v.copy() if copy else v
        return out


def _fits(a: Any, spec: tuple[tuple[int, ...], np.dtype]) -> bool:
    return isinstance(a, np.ndarray) and a.shape == spec[0] and a.dtype == spec[1]


class Forked:
    """``fn(meta, arrays, outs) -> (meta_out, arrays_out)`` in a forked child (module docstring).

    Parameters
    ----------
    fn : callable
        The stage; in the child it sees the state of everything as it was at the fork.
    in_spec, out_spec : sequence of (shape, dtype)
        The arrays that go through shared memory, by position.
    final : callable
        Run in the child by :meth:`close`; its (picklable) result is returned there.
    slots : int
        Shared buffers per direction (calls in flight are at most ``slots - 1``).
    """

    def __init__(self, fn: Callable[[Any, list[Any], list[NDArray]], tuple[Any, Sequence[Any]]],
                 in_spec: Spec, out_spec: Spec, *, final: Callable[[], Any] | None = None,
                 slots: int = 4, name: str = "saa-forked") -> None:
        if not available():
            raise RuntimeError("a forked worker needs Linux's fork and a non-daemonic process")
        size = _Slots.nbytes(in_spec, slots) + _Slots.nbytes(out_spec, slots)
        self._mem = mmap.mmap(-1, max(size, 1))     # anonymous and shared: seen by the child
        self._in = _Slots(self._mem, 0, in_spec, slots)
        self._out = _Slots(self._mem, self._in.end, out_spec, slots)
        self._n = slots
        self._sent = 0
        self._got = 0
        ctx = mp.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=self._serve, args=(fn, final, child), daemon=True, name=name)
        with warnings.catch_warnings():
            # Python 3.12+ warns on forking a process with threads: the child here runs only
            # fn (the parent's idle worker pools hold no lock it needs)
            warnings.simplefilter("ignore", DeprecationWarning)
            self._proc.start()
        child.close()
        _LIVE.add(self)
        self._closed = False
        self._dead = False

    # ------------------------------------------------------------------ parent side
    def submit(self, meta: Any, arrays: Sequence[Any] = ()) -> None:
        """Send one call (its arrays are copied at once: the caller may reuse them)."""
        if self._sent - self._got >= self._n - 1:
            raise RuntimeError(f"at most {self._n - 1} calls may be in flight")
        slot = self._sent % self._n
        rest = self._in.put(slot, arrays)
        self._send(("call", slot, meta, rest))
        self._sent += 1

    def result(self) -> tuple[Any, list[Any]]:
        """The next call's ``(meta_out, arrays_out)``, or its exception raised here."""
        if self._got >= self._sent:
            raise RuntimeError("no call in flight")
        kind, slot, meta, rest = self._recv()
        self._got += 1
        if kind == "error":
            raise meta
        return meta, self._out.get(slot, rest, copy=False)

    def close(self) -> Any:
        """Wait for the calls in flight (their results or errors are dropped), run ``final``
        in the child and return its result, and end the child (None, and no error, when the
        child is gone: the error that ended it has been raised by :meth:`result`)."""
        if self._closed:
            return None
        self._closed = True
        state = None
        try:
            if self._dead:
                return None
            while self._got < self._sent:
                self._recv()
                self._got += 1
            self._send(("final", 0, None, None))
            kind, _, state, _ = self._recv()
            if kind == "error":
                raise state
        finally:
            self._end()
        return state

    def __enter__(self) -> "Forked":
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._closed:
            self._closed = True
            self._end()

    def _end(self) -> None:
        """Close the pipe (the child's ``recv`` ends: it exits) and reap the child."""
        self._conn.close()
        self._proc.join(timeout=10)
        if self._proc.is_alive():                     # pragma: no cover - a stuck child
            self._proc.kill()
            self._proc.join()

    def _send(self, msg: tuple) -> None:
        try:
            self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError) as exc:
            self._dead = True
            raise RuntimeError(f"{self._proc.name}: the worker process ended "
                               f"(exit code {self._proc.exitcode})") from exc

    def _recv(self) -> tuple:
        try:
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._dead = True
            self._proc.join(timeout=1)
            raise RuntimeError(f"{self._proc.name}: the worker process ended "
                               f"(exit code {self._proc.exitcode})") from exc

    # ------------------------------------------------------------------ child side
    def _serve(self, fn: Callable, final: Callable[[], Any] | None, conn: Any) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C and SIGTERM are the parent's to
        signal.signal(signal.SIGTERM, signal.SIG_IGN)    # handle (the pipe's end stops the child)
        self._conn.close()
        for other in list(_LIVE):                         # the other workers' parent ends
            if other is not self:
                other._conn.close()
        while True:
            try:
                kind, slot, meta, rest = conn.recv()
            except (EOFError, OSError):
                break                                     # the parent went away
            if kind == "final":
                try:
                    reply = ("ok", 0, final() if final is not None else None, None)
                except BaseException as exc:             # noqa: BLE001 - sent to the parent
                    reply = ("error", 0, picklable(exc), None)
                _reply(conn, reply)
                break
            try:
                arrays = self._in.get(slot, rest, copy=True)
                meta_out, arrays_out = fn(meta, arrays, self._out.arrays[slot])
                reply = ("ok", slot, meta_out, self._out.put(slot, arrays_out))
            except BaseException as exc:                 # noqa: BLE001 - sent to the parent
                reply = ("error", slot, picklable(exc), None)
            if not _reply(conn, reply):
                break                                     # the parent went away
        conn.close()
        os._exit(0)                                       # no atexit work of the parent's copy


def _reply(conn: Any, msg: tuple) -> bool:
    """Send ``msg`` to the parent; False (and no traceback on stderr) when it has gone away
    (it closed the pipe: leaving early, an error, Ctrl-C)."""
    try:
        conn.send(msg)
        return True
    except (BrokenPipeError, EOFError, OSError):
        return False


def picklable(exc: BaseException) -> BaseException:
    """``exc`` itself when it pickles, else a RuntimeError with its text."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:                                     # noqa: BLE001
        return RuntimeError(f"{type(exc).__name__}: {exc}")
