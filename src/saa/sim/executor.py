"""Run independent tasks in this process or on Dask, and journal their rows as they arrive.

Used by ``saa closedloop``, ``saa sensor-model``, ``saa study`` and ``saa dataset``.
:func:`run_tasks` (completion order) and :func:`map_ordered` (task order) map a picklable function over tasks: in this process for one
worker and no scheduler; otherwise on Dask (``dask.distributed``): an existing
cluster given by its scheduler address (``tcp://HOST:PORT``), or a local cluster
of ``workers`` single-threaded worker processes. Results come back in completion
order; the caller orders them (every row carries its task's index), so the table
does not depend on the number of workers.

:class:`RowJournal` is the table on disk: a CSV file, one row per task, appended and
flushed as results arrive, so a killed run keeps what it finished. On restart the
rows already present are read back (a torn last line is dropped) and their indices
skipped. CSV rather than Parquet: pyarrow is a 55 MB wheel, and an append-only
text file is what makes resuming after a kill safe without a writer to close.
"""

from __future__ import annotations

import csv
import io
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from ..core.errors import InputError


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], *, workers: int = 1, scheduler: str | None = None,
              on_result: Callable[[Any], None]) -> None:
    """Call ``on_result(fn(task))`` for every task, over ``workers`` processes or a Dask cluster."""
    if not tasks:
        return
    if scheduler is None and workers <= 1:
        for t in tasks:
            on_result(fn(t))
        return
    from dask.distributed import Client, as_completed

    with _cluster(workers, scheduler) as addr, Client(addr) as client:
        futures = client.map(fn, list(tasks), pure=False)
        for fut in as_completed(futures):
            on_result(fut.result())
            fut.release()


def map_ordered(fn: Callable[[Any], Any], tasks: Sequence[Any], *, workers: int = 1,
                scheduler: str | None = None) -> Iterator[Any]:
    """``fn(task)`` for every task, yielded in task order (same placement as :func:`run_tasks`)."""
    if scheduler is None and workers <= 1:
        for t in tasks:
            yield fn(t)
        return
    from dask.distributed import Client

    with _cluster(workers, scheduler) as addr, Client(addr) as client:
        futures = client.map(fn, list(tasks), pure=False)
        for fut in futures:
            yield fut.result()
            fut.release()


@contextmanager
def _cluster(workers: int, scheduler: str | None) -> Iterator[Any]:
    """The scheduler to talk to: the given address, or a local cluster closed on exit."""
    if scheduler is not None:
        yield scheduler
        return
    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           host="127.0.0.1", silence_logs=40)
    try:
        yield cluster
    finally:
        cluster.close()


def chunks(items: Sequence[Any], size: int) -> list[list[Any]]:
    """``items`` cut into consecutive lists of at most ``size``."""
    return [list(items[i:i + size]) for i in range(0, len(items), max(1, size))]


class RowJournal:
    """An append-only CSV table of dict rows keyed by ``key`` (resumable after a kill)."""

    def __init__(self, path: str | Path, columns: Sequence[str], key: str = "index") -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self.key = key
        self.rows: dict[int, dict[str, str]] = {}
        if self.path.exists():
            self._read_back()
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._f = open(self.path, "a", newline="")
        self._w = csv.DictWriter(self._f, fieldnames=self.columns, extrasaction="ignore")
        if new:
            self._w.writeheader()
            self._f.flush()

    def _read_back(self) -> None:
        try:
            text = self.path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{self.path}: not a table of this program's (not UTF-8 text); use another --out") from None
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]  # torn last line of a killed run
        if not lines:
            self.path.write_text("")
            return
        reader = csv.DictReader(io.StringIO("".join(lines)))
        if reader.fieldnames != self.columns:
            raise InputError(f"{self.path}: columns differ from this run's; use another --out")
        good = [lines[0]]
        for line, row in zip(lines[1:], reader):
            if None in row or any(v is None for v in row.values()):
                break
            try:
                self.rows[int(row[self.key])] = row
            except ValueError:
                raise InputError(f"{self.path}: line {len(good) + 1}: {self.key} {row[self.key]!r} is not an "
                                 "encounter index; use another --out") from None
            good.append(line)
        self.path.write_text("".join(good))

    def done(self) -> set[int]:
        return set(self.rows)

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        for r in rows:
            self._w.writerow(r)
            self.rows[int(r[self.key])] = {k: str(v) for k, v in r.items()}
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def sorted_rows(self) -> list[dict[str, str]]:
        return [self.rows[k] for k in sorted(self.rows)]
