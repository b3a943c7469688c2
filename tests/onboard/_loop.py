"""The closed loop over MAVLink on loopback: a vehicle process and the companion's run."""

from __future__ import annotations

import dataclasses
import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from saa.sim.closedloop import sample_encounters


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def encounter(seed: int = 11, t_cpa: float = 14.0, size: tuple[int, int] = (320, 240)):
    """A head-on near-collision (an NMAC unmitigated), short and small enough for a test."""
    sp = sample_encounters("headon-converging-51", 1, seed)[0]
    it = dataclasses.replace(sp.scenario.intruders[0], tcpa_s=t_cpa, contrast=-0.5, wingspan_m=14.0)
    scn = dataclasses.replace(sp.scenario, width=size[0], height=size[1], intruders=(it,), duration_s=t_cpa + 2,
                              clouds=0.0)
    return dataclasses.replace(sp, scenario=scn)


def start_vehicle(tmp: Path, scenario: Any, port: int, *extra: str) -> tuple[subprocess.Popen, Path]:
    scn_path = tmp / "scenario.json"
    scn_path.write_text(json.dumps(scenario.to_dict()))
    log = tmp / "vehicle.json"
    proc = subprocess.Popen([sys.executable, "-m", "saa.sim.mavlink_vehicle", "--url", f"udpout:127.0.0.1:{port}",
                             "--scenario", str(scn_path), "--log", str(log), "--max-wall-s", "60", *extra])
    return proc, log


def wait_log(proc: subprocess.Popen, log: Path, timeout: float = 30.0) -> dict[str, Any]:
    proc.wait(timeout=timeout)
    return json.loads(log.read_text())


def fly_over_mavlink(tmp: Path, sp: Any, *, avoid: bool = True, monitor: str | None = None,
                     record: Path | None = None, px4: bool = False,
                     collision_level: str = "advisory") -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The encounter flown by the vehicle process, perceived by the pipeline over the link."""
    from saa.onboard.align import StateBuffer
    from saa.onboard.system import run_onboard
    from saa.pipeline.config import PipelineConfig
    from saa.sim.mavlink_vehicle import LinkedSimCamera

    port = free_udp_port()
    proc, log = start_vehicle(tmp, sp.scenario, port, *(["--px4"] if px4 else []))
    try:
        buf = StateBuffer()
        cam = LinkedSimCamera(sp.scenario, buf, seed=sp.seed)
        # this platform acts on the constant-bearing advisory of a confirmed track (as the
        # 17 deg set does): the encounter is short, so looming comes late
        cfg = PipelineConfig().with_stage("avoid", act_on="advisory")
        summary, figures = run_onboard(cam, tmp / "res", cfg, mavlink=f"udpin:127.0.0.1:{port}", avoid=avoid,
                                       monitor=monitor, record=record, link_kw={"state": buf, "collision_level": collision_level},
                                       video=None, report=False, progress=False)
        vehicle = wait_log(proc, log)
    finally:
        if proc.poll() is None:
            proc.kill()
    return summary, figures, vehicle


if __name__ == "__main__":  # a manual run: python tests/onboard/_loop.py OUT
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    summary, figures, vehicle = fly_over_mavlink(out, encounter())
    print(json.dumps(figures, indent=1))
    print({k: len(v) for k, v in vehicle["rx"].items()}, vehicle["modes"], "wall", time.monotonic() - t0)
