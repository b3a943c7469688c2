"""The avoidance command through the autopilot's guided interface (ArduPilot and PX4).

A :class:`saa.core.types.Command` is a heading change relative to the course flown when
the conflict began (``heading_cmd_deg``, positive right) and a climb rate. It goes out as

1. COMMAND_LONG ``MAV_CMD_DO_SET_MODE`` (176) into the guided mode, once per conflict;
2. SET_POSITION_TARGET_GLOBAL_INT (86) at ``setpoint_hz``, ``MAV_FRAME_GLOBAL_INT`` (AMSL):
   the point ``lead_s`` seconds ahead along ``psi = course_0 + heading_cmd`` at the
   ground speed ``V`` (at least 5 m/s), flat earth about the vehicle
   (``dlat = V lead cos(psi) / R``, ``dlon = V lead sin(psi) / (R cos(lat))``), altitude
   ``alt + climb * lead``, and the velocity ``(V cos psi, V sin psi, -climb)``;
3. ``MAV_CMD_DO_SET_MODE`` back to the mission when the command goes inactive (also when
   the link came back after a loss during a conflict that has ended meanwhile).

========================  ====================  =====================  ==========================
autopilot (HEARTBEAT)     guided mode           mission mode           setpoint fields used
========================  ====================  =====================  ==========================
ArduPilot Plane (type 1)  GUIDED (custom 15)    AUTO (custom 10)       position (type_mask 3576)
ArduPilot Copter, others  GUIDED (custom 4)     AUTO (custom 3)        position + velocity (3520)
PX4 (autopilot 12)        OFFBOARD (main 6)     AUTO.MISSION (4, 4)    position + velocity (3520)
========================  ====================  =====================  ==========================

DO_SET_MODE carries ``param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` (1) and the custom mode in
``param2`` (PX4: main mode in ``param2``, sub mode in ``param3``). PX4 takes OFFBOARD only
while setpoints stream (at least 2 Hz): the first setpoint goes out before the mode change,
and they keep streaming while the command is active. ArduPlane flies to the position target
(a guided waypoint) and loiters there if the stream stops; PX4 leaves OFFBOARD by its own
failsafe when it stops: both are the autopilot's safe state when the link is lost.
"""

from __future__ import annotations

import math
from typing import Any

EARTH_R_M = 6_371_000.0
MAV_CMD_DO_SET_MODE = 176
MAV_FRAME_GLOBAL_INT = 5
MASK_POS = 3576          # ignore velocity, acceleration, yaw, yaw rate
MASK_POS_VEL = 3520      # ignore acceleration, yaw, yaw rate
AUTOPILOT_PX4 = 12
TYPE_FIXED_WING = 1

Msg = tuple[str, dict[str, Any]]


def modes(info: dict[str, int]) -> tuple[tuple[float, float], tuple[float, float], int]:
    """``((guided param2, param3), (mission param2, param3), type_mask)`` for the vehicle."""
    if info.get("autopilot") == AUTOPILOT_PX4:
        return (6.0, 0.0), (4.0, 4.0), MASK_POS_VEL
    if info.get("type") == TYPE_FIXED_WING:
        return (15.0, 0.0), (10.0, 0.0), MASK_POS
    return (4.0, 0.0), (3.0, 0.0), MASK_POS_VEL


def set_mode(p2: float, p3: float) -> Msg:
    return ("command_long", dict(command=MAV_CMD_DO_SET_MODE, confirmation=0, param1=1.0, param2=p2, param3=p3,
                                 param4=0.0, param5=0.0, param6=0.0, param7=0.0))


def setpoint(pos: tuple[float, ...], course: float, heading_cmd_deg: float, climb_mps: float, lead_s: float,
             type_mask: int) -> Msg:
    """The SET_POSITION_TARGET_GLOBAL_INT fields for a command (module docstring)."""
    lat, lon, alt, vn, ve, _vd = pos[:6]
    v = max(5.0, math.hypot(vn, ve))
    psi = course + math.radians(heading_cmd_deg)
    d = v * lead_s
    lat_t = lat + math.degrees(d * math.cos(psi) / EARTH_R_M)
    lon_t = lon + math.degrees(d * math.sin(psi) / (EARTH_R_M * max(math.cos(math.radians(lat)), 1e-6)))
    return ("set_position_target_global_int", dict(
        coordinate_frame=MAV_FRAME_GLOBAL_INT, type_mask=type_mask, lat_int=int(round(lat_t * 1e7)),
        lon_int=int(round(lon_t * 1e7)), alt=float(alt + climb_mps * lead_s), vx=float(v * math.cos(psi)),
        vy=float(v * math.sin(psi)), vz=float(-climb_mps), afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0))


class Guided:
    """Turns each frame's command into guided-mode messages at a bounded rate."""

    def __init__(self, *, setpoint_hz: float = 5.0, lead_s: float = 10.0) -> None:
        self.dt = 1.0 / setpoint_hz
        self.lead_s = lead_s
        self.avoiding = False
        self.unreleased = False                      # the link was lost while avoiding
        self.course = 0.0
        self.last = -math.inf
        self.acks: list[tuple[int, int]] = []
        self.conflicts = 0

    def step(self, now: float, cmd: Any, pos: tuple[float, ...] | None, info: dict[str, int]) -> list[Msg]:
        if not cmd.active:
            return self.release(info) if (self.avoiding or self.unreleased) else []
        if pos is None:
            return []                                # no position: nothing sensible to command
        (g2, g3), _, mask = modes(info)
        out: list[Msg] = []
        if not self.avoiding:
            self.avoiding = True
            self.conflicts += 1
            self.course = math.atan2(pos[4], pos[3])  # the course flown when the conflict began
            out.append(setpoint(pos, self.course, cmd.heading_cmd_deg, cmd.climb_cmd_mps, self.lead_s, mask))
            out.append(set_mode(g2, g3))
            self.last = now
        elif now - self.last >= self.dt:
            out.append(setpoint(pos, self.course, cmd.heading_cmd_deg, cmd.climb_cmd_mps, self.lead_s, mask))
            self.last = now
        return out

    def release(self, info: dict[str, int]) -> list[Msg]:
        """Back to the mission."""
        self.avoiding = self.unreleased = False
        _, (m2, m3), _ = modes(info)
        return [set_mode(m2, m3)]

    def forget(self) -> None:
        """The link is lost: nothing is sent; the next active command starts again from step 1,
        and an inactive one sends the vehicle back to its mission (it may still be guided)."""
        self.unreleased = self.unreleased or self.avoiding
        self.avoiding = False

    def ack(self, command: int, result: int) -> None:
        self.acks.append((command, result))


__all__ = ["Guided", "modes", "setpoint", "set_mode"]
