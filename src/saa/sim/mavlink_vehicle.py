"""A simulated MAVLink vehicle and the camera that flies on it (outside the flight core).

The vehicle (:class:`MavVehicle`, ``python -m saa.sim.mavlink_vehicle``) flies the own-ship
of an encounter (:class:`saa.sim.ownship.OwnShip`) in real time, announces itself as an
ArduPilot fixed wing (or PX4 with ``--px4``) and streams ATTITUDE (50 Hz),
GLOBAL_POSITION_INT (25 Hz), SYSTEM_TIME and HEARTBEAT (1 Hz). It obeys DO_SET_MODE
(GUIDED / OFFBOARD or AUTO / AUTO.MISSION, acknowledged) and, in the guided mode,
SET_POSITION_TARGET_GLOBAL_INT: it steers for the target (heading to it, climb to its
altitude over the time to reach it); in the mission mode it flies the encounter's planned
course, level. Its boot clock starts at the first HEARTBEAT of a companion computer
(component 191), so encounter time is boot time. At the end it writes a JSON log: its
path, its modes, and every message it received with the time.

:class:`LinkedSimCamera` is the camera on that aircraft for the companion's side: each
frame ``k`` is rendered (:class:`saa.sim.Simulator`, the intruder on its encounter path) from
the vehicle's position and attitude as the link reports them at the frame's capture time,
``k / fps`` on the vehicle's clock; a frame whose time has passed is skipped, as a real
camera's would be.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..core.frame import Frame
from ..io.source import Source
from .encounter import Scenario, make_ownship, planned_heading_cmd, scenario_from_dict
from .ownship import OwnShip
from .simulator import Simulator

REF_LAT_DEG, REF_LON_DEG = 56.6745, 12.8578      # Halmstad: the flat-earth origin of NED
EARTH_R_M = 6_371_000.0


def ned_to_geo(p: Any) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m AMSL) of a NED position about the reference (flat earth)."""
    lat = REF_LAT_DEG + math.degrees(p[0] / EARTH_R_M)
    lon = REF_LON_DEG + math.degrees(p[1] / (EARTH_R_M * math.cos(math.radians(REF_LAT_DEG))))
    return lat, lon, float(-p[2])


def geo_to_ned(lat: float, lon: float, alt: float) -> np.ndarray:
    n = math.radians(lat - REF_LAT_DEG) * EARTH_R_M
    e = math.radians(lon - REF_LON_DEG) * EARTH_R_M * math.cos(math.radians(REF_LAT_DEG))
    return np.array([n, e, -alt])


class MavVehicle:
    """The vehicle (module docstring)."""

    def __init__(self, scenario: Scenario, url: str, *, px4: bool = False, att_hz: float = 50.0,
                 pos_hz: float = 25.0) -> None:
        self.scn = scenario
        self.url = url
        self.autopilot = 12 if px4 else 3
        self.guided_mode, self.mission_mode = ((6 << 16), (4 << 16) | (4 << 24)) if px4 else (15, 10)
        self.mode = self.mission_mode
        self.ship: OwnShip = make_ownship(scenario)
        self.att_dt, self.pos_dt = 1.0 / att_hz, 1.0 / pos_hz
        self.target: tuple[float, float, float] | None = None
        self.log: dict[str, Any] = {"t": [], "ned": [], "modes": [], "rx": {}, "collision_ids": []}

    def run(self, max_wall_s: float = 120.0, linger_s: float = 1.5) -> dict[str, Any]:
        """Fly until the encounter's end, and ``linger_s`` more (still listening, not logged)."""
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(self.url, source_system=1, source_component=1)
        mav = conn.mav
        wall0 = time.monotonic()
        t0: float | None = None
        last = {"att": -1.0, "pos": -1.0, "hb": -math.inf, "time": -math.inf}
        prev_att = self.ship.attitude()
        t_prev = 0.0
        while time.monotonic() - wall0 < max_wall_s:
            now = time.monotonic()
            t = 0.0 if t0 is None else now - t0
            if t0 is not None:
                self._advance(t - t_prev, t)
                t_prev = t
                if t <= self.scn.duration_s:
                    self.log["t"].append(round(t, 4))
                    self.log["ned"].append([float(v) for v in self.ship.position])
                elif t >= self.scn.duration_s + linger_s:
                    break
            boot_ms = int(t * 1e3)
            if now - last["hb"] >= 1.0:
                last["hb"] = now
                mav.heartbeat_send(1, self.autopilot, 1 | 128, self.mode, 4)
            if t0 is not None and t - last["att"] >= self.att_dt:
                last["att"] = t
                r, p, y = self.ship.attitude()
                mav.attitude_send(boot_ms, r, p, y, (r - prev_att[0]) / self.att_dt, (p - prev_att[1]) / self.att_dt,
                                  self.ship.turn_rate)
                prev_att = (r, p, y)
            if t0 is not None and t - last["pos"] >= self.pos_dt:
                last["pos"] = t
                lat, lon, alt = ned_to_geo(self.ship.position)
                v = self.ship.velocity
                mav.global_position_int_send(boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(alt * 1e3),
                                             int(alt * 1e3), int(v[0] * 100), int(v[1] * 100), int(v[2] * 100),
                                             int(math.degrees(self.ship.heading) % 360 * 100))
            if t0 is not None and now - last["time"] >= 1.0:
                last["time"] = now
                mav.system_time_send(int(time.time() * 1e6), boot_ms)
            msg = conn.recv_match(blocking=True, timeout=0.005)
            while msg is not None:
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 191 and t0 is None:
                    t0 = time.monotonic()
                self._handle(msg, mav, 0.0 if t0 is None else time.monotonic() - t0)
                msg = conn.recv_match(blocking=False)
        conn.close()
        return self.log

    def _advance(self, dt: float, t: float) -> None:
        if dt <= 0:
            return
        if self.mode == self.guided_mode and self.target is not None:
            p = geo_to_ned(*self.target)
            d = p - self.ship.position
            dist = float(np.hypot(d[0], d[1]))
            heading = math.atan2(d[1], d[0]) if dist > 1.0 else self.ship.heading
            climb = float(-d[2]) / max(dist / self.ship.speed, 1.0)
            self.ship.step(dt, heading, climb)
        else:
            self.ship.step(dt, planned_heading_cmd(self.scn, t), 0.0)

    def _handle(self, msg: Any, mav: Any, t: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or msg.get_srcComponent() != 191:
            return
        self.log["rx"].setdefault(kind, []).append(round(t, 4))
        if kind == "COLLISION":
            self.log["collision_ids"].append(int(msg.id))
            self.log.setdefault("collisions", []).append([round(t, 4), int(msg.id), int(msg.threat_level),
                                                          int(msg.action), float(msg.time_to_minimum_delta)])
        elif kind == "COMMAND_LONG" and msg.command == 176:
            mode = int(msg.param2) if self.autopilot == 3 else (int(msg.param2) << 16) | (int(msg.param3) << 24)
            ok = mode in (self.guided_mode, self.mission_mode)
            if ok and mode != self.mode:
                self.mode = mode
                self.log["modes"].append([round(t, 4), "guided" if mode == self.guided_mode else "mission"])
            mav.command_ack_send(176, 0 if ok else 4)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT" and self.mode == self.guided_mode:
            self.target = (msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt))


