"""The MAVLink link against a real pymavlink peer on loopback: failsafe, faults, any byte stream."""

import io
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil

from saa.cli import main
from saa.core.errors import InputError
from saa.core.types import Alert, Command, Detections, Track, Transform
from saa.onboard.guided import MASK_POS, MASK_POS_VEL, Guided, modes, setpoint
from saa.onboard.link import MavlinkLink
from saa.pipeline.pipeline import FrameResult

from _loop import free_udp_port


class Peer:
    """A minimal vehicle: HEARTBEAT (ArduPilot fixed wing) and ATTITUDE at 20 Hz while ``beat``."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.beat = threading.Event()
        self.beat.set()
        self.stop = threading.Event()
        self.got: list[str] = []
        self.t0 = time.monotonic()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            if self.beat.is_set():
                t = int((time.monotonic() - self.t0) * 1e3)
                self.conn.mav.heartbeat_send(1, 3, 129, 10, 4)
                self.conn.mav.attitude_send(t, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0)
                self.conn.mav.global_position_int_send(t, 566745000, 128578000, 300000, 300000, 2500, 0, 0, 0)
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            while msg is not None:
                self.got.append(msg.get_type())
                msg = self.conn.recv_match(blocking=False)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.conn.close()


def _result(index: int, *, level: str = "warning", active: bool = True, ttc: float = 12.0) -> FrameResult:
    tr = Track(7, np.array([10.0, 10.0]), 0.1, 0.0, 0.0, 0.0, np.zeros(2), "confirmed")
    cmd = Command(heading_cmd_deg=30.0, climb_cmd_mps=0.0, active=active) if active else Command()
    return FrameResult(index, index / 15, Transform.identity("none"), 0.0, Detections.empty(0.0),
                       Detections.empty(0.0), [tr], [Alert(7, level, "test", ttc_s=ttc)], cmd)


def _until(cond, timeout_s: float = 5.0) -> bool:
    """Whether ``cond()`` became true within ``timeout_s`` (polled: a loaded machine is slow)."""
    t_end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < t_end:
        time.sleep(0.02)
    return bool(cond())


@pytest.fixture
def linked():
    port = free_udp_port()
    peer = Peer(port)
    log = io.StringIO()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", avoid=True, timeout_s=0.6, wait_s=5.0, log=log).start()
    yield peer, link, log, port
    link.close()
    peer.close()


def test_collision_and_setpoints_at_bounded_rates(linked):
    peer, link, log, _ = linked
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < 2.0:               # 2 s of frames at 50 fps, warning all along
        link(None, _result(k))
        k += 1
        time.sleep(0.02)
    time.sleep(0.2)
    s = link.stats()["sent"]
    assert 3 <= s["COLLISION"] <= 5                  # <= 2 Hz for the one track
    assert 8 <= s["SET_POSITION_TARGET_GLOBAL_INT"] <= 11   # <= 5 Hz
    assert s["COMMAND_LONG"] == 1                     # into GUIDED once
    link(None, _result(k, active=False, level="none"))
    assert _until(lambda: link.stats()["sent"]["COMMAND_LONG"] == 2)  # back to the mission
    assert peer.got.count("COLLISION") == s["COLLISION"] and "HEARTBEAT" in peer.got
    assert log.getvalue() == ""


def test_link_lost_stops_commands_and_comes_back(linked):
    peer, link, log, _ = linked
    frames = iter(range(1000))                        # frames keep coming, as on the aircraft

    def guided(n: int):
        def sent() -> bool:
            link(None, _result(next(frames)))
            return link.sent["COMMAND_LONG"] >= n
        return sent
    assert _until(guided(1))                          # the conflict: into GUIDED (once a position is in)
    peer.beat.clear()                                 # the vehicle goes silent
    assert _until(lambda: not link.healthy)
    n = link.sent["SET_POSITION_TARGET_GLOBAL_INT"]
    for _ in range(20):
        link(None, _result(next(frames)))
        time.sleep(0.02)
    time.sleep(0.1)
    assert link.sent["SET_POSITION_TARGET_GLOBAL_INT"] == n            # commands stopped
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and "link lost (no HEARTBEAT" in lines[0] and "processing goes on" in lines[0]
    peer.beat.set()
    assert _until(lambda: link.healthy and "link restored" in log.getvalue())
    assert _until(guided(2))                          # a new conflict: into GUIDED again


def test_any_byte_stream_is_survived(linked):
    peer, link, log, port = linked
    rng = np.random.default_rng(7)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.beat.clear()
    for i in range(400):                              # random bytes, some that start like MAVLink frames
        n = int(rng.integers(1, 300))
        data = bytearray(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        if i % 3 == 0:
            data[0] = 0xFD if i % 2 else 0xFE
        raw.sendto(bytes(data), ("127.0.0.1", port))
        if i % 50 == 0:
            time.sleep(0.01)
    time.sleep(0.5)
    assert link._thread.is_alive() and link.bad > 0 and not link.healthy      # noqa: SLF001
    assert "link lost" in log.getvalue()
    peer.beat.set()                                    # good messages again
    t_end = time.monotonic() + 3
    while not link.healthy and time.monotonic() < t_end:
        time.sleep(0.05)
    assert link.healthy and link.received["ATTITUDE"] > 0
    raw.close()


def test_unreachable_endpoint_and_port_in_use(tmp_path, capsys):
    port = free_udp_port()
    with pytest.raises(InputError, match="no HEARTBEAT from an autopilot in 0.3 s"):
        MavlinkLink(f"udpout:127.0.0.1:{port}", wait_s=0.3).start()
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(InputError, match="port in use"):
            MavlinkLink(f"udpin:127.0.0.1:{busy.getsockname()[1]}", wait_s=0.3).start()
    finally:
        busy.close()
    tcp = socket.socket()
    tcp.bind(("127.0.0.1", 0))
    closed = tcp.getsockname()[1]
    tcp.close()
    from _flights import dot_flight

    fl = dot_flight(tmp_path / "fl", n=4)
    rc = main(["run", str(fl), "--out", str(tmp_path / "out"), "--mavlink", f"tcp:127.0.0.1:{closed}", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("saa run: mavlink tcp:127.0.0.1:") and len(err) == 1
    assert not (tmp_path / "out").exists()
    assert main(["run", str(fl), "--out", str(tmp_path / "out"), "--avoid"]) == 2


def test_guided_conventions():
    assert modes({"autopilot": 3, "type": 1}) == ((15.0, 0.0), (10.0, 0.0), MASK_POS)        # ArduPlane
    assert modes({"autopilot": 3, "type": 2}) == ((4.0, 0.0), (3.0, 0.0), MASK_POS_VEL)      # ArduCopter
    assert modes({"autopilot": 12, "type": 1}) == ((6.0, 0.0), (4.0, 4.0), MASK_POS_VEL)     # PX4
    pos = (56.0, 12.0, 300.0, 20.0, 0.0, 0.0)                          # flying north at 20 m/s
    _, f = setpoint(pos, 0.0, 90.0, 2.0, 10.0, MASK_POS)               # turn right 90 deg, climb 2 m/s
    assert f["lat_int"] == 560000000
    d_e = math.radians((f["lon_int"] - 120000000) * 1e-7) * 6_371_000 * math.cos(math.radians(56.0))
    assert d_e == pytest.approx(200.0, rel=1e-4)                       # 10 s ahead at 20 m/s, to the east
    assert f["alt"] == 320.0 and f["vy"] == pytest.approx(20.0) and f["vz"] == -2.0
    g = Guided(setpoint_hz=5.0)
    on = Command(heading_cmd_deg=10.0, climb_cmd_mps=0.0, active=True)
    first = g.step(0.0, on, pos, {"autopilot": 3, "type": 1})
    assert [m[0] for m in first] == ["set_position_target_global_int", "command_long"]   # setpoint before the mode
    assert g.step(0.1, on, pos, {}) == [] and len(g.step(0.2, on, pos, {})) == 1
    back = g.step(0.3, Command(), pos, {"autopilot": 3, "type": 1})
    assert back[0][1]["param2"] == 10.0 and not g.avoiding
    g.step(1.0, on, pos, {})
    g.forget()                                                         # the link lost mid-conflict
    assert g.step(2.0, Command(), pos, {"autopilot": 12})[0][1]["param2"] == 4.0   # back: AUTO.MISSION
    assert g.step(2.2, Command(), pos, {}) == []
