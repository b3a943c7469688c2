"""The autopilot's state at a frame's capture time: clock offset, latency, interpolation.

The autopilot stamps ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT and SYSTEM_TIME
with its boot clock ``t_b`` (``time_boot_ms``); the companion computer stamps each frame
and each received message with its monotonic clock ``t_l``. A message sent at ``t_b``
arrives at ``t_rx = t_b + c + d``: ``c`` the offset between the clocks, ``d >= d_min`` the
one-way delay (serialisation, radio, queues). The smallest ``t_rx - t_b`` over the last
``window_s`` seconds is the minimum-delay estimate of ``c + d_min``, so

    c_hat = min_window(t_rx - t_b) - d_min                       (link_latency_s = d_min)

and a frame stamped ``t_l`` (exposure ``camera_latency_s`` earlier) is aligned with

    t_b(frame) = t_l - camera_latency_s - c_hat.

The state at ``t_b(frame)`` is interpolated linearly between the samples around it (yaw
on the unwrapped angle, then wrapped to (-pi, pi]); past the last sample it is extrapolated
linearly from the last two for at most ``max_extrapolate_s``; a gap between samples wider
than ``max_gap_s``, a time before the first sample or past the extrapolation limit gives
None (no attitude: the frame is processed without one). A boot time that runs backwards
by more than a second is an autopilot reboot: every buffer and the offset start again.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Sequence

from ..core.frame import Attitude


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (roll, pitch, yaw) of the unit quaternion ``w + xi + yj + zk``
    (MAVLink's ATTITUDE_QUATERNION ``q1..q4``, body to NED).

    Examples
    --------
    >>> [round(v, 6) for v in euler_from_quaternion(math.cos(0.25), 0.0, 0.0, math.sin(0.25))]
    [0.0, 0.0, 0.5]
    """
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(a: float) -> float:
    """``a`` wrapped to (-pi, pi]."""
    b = math.fmod(a + math.pi, 2 * math.pi)
    b = b + 2 * math.pi if b <= 0 else b
    return b - math.pi


class _Series:
    """Samples ``(t_b, values)`` in time order, ``history_s`` seconds of them."""

    def __init__(self, history_s: float, angle: Sequence[int] = ()) -> None:
        self.t: deque[float] = deque()
        self.v: deque[tuple[float, ...]] = deque()
        self.history_s = history_s
        self.angle = tuple(angle)

    def add(self, t: float, values: tuple[float, ...]) -> None:
        if self.t and t <= self.t[-1]:
            if t == self.t[-1]:
                self.v[-1] = values              # the same instant again: the newer value
            return                               # out of order: dropped
        if self.t and self.angle:                # keep the angle columns continuous (unwrapped)
            prev = self.v[-1]
            values = tuple(prev[i] + wrap_pi(v - prev[i]) if i in self.angle else v for i, v in enumerate(values))
        self.t.append(t)
        self.v.append(values)
        while self.t and self.t[0] < t - self.history_s:
            self.t.popleft()
            self.v.popleft()

    def at(self, t: float, max_gap_s: float, max_extrapolate_s: float) -> tuple[float, ...] | None:
        n = len(self.t)
        if n == 0 or t < self.t[0]:
            return None
        j = bisect.bisect_right(self.t, t)           # self.t[j - 1] <= t < self.t[j]
        if j == n:                                   # at or past the last sample
            if t - self.t[-1] > max_extrapolate_s:
                return None
            if n == 1 or t == self.t[-1]:
                out = self.v[-1]
            else:
                t0, t1, v0, v1 = self.t[-2], self.t[-1], self.v[-2], self.v[-1]
                if t1 - t0 > max_gap_s:
                    return None
                a = (t - t1) / (t1 - t0)
                out = tuple(b + a * (b - p) for p, b in zip(v0, v1))
        else:
            t0, t1, v0, v1 = self.t[j - 1], self.t[j], self.v[j - 1], self.v[j]
            if t1 - t0 > max_gap_s:
                return None
            a = (t - t0) / (t1 - t0)
            out = tuple(p + a * (b - p) for p, b in zip(v0, v1))
        return tuple(wrap_pi(v) if i in self.angle else v for i, v in enumerate(out))

    def clear(self) -> None:
        self.t.clear()
        self.v.clear()


