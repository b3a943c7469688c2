"""The autopilot link over MAVLink (pymavlink): state in, COLLISION and avoidance out.

In: ATTITUDE (or ATTITUDE_QUATERNION), GLOBAL_POSITION_INT and SYSTEM_TIME from the
vehicle (the first HEARTBEAT whose autopilot is not MAV_AUTOPILOT_INVALID names it), kept
in a :class:`saa.onboard.align.StateBuffer`; :class:`LinkedSource` gives each frame the
attitude at its capture time, in place of a ``state.csv``.

Out, from :meth:`MavlinkLink.__call__` (a per-frame observer of the run):

- COLLISION (247) for every track at warning level (or advisory too: ``collision_level``),
  at most ``collision_hz`` per track: ``src`` MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT (the
  closest of the two sources MAVLink names), ``id`` = track id, ``threat_level`` HIGH (LOW
  for an advisory), ``action`` MOVE_HORIZONTALLY / ASCEND_OR_DESCEND
  while a command is active (REPORT otherwise), ``time_to_minimum_delta`` the time to
  collision when known (NaN otherwise, as are the unknown miss distances);
- with ``avoid``: the avoidance command through the guided interface
  (:mod:`saa.onboard.guided`: DO_SET_MODE to GUIDED / OFFBOARD, then
  SET_POSITION_TARGET_GLOBAL_INT at ``setpoint_hz``), and DO_SET_MODE back to the mission
  (AUTO / AUTO.MISSION) when the command goes inactive;
- HEARTBEAT (onboard controller) at 1 Hz, from the I/O thread; its system status is
  CRITICAL while no frame has been processed for a second.

All sending and receiving happens on one I/O thread; the observer only queues. Failsafe:
no HEARTBEAT from the vehicle for ``timeout_s`` (link lost) or a burst of undecodable
bytes (garbled: over half of ``garble_window`` consecutive messages bad) prints one
warning line, stops every command (no setpoint, no mode change) and lets processing go
on; a good stream again prints one line and commands resume. Any byte stream is parsed
without raising (pymavlink's robust parsing; the I/O loop catches the rest).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from collections import Counter, deque
from typing import Any, Iterator, TextIO

from ..core.errors import InputError
from ..core.frame import Frame
from ..io.source import CameraSource, Source
from .align import StateBuffer, euler_from_quaternion
from .guided import Guided

#: Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
COMPANION_COMPID = 191


def _mavutil() -> Any:
    try:
        from pymavlink import mavutil
    except ImportError:                              # pragma: no cover - optional extra
        raise InputError("--mavlink needs pymavlink (pip install 'saa[onboard]')") from None
    return mavutil


def connect(url: str, *, sysid: int = 1, compid: int = COMPANION_COMPID) -> Any:
    """A pymavlink connection for ``url`` (``udpin:HOST:PORT``, ``udpout:``, ``tcp:``, a serial
    device); a port in use, a refused connection or a missing device is an :class:`InputError`."""
    mavutil = _mavutil()
    try:
        return mavutil.mavlink_connection(url, source_system=sysid, source_component=compid, robust_parsing=True,
                                          retries=1, reconnect_delay=0.2, autoreconnect=url.startswith("tcp:"))
    except OSError as exc:
        why = "port in use" if getattr(exc, "errno", None) == 98 else (exc.strerror or str(exc))
        raise InputError(f"mavlink {url}: cannot open ({why})") from None
    except (ValueError, IndexError) as exc:
        raise InputError(f"mavlink {url}: not a connection string ({exc})") from None
    except Exception as exc:                         # pymavlink raises plain exceptions too
        raise InputError(f"mavlink {url}: cannot open ({exc})") from None


class MavlinkLink:
    """The link (module docstring). :meth:`start` waits for the vehicle; :meth:`close` ends it.

    Parameters
    ----------
    url : str
        pymavlink connection string.
    avoid : bool
        Send the avoidance commands (else COLLISION messages and HEARTBEAT only).
    state : StateBuffer, optional
        The alignment of the state with the frames (latencies, limits).
    timeout_s : float
        No vehicle HEARTBEAT for this long: the link is lost.
    wait_s : float
        :meth:`start` waits this long for the vehicle's first HEARTBEAT (else InputError).
    collision_hz, setpoint_hz, heartbeat_hz : float
        Rate bounds of the messages sent.
    collision_level : {"warning", "advisory"}
        The lowest alert level reported by COLLISION (threat level HIGH for a warning,
        LOW for an advisory): a platform that acts on advisories reports them too.
    lead_s : float
        The position target lies this many seconds ahead along the commanded course.
    """

    def __init__(self, url: str, *, avoid: bool = False, state: StateBuffer | None = None, timeout_s: float = 3.0,
                 wait_s: float = 10.0, collision_hz: float = 2.0, setpoint_hz: float = 5.0, heartbeat_hz: float = 1.0,
                 lead_s: float = 10.0, sysid: int = 1, log: TextIO | None = None, garble_window: int = 20,
                 collision_level: str = "warning") -> None:
        if collision_level not in ("warning", "advisory"):
            raise ValueError(f"collision_level must be 'warning' or 'advisory', got {collision_level!r}")
        self.collision_levels = ("warning",) if collision_level == "warning" else ("warning", "advisory")
        self.url = url
        self.avoid = avoid
        self.state = state or StateBuffer()
        self.timeout_s, self.wait_s = float(timeout_s), float(wait_s)
        self.collision_dt = 1.0 / collision_hz
        self.heartbeat_dt = 1.0 / heartbeat_hz
        self.sysid = sysid
        self.log = log or sys.stderr
        self.guided = Guided(setpoint_hz=setpoint_hz, lead_s=lead_s)
        self.received: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self.bad = 0
        self.last_bad = ""
        self.losses = 0
        self.vehicle: tuple[int, int] | None = None
        self.vehicle_info: dict[str, int] = {}
        self.healthy = False
        self._recent: deque[bool] = deque(maxlen=garble_window)
        self._garbled = False
        self._last_hb_rx = -math.inf
        self._last_collision: dict[int, float] = {}
        self._last_frame = -math.inf
        self._out: deque[tuple[str, dict[str, Any]]] = deque(maxlen=256)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self._t_start = time.monotonic()

    # ------------------------------------------------------------------ life
    def start(self) -> "MavlinkLink":
        """Open the connection, start the I/O thread, wait for the vehicle's HEARTBEAT."""
        self._conn = connect(self.url, sysid=self.sysid)
        self._t_start = time.monotonic()
        self._thread = threading.Thread(target=self._io, name="saa-mavlink", daemon=True)
        self._thread.start()
        t_end = time.monotonic() + self.wait_s
        while self.vehicle is None and time.monotonic() < t_end:
            time.sleep(0.02)
        if self.vehicle is None:
            self.close()
            raise InputError(f"mavlink {self.url}: no HEARTBEAT from an autopilot in {self.wait_s:g} s (unreachable?)")
        return self

    def close(self) -> dict[str, Any]:
        """Return to the mission if avoiding, stop the thread, close; the link's figures."""
        if self._thread is not None and self.healthy and self.guided.avoiding:
            self._queue_all(self.guided.release(self.vehicle_info))
            time.sleep(0.2)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:
                pass
        return self.stats()

    def stats(self) -> dict[str, Any]:
        wall = max(time.monotonic() - self._t_start, 1e-9)
        return {"url": self.url, "wall_s": round(wall, 3), "received": dict(self.received), "sent": dict(self.sent),
                "sent_per_s": {k: round(v / wall, 2) for k, v in self.sent.items()},
                "received_per_s": {k: round(v / wall, 2) for k, v in self.received.items()},
                "bad_messages": self.bad, "link_losses": self.losses, "reboots": self.state.reboots}

    # ------------------------------------------------------------------ the loop's side
    def __call__(self, frame: Frame, result: Any) -> None:
        """Queue this frame's COLLISION messages and (with ``avoid``) the guided commands."""
        now = time.monotonic()
        self._last_frame = now
        cmd = result.command
        for a in result.alerts:
            last = self._last_collision.get(a.track_id, -math.inf)
            if a.level not in self.collision_levels or now - last < self.collision_dt:
                continue
            self._last_collision[a.track_id] = now
            # MAV_COLLISION_ACTION: REPORT (1), ASCEND_OR_DESCEND (2), MOVE_HORIZONTALLY (3)
            action = 1 if not cmd.active else (3 if abs(cmd.heading_cmd_deg) > 0 else 2 if cmd.climb_cmd_mps else 1)
            ttc = a.ttc_s if a.ttc_s is not None and math.isfinite(a.ttc_s) else math.nan
            self._out.append(("collision", dict(src=1, id=int(a.track_id), action=action,
                                                threat_level=2 if a.level == "warning" else 1,
                                                time_to_minimum_delta=float(ttc), altitude_minimum_delta=math.nan,
                                                horizontal_minimum_delta=math.nan)))
        if self.avoid and self.healthy and self.vehicle is not None:
            pos = self.state.latest_position(now, max_age_s=1.0)
            self._queue_all(self.guided.step(now, cmd, pos, self.vehicle_info))
        elif not self.healthy:
            self.guided.forget()                      # commands stop; a new conflict starts afresh

    def _queue_all(self, msgs: list[tuple[str, dict[str, Any]]]) -> None:
        self._out.extend(msgs)

    # ------------------------------------------------------------------ the I/O thread
    def _io(self) -> None:
        last_hb = -math.inf
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if now - last_hb >= self.heartbeat_dt:
                    last_hb = now
                    self._send("heartbeat", self._heartbeat(now))
                while self._out:
                    kind, fields = self._out.popleft()
                    self._send(kind, fields)
                msg = self._conn.recv_match(blocking=True, timeout=0.02)
                while msg is not None:
                    self._receive(msg, time.monotonic())
                    msg = self._conn.recv_match(blocking=False)
            except Exception as exc:                  # never let a byte stream end the thread
                self._note_bad(f"{type(exc).__name__}: {exc}")
                time.sleep(0.01)
            self._health(time.monotonic())

    def _heartbeat(self, now: float) -> dict[str, Any]:
        ok = now - self._last_frame < 1.0
        return dict(type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4 if ok else 5)

    def _send(self, kind: str, fields: dict[str, Any]) -> None:
        mav = self._conn.mav
        if kind in ("set_position_target_global_int", "command_long"):
            if self.vehicle is None:
                return
            fields = dict(fields, target_system=self.vehicle[0], target_component=self.vehicle[1])
            if kind == "set_position_target_global_int":
                fields["time_boot_ms"] = int((time.monotonic() - self._t_start) * 1e3) & 0xFFFFFFFF
        getattr(mav, kind + "_send")(**fields)
        self.sent[kind.upper()] += 1

    def _receive(self, msg: Any, t_rx: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._note_bad(getattr(msg, "reason", "bad data"))
            return
        self._recent.append(True)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if self.vehicle is None and msg.autopilot != 8 and src[1] != COMPANION_COMPID:
                self.vehicle = src
            if src == self.vehicle:
                self._last_hb_rx = t_rx
                self.vehicle_info = {"autopilot": int(msg.autopilot), "type": int(msg.type),
                                     "custom_mode": int(msg.custom_mode), "base_mode": int(msg.base_mode)}
        if src != self.vehicle:
            return
        self.received[kind] += 1
        s = self.state
        if kind == "ATTITUDE":
            s.add_attitude(msg.time_boot_ms * 1e-3, msg.roll, msg.pitch, msg.yaw, t_rx)
        elif kind == "ATTITUDE_QUATERNION":
            s.add_attitude(msg.time_boot_ms * 1e-3, *euler_from_quaternion(msg.q1, msg.q2, msg.q3, msg.q4), t_rx)
        elif kind == "GLOBAL_POSITION_INT":
            s.add_position(msg.time_boot_ms * 1e-3, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                           msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2, t_rx)
        elif kind == "SYSTEM_TIME":
            s.add_time(msg.time_boot_ms * 1e-3, msg.time_unix_usec * 1e-6, t_rx)
        elif kind == "COMMAND_ACK":
            self.guided.ack(int(msg.command), int(msg.result))

    def _note_bad(self, why: str) -> None:
        self.bad += 1
        self.last_bad = why
        self._recent.append(False)

    def _health(self, now: float) -> None:
        r = self._recent
        garbled = len(r) == r.maxlen and sum(1 for x in r if not x) > len(r) // 2
        if garbled != self._garbled:
            self._garbled = garbled
        alive = now - self._last_hb_rx <= self.timeout_s
        ok = alive and not garbled
        if ok != self.healthy:
            if not ok and self.vehicle is not None:
                self.losses += 1
                why = "garbled messages" if garbled else f"no HEARTBEAT for {self.timeout_s:g} s"
                print(f"saa: warning: mavlink {self.url}: link lost ({why}); avoidance commands stopped, "
                      "processing goes on", file=self.log, flush=True)
            elif ok and self.losses:
                print(f"saa: mavlink {self.url}: link restored", file=self.log, flush=True)
            self.healthy = ok


class LinkedSource(Source):
    """``source``'s frames with the attitude the link gives at their capture time.

    The capture time is the source's ``capture_time(frame)`` when it has one (a simulated
    camera knows it), else the local monotonic time at which the frame was read. The
    source's own ``state.csv`` is not used (``state`` is None): the link replaces it.
    """

    def __init__(self, source: Source, link: MavlinkLink) -> None:
        self.inner = source
        self.link = link
        self.path = source.path
        self.meta = source.meta
        self.fps = source.fps
        self.n_frames = source.n_frames
        self.state = None
        self.live = isinstance(source, CameraSource) or bool(getattr(source, "live", False))
        self.no_attitude = 0
        self.captures: dict[int, float] = {}         # frame index -> capture time (the last 64)

    @property
    def skipped(self) -> list[str]:  # type: ignore[override]
        return self.inner.skipped

    @property
    def dropped(self) -> int:
        return int(getattr(self.inner, "dropped", 0))

    def frame_size(self) -> tuple[int, int]:
        return self.inner.frame_size()

    def camera(self, hfov_deg: float | None = None) -> Any:
        return self.inner.camera(hfov_deg)

    def __iter__(self) -> Iterator[Frame]:
        stamp = getattr(self.inner, "capture_time", None)
        for frame in self.inner:
            t = stamp(frame) if stamp is not None else time.monotonic()
            att = self.link.state.attitude_at(t)
            if att is None:
                self.no_attitude += 1
            self.captures[frame.index] = t
            if len(self.captures) > 64:
                self.captures.pop(next(iter(self.captures)))
            yield dataclasses.replace(frame, attitude=att)

    def extras(self, frame: Frame) -> dict[str, float]:
        """The link's state columns for a recording (:data:`saa.onboard.recorder.LINK_EXTRA`)."""
        t = self.captures.get(frame.index)
        s = self.link.state
        p = s.position_at(t) if t is not None else None
        u = s.utc_at(t) if t is not None else None
        keys = ("lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps")
        out = dict(zip(keys, p)) if p is not None else {}
        out["utc_s"] = u if u is not None else math.nan
        return out


__all__ = ["MavlinkLink", "LinkedSource", "connect", "COMPANION_COMPID"]
