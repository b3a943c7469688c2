"""The live monitor: a web page with the annotated frame, tracks, alert, command and controls.

Starlette (routes) served by uvicorn on a background thread; the page
(``static/monitor.html``) polls:

- ``GET /frame.jpg?after=N``  the newest annotated frame (JPEG) once it is newer than
  frame sequence number ``N`` (a long poll of up to 2 s; ``X-Seq`` names it): the page asks
  for the next one as soon as one is shown, so it gets every frame the viewer can take and
  no frame twice;
- ``GET /state.json``  frame index and time, fps, stage timings, the track table (bearing,
  elevation, rates, status, alert level), the worst alert level, the avoidance command,
  the link's state, and the controls in force;
- ``POST /control``    ``{"threshold": x}`` and/or ``{"avoidance": true|false}`` with the
  token (header ``X-SAA-Token``, printed at start-up): they reach the pipeline through its
  thread-safe hooks (:meth:`saa.pipeline.pipeline.Pipeline.set_threshold`,
  :meth:`~saa.pipeline.pipeline.Pipeline.set_avoidance`) and apply from the next frame.

Viewing never slows the pipeline: the observer (:meth:`Monitor.__call__`) only keeps a
reference to the newest frame and result; annotating and JPEG encoding happen on the
server's thread, once per new frame asked for, so frames are dropped for the viewer and
never for processing. It binds to 127.0.0.1 unless another host is given; the port is
bound before the server starts, so a port in use is a one-line error (exit 2).
"""

from __future__ import annotations

import asyncio
import math
import secrets
import socket
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import cv2

from ..core.errors import InputError

STATIC = Path(__file__).with_name("static") / "monitor.html"


