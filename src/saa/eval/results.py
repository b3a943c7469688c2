"""Read a results folder (``saa run`` / ``saa detect`` output) and a flight's truth.

::

    OUT/detections.csv  frame,time_s,x,y,score[,...]            declared detections
    OUT/candidates.csv  frame,time_s,x,y,score,statistic[,...]  top-K peaks, any threshold
    OUT/tracks.csv      frame,time_s,track_id,x,y,...,status
    OUT/alerts.csv      frame,time_s,track_id,level,...
    OUT/run.json        config, version, timings (``n_frames``, ``fps`` when known)

Every reader returns :class:`Table` (parallel numeric arrays, text columns kept as
strings) and raises :class:`saa.core.errors.InputError` naming the file on bad input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..io.table import read_columns, read_json_object
from ..io.flight import Truth

DETECTION_COLUMNS = ("frame", "time_s", "x", "y", "score")
CANDIDATE_COLUMNS = ("frame", "time_s", "x", "y", "score", "statistic")
TRACK_COLUMNS = ("frame", "time_s", "track_id", "x", "y")
ALERT_COLUMNS = ("frame", "time_s", "track_id")
TEXT_COLUMNS = ("status", "level", "method", "name")


@dataclass(frozen=True)
class Table:
    """A CSV file as columns: ``num[name]`` float arrays, ``text[name]`` string arrays."""

    num: dict[str, NDArray[np.float64]]
    text: dict[str, NDArray[np.str_]] = field(default_factory=dict)
    path: str = ""

    def __len__(self) -> int:
        for v in self.num.values():
            return len(v)
        return 0

    def __getitem__(self, name: str) -> NDArray[Any]:
        if name in self.num:
            return self.num[name]
        return self.text[name]

    def __contains__(self, name: str) -> bool:
        return name in self.num or name in self.text

    @property
    def frame(self) -> NDArray[np.int64]:
        return self.num["frame"].astype(np.int64)

    @property
    def xy(self) -> NDArray[np.float64]:
        return np.column_stack([self.num["x"], self.num["y"]]) if len(self) else np.zeros((0, 2))

    def select(self, mask: NDArray[np.bool_]) -> "Table":
        return Table({k: v[mask] for k, v in self.num.items()},
                     {k: v[mask] for k, v in self.text.items()}, self.path)

    @classmethod
    def from_columns(cls, **cols: Any) -> "Table":
        """Build a table by hand (tests, the study): numeric arrays, or strings for text columns."""
        num: dict[str, NDArray[np.float64]] = {}
        text: dict[str, NDArray[np.str_]] = {}
        for k, v in cols.items():
            a = np.asarray(v)
            if a.dtype.kind in "USO":
                text[k] = a.astype(str)
            else:
                num[k] = a.astype(float).reshape(-1)
        return cls(num, text)


def read_table(path: str | Path, required: tuple[str, ...]) -> Table:
    """Read a CSV with a header; ``required`` columns must be present and numeric."""
    path = Path(path)
    cols = read_columns(path, required)
    num: dict[str, NDArray[np.float64]] = {}
    text: dict[str, NDArray[np.str_]] = {}
    for h, vals in cols.items():
        if h in TEXT_COLUMNS and h not in required:
            text[h] = np.asarray(vals, dtype=str)
            continue
        try:
            num[h] = np.asarray([float(v) if v not in ("", "nan", "NaN") else math.nan for v in vals],
                                dtype=float)
        except ValueError:
            if h in required:
                bad = next(v for v in vals if not _isnum(v))
                raise InputError(f"{path}: column {h}: not a number: {bad!r}") from None
            text[h] = np.asarray(vals, dtype=str)
    for h in required:
        if h in ("frame", "x", "y", "time_s") and np.isnan(num[h]).any():
            raise InputError(f"{path}: line {int(np.flatnonzero(np.isnan(num[h]))[0]) + 2}: column {h}: empty value")
    for h, v in num.items():
        if np.isinf(v).any():
            raise InputError(f"{path}: line {int(np.flatnonzero(np.isinf(v))[0]) + 2}: column {h}: not finite")
    if "frame" in num:
        f = num["frame"]
        bad = np.flatnonzero(~np.isnan(f) & ((f < 0) | (f != np.round(f))))
        if bad.size:
            raise InputError(f"{path}: line {int(bad[0]) + 2}: column frame: not a frame number: {f[bad[0]]:g}")
    return Table(num, text, str(path))


def _isnum(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return v in ("", "nan", "NaN")


@dataclass(frozen=True)
class Results:
    """One results folder, read. Absent optional files are ``None``."""

    path: Path
    detections: Table
    candidates: Table | None
    tracks: Table | None
    alerts: Table | None
    run: dict[str, Any]

    @classmethod
    def read(cls, path: str | Path) -> "Results":
        path = Path(path)
        if not path.is_dir():
            raise InputError(f"{path}: not a results folder")
        det = path / "detections.csv"
        if not det.is_file():
            raise InputError(f"{path}: no detections.csv (is this a results folder of saa run/detect?)")
        opt = {
            "candidates": (path / "candidates.csv", CANDIDATE_COLUMNS),
            "tracks": (path / "tracks.csv", TRACK_COLUMNS),
            "alerts": (path / "alerts.csv", ALERT_COLUMNS),
        }
        tables = {k: read_table(p, req) if p.is_file() else None for k, (p, req) in opt.items()}
        rj = path / "run.json"
        run = read_json_object(rj) if rj.is_file() else {}
        return cls(path, read_table(det, DETECTION_COLUMNS), tables["candidates"], tables["tracks"],
                   tables["alerts"], run)


@dataclass(frozen=True)
class FlightTruth:
    """A flight's truth plus what is needed to turn counts into rates.

    Attributes
    ----------
    truth : Truth
        Per-frame target rows (may be empty: a target-free sky).
    n_frames : int
        Frames in the flight (from ``meta.json``; else from the results or truth).
    fps : float
        Frame rate (frames per second).
    name : str
        The flight folder's name.
    """

    truth: Truth
    n_frames: int
    fps: float
    name: str = ""

    @property
    def hours(self) -> float:
        return self.n_frames / self.fps / 3600.0


def read_flight_truth(path: str | Path, results: Results | None = None) -> FlightTruth:
    """Read truth and frame count / rate for a flight folder (or a ``truth.csv`` path).

    ``n_frames`` and ``fps`` come from the flight's ``meta.json`` when present, else from
    the results' ``run.json`` (``n_frames`` or ``frames``; ``fps`` or ``fps_source``), else from truth (last frame + 1 and
    the median time step). A flight with neither is an error.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    if not path.exists():
        raise InputError(f"{path}: no such flight folder or truth file")
    truth_file = folder / "truth.csv" if path.is_dir() else path
    truth = Truth.read(truth_file) if truth_file.is_file() else None
    if truth is None:
        raise InputError(f"{folder}: no truth.csv (evaluation needs truth; a target-free flight "
                         "has a truth.csv with a header and no rows)")
    mp = folder / "meta.json"
    meta = read_json_object(mp) if mp.is_file() else {}
    run = results.run if results is not None else {}
    n = meta.get("n_frames") or run.get("n_frames") or run.get("frames")
    if not n:
        n_frames_dir = folder / "frames"
        if n_frames_dir.is_dir():
            n = sum(1 for p in n_frames_dir.iterdir() if p.suffix.lower() in (".png", ".tif", ".tiff", ".bmp"))
    if not n and len(truth):
        n = int(truth.frame.max()) + 1
    fps = meta.get("fps") or run.get("fps") or run.get("fps_source")
    if not fps and len(truth) > 1:
        dt = np.diff(np.unique(truth.time_s))
        fi = np.diff(np.unique(truth.frame))
        if dt.size and fi.size == dt.size:
            fps = float(np.median(fi / dt))
    if not n or not fps:
        raise InputError(f"{folder}: cannot tell the number of frames and the frame rate "
                         "(no meta.json with n_frames and fps)")
    check_truth_against(truth, truth_file, int(n), meta, run, str(mp if mp.is_file() else folder),
                        frame_size=_first_frame_size(folder) if results is not None else None)
    return FlightTruth(truth, int(n), float(fps), folder.name)


