"""The platform's state per frame (``state.csv``): attitude, time and any extra columns.

Read by :class:`StateLog.read` (one line naming the file, line and column for every fault), looked
up by frame (:meth:`StateLog.at_frame`) or interpolated in time (:meth:`StateLog.at_time`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError
from ..core.frame import Attitude
from .table import read_columns

STATE_REQUIRED = ("frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad")


@dataclass(frozen=True)
class StateLog:
    """Platform state per frame from ``state.csv`` (attitude in radians).

    Attributes
    ----------
    frame : (N,) int64
    time_s, roll, pitch, yaw : (N,) float64
    extra : dict of str to (N,) float64
        Optional columns (lat_deg, lon_deg, alt_m, vn_mps, ...).
    """

    frame: NDArray[np.int64]
    time_s: NDArray[np.float64]
    roll: NDArray[np.float64]
    pitch: NDArray[np.float64]
    yaw: NDArray[np.float64]
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    path: str = "state.csv"
    #: Intervals (start, end) in seconds with no rows, set by :meth:`check_covers`.
    gaps: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "_yaw_unwrapped", np.unwrap(self.yaw))

    @classmethod
    def read(cls, path: str | Path) -> "StateLog":
        """Read and validate a state log; NaN, gaps in columns or bad numbers are errors."""
        path = Path(path)
        raw = read_columns(path, STATE_REQUIRED, what="state log")
        cols: dict[str, list[float]] = {}
        for h, vals in raw.items():
            out = []
            for i, c in enumerate(vals):
                try:
                    v = float(c)
                except ValueError:
                    raise InputError(f"{path}: line {i + 2}: column {h}: not a number: {c!r}") from None
                if not math.isfinite(v) and h in STATE_REQUIRED:
                    raise InputError(f"{path}: line {i + 2}: column {h}: {c} is not a finite number")
                out.append(v)
            cols[h] = out
        if not cols["frame"]:
            raise InputError(f"{path}: no rows")
        frame_f = np.asarray(cols["frame"])
        bad = np.flatnonzero(frame_f != np.round(frame_f))
        if bad.size:
            raise InputError(f"{path}: line {bad[0] + 2}: column frame: not an integer: {frame_f[bad[0]]:g}")
        fr = frame_f.astype(np.int64)
        t = np.asarray(cols["time_s"])
        for name, v in (("frame", fr), ("time_s", t)):
            back = np.flatnonzero(np.diff(v) <= 0)
            if back.size:
                raise InputError(f"{path}: line {back[0] + 3}: column {name}: must be strictly increasing "
                                 f"({v[back[0] + 1]:g} after {v[back[0]]:g})")
        extra = {h: np.asarray(v) for h, v in cols.items() if h not in STATE_REQUIRED}
        return cls(fr, t, np.asarray(cols["roll_rad"]),
                   np.asarray(cols["pitch_rad"]), np.asarray(cols["yaw_rad"]), extra, str(path))

    def check_covers(self, t_first: float, t_last: float, fps: float) -> list[tuple[float, float]]:
        """Check that the log covers the frames' times ``[t_first, t_last]`` (within one frame
        period at each end); return its gaps: intervals between consecutive rows longer than
        :meth:`gap_tolerance_s`, where :meth:`at_time` answers None (the frames there are not
        stabilised inertially).

        Raises
        ------
        InputError
            The log starts after the first frame or ends before the last one.
        """
        period = 1.0 / fps
        if self.time_s[0] > t_first + period or self.time_s[-1] < t_last - period:
            raise InputError(f"{self.path}: covers {self.time_s[0]:.3f}-{self.time_s[-1]:.3f} s "
                             f"but the frames run {t_first:.3f}-{t_last:.3f} s")
        tol = self.gap_tolerance_s(fps)
        dt = np.diff(self.time_s)
        idx = np.flatnonzero(dt > tol)
        gaps = [(float(self.time_s[i]), float(self.time_s[i + 1])) for i in idx]
        object.__setattr__(self, "gaps", tuple(gaps))
        return gaps

    def gap_tolerance_s(self, fps: float) -> float:
        """The longest interval between rows that is interpolated across: two frame periods,
        or three of the log's median row intervals, whichever is longer."""
        dt = np.diff(self.time_s)
        med = float(np.median(dt)) if dt.size else 0.0
        return max(2.0 / fps, 3.0 * med)

    def at_frame(self, index: int) -> Attitude | None:
        """The attitude logged for frame ``index`` (None if that frame has no row)."""
        i = int(np.searchsorted(self.frame, index))
        if i < len(self.frame) and self.frame[i] == index:
            return Attitude(float(self.roll[i]), float(self.pitch[i]), float(self.yaw[i]))
        return None

    def at_time(self, t: float) -> Attitude | None:
        """Attitude linearly interpolated at time ``t`` (yaw unwrapped first); None inside a
        gap of the log (:meth:`check_covers`)."""
        for a, b in self.gaps:
            if a < t < b:
                return None
        yaw = self._yaw_unwrapped  # type: ignore[attr-defined]
        return Attitude(float(np.interp(t, self.time_s, self.roll)),
                        float(np.interp(t, self.time_s, self.pitch)),
                        float(np.interp(t, self.time_s, yaw)))
