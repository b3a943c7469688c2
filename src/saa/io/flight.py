"""Flight folders (``../shared/DESIGN.md``): write them (simulator, recorders) and read truth.

::

    FLIGHT/
      frames/000000.png ...   lossless 8-bit grey
      meta.json               {"fps": ..., "hfov_deg": ..., "camera": {...}, ...}
      state.csv               frame,time_s,roll_rad,pitch_rad,yaw_rad[,...]
      truth.csv               frame,time_s,target_id,x,y,range_m[,...]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from .. import __version__
from .atomic import CsvSink, StagedDir, write_json
from .outdir import claim_output
from .table import read_columns

TRUTH_REQUIRED = ("frame", "time_s", "target_id", "x", "y", "range_m")
STATE_HEADER = ("frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad")


@dataclass(frozen=True)
class Truth:
    """Truth rows as parallel arrays (one row per target per frame).

    ``x, y`` in raw-frame pixels; NaN when the target is outside the image.
    ``extra`` holds further numeric columns (bearing_deg, snr, tcpa_s, visible, ...).
    """

    frame: NDArray[np.int64]
    time_s: NDArray[np.float64]
    target_id: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    range_m: NDArray[np.float64]
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame)

    def column(self, name: str) -> NDArray[np.float64]:
        """A column by name, from the fixed ones or ``extra``."""
        if name in self.extra:
            return self.extra[name]
        return np.asarray(getattr(self, name), dtype=float)

    def select(self, mask: NDArray[np.bool_]) -> "Truth":
        return Truth(self.frame[mask], self.time_s[mask], self.target_id[mask], self.x[mask],
                     self.y[mask], self.range_m[mask], {k: v[mask] for k, v in self.extra.items()})

    @classmethod
    def empty(cls) -> "Truth":
        z = np.zeros(0)
        return cls(z.astype(np.int64), z, z.astype(np.int64), z, z, z, {})

    @classmethod
    def read(cls, path: str | Path) -> "Truth":
        """Read ``truth.csv``; empty fields read as NaN (target out of view)."""
        path = Path(path)
        if path.is_dir():
            path = path / "truth.csv"
        if not path.is_file():
            raise InputError(f"{path}: no truth file")
        raw = read_columns(path, TRUTH_REQUIRED, what="truth file")
        data: dict[str, list[float]] = {}
        for h, vals in raw.items():
            out = []
            for i, c in enumerate(vals):
                try:
                    out.append(float(c) if c not in ("", "nan", "NaN") else math.nan)
                except ValueError:
                    if h in TRUTH_REQUIRED:
                        raise InputError(f"{path}: line {i + 2}: column {h}: not a number: {c!r}") from None
                    out.append(math.nan)
            data[h] = out
        arr = {h: np.asarray(v, dtype=float) for h, v in data.items()}
        _check_truth(path, arr)
        extra = {h: v for h, v in arr.items() if h not in TRUTH_REQUIRED}
        return cls(arr["frame"].astype(np.int64), arr["time_s"], arr["target_id"].astype(np.int64),
                   arr["x"], arr["y"], arr["range_m"], extra)


def _check_truth(path: Path, arr: dict[str, NDArray[np.float64]]) -> None:
    """frame, target_id: integers >= 0; time_s, range_m finite; x, y finite or both empty
    (the target out of view); no column infinite."""
    def fail(col: str, i: int, problem: str) -> None:
        raise InputError(f"{path}: line {i + 2}: column {col}: {problem}")

    for h, v in arr.items():
        bad = np.flatnonzero(np.isinf(v))
        if bad.size:
            fail(h, int(bad[0]), "not finite")
    for h in ("frame", "target_id"):
        v = arr[h]
        bad = np.flatnonzero(np.isnan(v) | (v < 0) | (v != np.round(v)) | (v > 2 ** 53))
        if bad.size:
            fail(h, int(bad[0]), f"must be an integer >= 0, got {v[bad[0]]:g}")
    for h in ("time_s", "range_m"):
        bad = np.flatnonzero(np.isnan(arr[h]))
        if bad.size:
            fail(h, int(bad[0]), "empty or not a number")
    bad = np.flatnonzero(np.isnan(arr["x"]) != np.isnan(arr["y"]))
    if bad.size:
        fail("x" if np.isnan(arr["x"][bad[0]]) else "y", int(bad[0]), "empty while the other coordinate is not")


class FlightWriter:
    """Write a flight folder frame by frame; the folder appears only when complete.

    ``meta.json`` gets ``saa_version`` and ``written_by``; an existing folder at ``path``
    is replaced only when it is empty or a flight written by the same ``written_by``
    (:func:`saa.io.outdir.claim_output`), anything else only with ``force``.

    Examples
    --------
    >>> import tempfile, pathlib, numpy as np
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "f"
    >>> with FlightWriter(out, meta={"fps": 10.0}) as fw:
    ...     fw.add_frame(np.zeros((4, 6), np.uint8))
    >>> sorted(p.name for p in out.iterdir())
    ['frames', 'meta.json']
    """

    def __init__(
        self,
        path: str | Path,
        *,
        meta: dict[str, Any],
        state_extra: Sequence[str] = (),
        truth_extra: Sequence[str] = (),
        with_state: bool = False,
        with_truth: bool = False,
        written_by: str = "saa",
        force: bool = False,
    ) -> None:
        self.path = claim_output(path, manifest="meta.json", writers=(written_by,), force=force,
                                 what="flight folder written by " + written_by)
        self.meta = {**meta, "saa_version": __version__, "written_by": written_by}
        self._staged = StagedDir(self.path)
        self.state_header = tuple(STATE_HEADER) + tuple(state_extra)
        self.truth_header = tuple(TRUTH_REQUIRED) + tuple(truth_extra)
        self.with_state = with_state
        self.with_truth = with_truth
        self.n = 0

    def __enter__(self) -> "FlightWriter":
        self.tmp = self._staged.__enter__()
        (self.tmp / "frames").mkdir()
        self.state = CsvSink(self.tmp / "state.csv", self.state_header) if self.with_state else None
        self.truth = CsvSink(self.tmp / "truth.csv", self.truth_header) if self.with_truth else None
        return self

    def add_frame(self, image: NDArray[np.uint8]) -> None:
        """Write the next frame as a lossless PNG (fast compression level)."""
        if image.dtype != np.uint8 or image.ndim != 2:
            raise ValueError("frames must be 2-D uint8")
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError(f"frame {self.n}: cannot encode as PNG")
        # written by Python, so any path the file system takes works (not only UTF-8 ones)
        with open(self.tmp / "frames" / f"{self.n:06d}.png", "wb") as fh:
            fh.write(buf.tobytes())
        self.n += 1

    def add_state(self, row: Iterable[Any]) -> None:
        assert self.state is not None
        self.state.write(list(row))

    def add_truth(self, row: Iterable[Any]) -> None:
        assert self.truth is not None
        self.truth.write(list(row))

    def __exit__(self, et: Any, ev: Any, tb: Any) -> None:
        sinks = [s for s in (self.state, self.truth) if s is not None]
        if et is None:
            for s in sinks:
                s.close()
            write_json(self.tmp / "meta.json", {**self.meta, "n_frames": self.n})
        else:
            for s in sinks:
                s.abort()
        self._staged.__exit__(et, ev, tb)
