"""Measure the onboard figures of docs/onboard.md on this machine.

    PYTHONPATH=src python scripts/onboard_rates.py FLIGHT RECORDING [--seconds S]

- decode: frames per second reading FLIGHT (PNG frames) and RECORDING (FFV1, ``saa record``)
  through ``saa.io.source.open_source``;
- the pipeline's fps over FLIGHT without a viewer and with the live monitor open in a
  headless chromium (Playwright; the page takes every frame it can), and the viewer's
  frame rate.
The MAVLink rates come from ``python tests/onboard/_loop.py OUT`` (OUT/res/onboard.json),
the recorder's from ``saa record FLIGHT --out REC --realtime``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

from saa.io.source import open_source
from saa.onboard.monitor import Monitor
from saa.pipeline.config import PipelineConfig
from saa.runner.job import run

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def decode_fps(path: str) -> float:
    src = open_source(path)
    t0 = time.perf_counter()
    n = sum(1 for _ in src)
    return n / (time.perf_counter() - t0)


def pipeline_fps(flight: str, viewer: bool) -> dict[str, float]:
    out = Path(tempfile.mkdtemp(prefix="saa-rates-"))
    if not viewer:
        s = run(flight, out / "res", PipelineConfig(), progress=False)
        return {"pipeline_fps": round(s.fps, 2)}
    from playwright.sync_api import sync_playwright

    mon = Monitor("127.0.0.1:0").start()
    box: dict[str, float] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS, headless=True)
        page = browser.new_page()
        page.goto(mon.url)
        th = threading.Thread(target=lambda: box.update(fps=run(flight, out / "res", PipelineConfig(), progress=False,
                                                                 observers=[mon]).fps))
        t0 = time.monotonic()
        th.start()
        th.join()
        wall = time.monotonic() - t0
        shown = page.evaluate("window.saaFramesShown")
        browser.close()
    mon.close()
    return {"pipeline_fps": round(box["fps"], 2), "viewer_fps": round(shown / wall, 2), "frames_shown": shown}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("flight")
    ap.add_argument("recording")
    a = ap.parse_args()
    res = {"decode_png_fps": round(decode_fps(a.flight), 1), "decode_ffv1_fps": round(decode_fps(a.recording), 1),
           "without_viewer": pipeline_fps(a.flight, False), "with_viewer": pipeline_fps(a.flight, True)}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