class MirroredOwnShip(OwnShip):
    """An own-ship whose state is set from outside (the link), not by its own dynamics."""

    def set_state(self, pos: np.ndarray, vel: np.ndarray, roll: float, pitch: float, yaw: float) -> None:
        self.position = np.asarray(pos, float)
        self._vel = np.asarray(vel, float)
        self._att = (roll, pitch, yaw)
        self.heading = yaw
        self.bank = roll

    @property
    def velocity(self) -> np.ndarray:  # type: ignore[override]
        return getattr(self, "_vel", np.zeros(3))

    def attitude(self) -> tuple[float, float, float]:
        return getattr(self, "_att", (0.0, 0.0, self.heading))

    def step(self, dt: float, heading_cmd_rad: float | None = None, climb_cmd_mps: float | None = None) -> None:
        pass                                         # the vehicle flies; this one only mirrors it


class LinkedSimCamera(Source):
    """The camera on the simulated vehicle (module docstring). ``state``: the link's
    :class:`saa.onboard.align.StateBuffer` (anything with ``offset_s``, ``boot_time``,
    ``attitude_at`` and ``position_at``)."""

    def __init__(self, scenario: Scenario, state: Any, *, seed: int = 0, settle_s: float = 0.03) -> None:
        self.scn = scenario
        self.link_state = state
        self.sim = Simulator(scenario, seed=seed)
        own = make_ownship(scenario)
        self.sim.ownship = MirroredOwnShip(own.position, own.speed, own.heading, limits=scenario.ownship_limits)
        self.path = Path(f"sim:{scenario.name}")
        self.meta = dict(self.sim.meta)
        self.fps = scenario.fps
        self.n_frames = scenario.n_frames
        self.state = None
        self.live = True                              # a camera: one frame of look-ahead (saa.runner.job)
        self.skipped = []
        self.dropped = 0
        self.settle_s = settle_s
        self._capture: dict[int, float] = {}

    def frame_size(self) -> tuple[int, int]:
        return self.sim.camera.width, self.sim.camera.height

    def camera(self, hfov_deg: float | None = None) -> Any:
        return self.sim.camera

    def capture_time(self, frame: Frame) -> float:
        return self._capture[frame.index]

    def __iter__(self) -> Iterator[Frame]:
        dt = 1.0 / self.scn.fps
        st = self.link_state
        k_prev = -1
        while True:
            c = st.offset_s
            if c is None:
                time.sleep(0.01)
                continue
            k = max(k_prev + 1, int(math.ceil(st.boot_time(time.monotonic()) / dt)))
            if k >= self.scn.n_frames:
                return
            t_local = k * dt + c
            pause = t_local + self.settle_s - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            att, pos = st.attitude_at(t_local), st.position_at(t_local)
            if att is None or pos is None:
                self.dropped += 1
                k_prev = k
                continue
            self.dropped += k - k_prev - 1
            k_prev = k
            ned = geo_to_ned(*pos[:3])
            self.sim.ownship.set_state(ned, np.asarray(pos[3:6]), att.roll, att.pitch, att.yaw)
            self.sim.index = k
            frame, _ = self.sim.step(None)
            self._capture[k] = t_local
            yield frame


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m saa.sim.mavlink_vehicle", description=__doc__.split("\n")[0])
    p.add_argument("--url", required=True, help="pymavlink connection string (e.g. udpout:127.0.0.1:14550)")
    p.add_argument("--scenario", required=True, help="scenario JSON (Scenario.to_dict)")
    p.add_argument("--log", required=True, help="where to write the JSON log")
    p.add_argument("--px4", action="store_true", help="announce PX4 (OFFBOARD) instead of ArduPilot (GUIDED)")
    p.add_argument("--max-wall-s", type=float, default=120.0)
    a = p.parse_args(argv)
    scn = scenario_from_dict(json.loads(Path(a.scenario).read_text()))
    log = MavVehicle(scn, a.url, px4=a.px4).run(a.max_wall_s)
    Path(a.log).write_text(json.dumps(log))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