def parse_address(spec: str) -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` (host 127.0.0.1)."""
    host, _, port = spec.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise InputError(f"--monitor {spec}: expected HOST:PORT or PORT") from None
    if not 0 <= p <= 65535:
        raise InputError(f"--monitor {spec}: port out of range")
    return (host or "127.0.0.1"), p


def _num(v: float, nd: int = 3) -> float | None:
    return round(float(v), nd) if v is not None and math.isfinite(v) else None


class Monitor:
    """The monitor (module docstring): ``start()``, per-frame ``__call__``, ``close()``."""

    def __init__(self, address: str = "127.0.0.1:8080", *, token: str | None = None, jpeg_quality: int = 80,
                 link: Any = None) -> None:
        self.host, self.port = parse_address(address)
        self.token = token or secrets.token_urlsafe(12)
        self.quality = int(jpeg_quality)
        self.link = link
        self.pipeline: Any = None
        self._latest: tuple[Any, Any] | None = None   # (frame, result): the newest, nothing queued
        self._seq = 0
        self._jpeg: tuple[int, bytes] = (-1, b"")
        self._times: deque[float] = deque(maxlen=30)
        self._served: deque[float] = deque(maxlen=30)
        self.frames_served = 0
        self._lock = threading.Lock()
        self._server: Any = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ life
    def start(self) -> "Monitor":
        import uvicorn

        sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            why = "port in use" if exc.errno == 98 else (exc.strerror or str(exc))
            raise InputError(f"--monitor {self.host}:{self.port}: cannot listen ({why})") from None
        self.port = sock.getsockname()[1]
        config = uvicorn.Config(self.app(), log_level="warning", access_log=False, lifespan="off")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]}, name="saa-monitor",
                                        daemon=True)
        self._thread.start()
        t_end = time.monotonic() + 10
        while not self._server.started and time.monotonic() < t_end and self._thread.is_alive():
            time.sleep(0.02)
        if not self._server.started:
            raise InputError(f"--monitor {self.host}:{self.port}: the server did not start")
        return self

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def close(self) -> dict[str, Any]:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5)
        return {"url": self.url, "frames_served": self.frames_served, "viewer_fps": self._rate(self._served)}

    # ------------------------------------------------------------------ the loop's side
    def attach(self, pipeline: Any) -> None:
        self.pipeline = pipeline

    def __call__(self, frame: Any, result: Any) -> None:
        self._latest = (frame, result)                # one reference: never a copy, never a wait
        self._seq += 1
        self._times.append(time.monotonic())

    # ------------------------------------------------------------------ the server's side
    @staticmethod
    def _rate(ts: deque[float]) -> float | None:
        return round((len(ts) - 1) / (ts[-1] - ts[0]), 2) if len(ts) > 1 and ts[-1] > ts[0] else None

    def jpeg(self) -> tuple[int, bytes]:
        """``(sequence number, JPEG)`` of the newest frame annotated (encoded once per new frame)."""
        from ..report.video import annotate

        latest, seq = self._latest, self._seq
        with self._lock:
            if self._jpeg[0] == seq or latest is None:
                return self._jpeg
            frame, result = latest
            img = annotate(frame.image, result, self.pipeline.camera) if self.pipeline is not None else frame.image
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            self._jpeg = (seq, buf.tobytes() if ok else b"")
            self.frames_served += 1
            self._served.append(time.monotonic())
            return self._jpeg

    def state(self) -> dict[str, Any]:
        latest = self._latest
        out: dict[str, Any] = {"frame": None, "fps": self._rate(self._times), "viewer_fps": self._rate(self._served)}
        p = self.pipeline
        if p is not None:
            c = p.controls()
            out["controls"] = {"threshold": c["threshold"], "avoidance": c["avoidance"], "pending": c["pending"]}
            try:                                         # the loop may add a stage's key meanwhile
                out["timings_ms"] = {k: _num(v["ms_per_frame"], 2) for k, v in p.timings().items()}
            except RuntimeError:
                pass
        if self.link is not None:
            out["link"] = {"healthy": self.link.healthy, "url": self.link.url, "sent": dict(self.link.sent)}
        if latest is None:
            return out
        _, r = latest
        levels = {a.track_id: a for a in r.alerts}
        worst = "none"
        for a in r.alerts:
            if a.level == "warning" or (a.level == "advisory" and worst == "none"):
                worst = a.level
        out.update(frame=r.index, time_s=_num(r.time_s), statistic=_num(r.statistic), alert=worst,
                   detections=len(r.detections), stage_ms={k: _num(v, 2) for k, v in r.ms.items()})
        out["tracks"] = [{
            "id": t.track_id, "bearing_deg": _num(math.degrees(t.bearing), 2),
            "elevation_deg": _num(math.degrees(t.elevation), 2),
            "bearing_rate_dps": _num(math.degrees(t.bearing_rate), 3),
            "elevation_rate_dps": _num(math.degrees(t.elevation_rate), 3), "status": t.status,
            "level": levels[t.track_id].level if t.track_id in levels else "none",
            "ttc_s": _num(levels[t.track_id].ttc_s, 1) if t.track_id in levels else None,
        } for t in r.tracks]
        cmd = r.command
        out["command"] = {"active": bool(cmd.active), "heading_cmd_deg": _num(cmd.heading_cmd_deg, 2),
                          "climb_cmd_mps": _num(cmd.climb_cmd_mps, 2), "reason": getattr(cmd, "reason", "")}
        return out

    def control(self, body: dict[str, Any]) -> dict[str, Any]:
        p = self.pipeline
        if p is None:
            raise ValueError("no pipeline yet")
        done: dict[str, Any] = {}
        if "threshold" in body:
            p.set_threshold(float(body["threshold"]))
            done["threshold"] = float(body["threshold"])
        if "avoidance" in body:
            p.set_avoidance(bool(body["avoidance"]))
            done["avoidance"] = bool(body["avoidance"])
        if not done:
            raise ValueError("nothing to set (threshold, avoidance)")
        idx = self._latest[1].index if self._latest is not None else -1
        return {"accepted": done, "from_frame_after": idx}

    def app(self) -> Any:
        from starlette.applications import Starlette
        from starlette.requests import Request
        from starlette.responses import FileResponse, JSONResponse, Response
        from starlette.routing import Route

        async def index(request: Request) -> Response:
            return FileResponse(STATIC, media_type="text/html")

        async def frame(request: Request) -> Response:
            try:
                after = int(request.query_params.get("after", "-1"))
            except ValueError:
                after = -1
            t_end = time.monotonic() + 2.0               # a long poll: the next frame, or 204
            while self._seq <= after and time.monotonic() < t_end:
                await asyncio.sleep(0.005)
            seq, data = await asyncio.to_thread(self.jpeg)
            if not data or seq <= after:
                return Response(status_code=204)
            return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store", "X-Seq": str(seq)})

        async def state(request: Request) -> Response:
            return JSONResponse(self.state(), headers={"Cache-Control": "no-store"})

        async def control(request: Request) -> Response:
            if not secrets.compare_digest(request.headers.get("x-saa-token", ""), self.token):
                return JSONResponse({"error": "a valid X-SAA-Token header is needed"}, status_code=403)
            try:
                body = await request.json()
                if not isinstance(body, dict):
                    raise ValueError("expected a JSON object")
                return JSONResponse(self.control(body))
            except (ValueError, TypeError) as exc:
                return JSONResponse({"error": str(exc)}, status_code=400)

        return Starlette(routes=[Route("/", index), Route("/frame.jpg", frame), Route("/state.json", state),
                                 Route("/control", control, methods=["POST"])])

    def announce(self, out: Any = None) -> None:
        out = out or sys.stdout
        print(f"saa: monitor at {self.url} (controls token: {self.token})", file=out, flush=True)
        if self.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"saa: warning: the monitor listens on {self.host}: anyone who can reach it sees the view",
                  file=sys.stderr)


__all__ = ["Monitor", "parse_address"]