class StateBuffer:
    """The autopilot's streamed state, aligned with frames by time (module docstring).

    Thread-safe enough for one writer (the link's receive thread) and one reader (the
    pipeline's loop): every update appends to deques under the interpreter lock.
    """

    def __init__(self, *, camera_latency_s: float = 0.0, link_latency_s: float = 0.0, window_s: float = 30.0,
                 history_s: float = 10.0, max_gap_s: float = 0.5, max_extrapolate_s: float = 0.1) -> None:
        self.camera_latency_s = float(camera_latency_s)
        self.link_latency_s = float(link_latency_s)
        self.window_s = float(window_s)
        self.max_gap_s = float(max_gap_s)
        self.max_extrapolate_s = float(max_extrapolate_s)
        self.attitude = _Series(history_s, angle=(2,))
        self.position = _Series(history_s)           # lat_deg, lon_deg, alt_m, vn, ve, vd (m/s)
        self.utc = _Series(history_s)                # unix seconds
        self._mins: deque[tuple[float, float]] = deque()  # (t_rx, t_rx - t_b): a sliding minimum
        self.last_boot_s = -math.inf
        self.reboots = 0

    # ------------------------------------------------------------------ clock
    def observe(self, t_boot_s: float, t_rx_s: float) -> None:
        """A message stamped ``t_boot_s`` arrived at ``t_rx_s`` (local monotonic)."""
        if t_boot_s < self.last_boot_s - 1.0:         # the autopilot rebooted
            self.reboots += 1
            for s in (self.attitude, self.position, self.utc):
                s.clear()
            self._mins.clear()
        self.last_boot_s = max(t_boot_s, self.last_boot_s) if self._mins else t_boot_s
        d = t_rx_s - t_boot_s
        while self._mins and self._mins[-1][1] >= d:  # monotonic deque: the front is the minimum
            self._mins.pop()
        self._mins.append((t_rx_s, d))
        while self._mins[0][0] < t_rx_s - self.window_s:
            self._mins.popleft()

    @property
    def offset_s(self) -> float | None:
        """``c_hat``: local minus boot clock (None before the first message)."""
        return self._mins[0][1] - self.link_latency_s if self._mins else None

    def boot_time(self, t_local_s: float) -> float | None:
        """The autopilot boot time of a frame stamped ``t_local_s``."""
        c = self.offset_s
        return None if c is None else t_local_s - self.camera_latency_s - c

    # ------------------------------------------------------------------ samples
    def add_attitude(self, t_boot_s: float, roll: float, pitch: float, yaw: float, t_rx_s: float) -> None:
        self.observe(t_boot_s, t_rx_s)
        self.attitude.add(t_boot_s, (roll, pitch, yaw))

    def add_position(self, t_boot_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                     vn: float, ve: float, vd: float, t_rx_s: float) -> None:
        self.observe(t_boot_s, t_rx_s)
        self.position.add(t_boot_s, (lat_deg, lon_deg, alt_m, vn, ve, vd))

    def add_time(self, t_boot_s: float, unix_s: float, t_rx_s: float) -> None:
        self.observe(t_boot_s, t_rx_s)
        if unix_s > 0:                                 # 0: the autopilot has no UTC yet
            self.utc.add(t_boot_s, (unix_s,))

    # ------------------------------------------------------------------ queries
    def attitude_at(self, t_local_s: float) -> Attitude | None:
        tb = self.boot_time(t_local_s)
        v = None if tb is None else self.attitude.at(tb, self.max_gap_s, self.max_extrapolate_s)
        return None if v is None else Attitude(*v)

    def position_at(self, t_local_s: float) -> tuple[float, ...] | None:
        """(lat_deg, lon_deg, alt_m, vn, ve, vd) at the frame, or None."""
        tb = self.boot_time(t_local_s)
        return None if tb is None else self.position.at(tb, self.max_gap_s * 2, self.max_extrapolate_s * 2)

    def latest_position(self, t_local_s: float, max_age_s: float = 1.0) -> tuple[float, ...] | None:
        """The newest position sample if it is at most ``max_age_s`` older than ``t_local_s``."""
        tb = self.boot_time(t_local_s)
        p = self.position
        if tb is None or not p.t or tb - p.t[-1] > max_age_s:
            return None
        return p.v[-1]

    def utc_at(self, t_local_s: float) -> float | None:
        """UTC (unix seconds) at the frame: the last SYSTEM_TIME carried forward on the boot clock."""
        tb = self.boot_time(t_local_s)
        if tb is None or not self.utc.t:
            return None
        j = max(0, bisect.bisect_right(self.utc.t, tb) - 1)
        return self.utc.v[j][0] + (tb - self.utc.t[j])


__all__ = ["StateBuffer", "euler_from_quaternion", "wrap_pi"]