def _first_frame_size(folder: Path) -> tuple[int, int] | None:
    """(width, height) of a flight folder's first frame, or None."""
    import cv2

    frames = folder / "frames"
    if not frames.is_dir():
        return None
    first = min((p for p in frames.iterdir() if not p.name.startswith(".")), default=None)
    if first is None:
        return None
    img = cv2.imdecode(np.fromfile(first, np.uint8), cv2.IMREAD_UNCHANGED)
    return None if img is None else (int(img.shape[1]), int(img.shape[0]))


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_truth_against(truth: Truth, truth_file: Path, n_frames: int, meta: dict[str, Any],
                        run: dict[str, Any], where: str, frame_size: tuple[int, int] | None = None) -> None:
    """Check that truth belongs to the flight and the results to the same flight.

    Truth frames must lie in ``[0, n_frames)``; the results' frame count (``run.json``
    ``frames``) must equal the flight's, and the results' frame size (``run.json``
    ``camera``) the flight's (``meta.json`` ``camera``, else ``frame_size``: its first frame's).
    """
    if len(truth) and int(truth.frame.max()) >= n_frames:
        i = int(np.argmax(truth.frame))
        raise InputError(f"{truth_file}: line {i + 2}: column frame: {int(truth.frame[i])} is past the flight's "
                         f"last frame {n_frames - 1}")
    rf = run.get("frames")
    if _number(rf) and run.get("frames") != n_frames and meta.get("n_frames") is not None:
        raise InputError(f"{where}: n_frames: the flight has {n_frames} frames but the results cover {int(rf)} "
                         "(results of another flight, or a run cut short with --max-frames)")
    rc, mc = run.get("camera"), meta.get("camera")
    if not isinstance(mc, dict) and frame_size is not None:
        mc = {"width": frame_size[0], "height": frame_size[1]}
    if isinstance(rc, dict) and isinstance(mc, dict):
        for k in ("width", "height"):
            if _number(rc.get(k)) and _number(mc.get(k)) and rc[k] != mc[k]:
                raise InputError(f"{where}: camera.{k}: the flight's frames are {mc.get('width')}x{mc.get('height')} "
                                 f"but the results' {rc.get('width')}x{rc.get('height')} (results of another flight)")
