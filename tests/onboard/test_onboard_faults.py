"""Faults while running: a camera that stops delivering; the pipeline's operator controls."""

import json
import threading
import time

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.frame import Frame
from saa.io.source import CameraSource
from saa.pipeline.config import PipelineConfig
from saa.pipeline.pipeline import Pipeline
from saa.runner.job import run


class HangingCapture:
    """A camera that delivers ``n`` frames, then hangs (read never returns in time)."""

    def __init__(self, n: int) -> None:
        self.n, self.i = n, 0
        self.release_event = threading.Event()

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return True

    def get(self, prop: int) -> float:
        return 30.0

    def read(self):
        if self.i >= self.n:
            self.release_event.wait(5.0)
            return False, None
        self.i += 1
        time.sleep(0.01)
        return True, np.full((48, 64), 100 + self.i % 5, np.uint8)

    def release(self) -> None:
        self.release_event.set()


def test_a_camera_that_stops_delivering_ends_the_run_with_a_warning(tmp_path):
    src = CameraSource(0, capture=HangingCapture(12), stall_s=0.4)
    summary = run(src, tmp_path / "out", PipelineConfig(), progress=False)
    assert src.stalled and 1 <= summary.frames <= 12
    info = json.loads((tmp_path / "out" / "run.json").read_text())  # results committed: a safe end
    assert any("no frame for 0.4 s; the camera stopped delivering" in w for w in info["warnings"])


def test_operator_controls_apply_at_the_next_frame():
    cam = Camera.from_hfov(51.0, 64, 48)
    p = Pipeline(PipelineConfig(), cam)
    calls = []
    real = p.avoider.step
    p.avoider.step = lambda *a, **k: calls.append(1) or real(*a, **k)
    img = np.full((48, 64), 120, np.uint8)
    p.step(Frame(0, 0.0, img))
    t0 = p.detector.threshold
    p.set_threshold(t0 + 2.5)
    p.set_avoidance(False)
    assert p.detector.threshold == t0 and p.controls()["pending"] == {"threshold": t0 + 2.5, "avoidance": False}
    p.step(Frame(1, 1 / 15, img))
    assert p.detector.threshold == t0 + 2.5 and not p.avoidance_on and len(calls) == 1
    p.set_avoidance(True)
    r = p.step(Frame(2, 2 / 15, img))
    assert p.avoidance_on and len(calls) == 2 and not r.command.active
    with pytest.raises(ValueError):
        p.set_threshold(float("nan"))
    q = Pipeline(PipelineConfig(avoid_enabled=False), cam)
    with pytest.raises(ValueError, match="avoidance is off"):
        q.set_avoidance(True)


def test_controls_from_another_thread_are_never_lost():
    p = Pipeline(PipelineConfig(), Camera.from_hfov(51.0, 64, 48))
    img = np.full((48, 64), 120, np.uint8)
    values = [3.0 + 0.01 * k for k in range(200)]

    def operator():
        for v in values:
            p.set_threshold(v)

    th = threading.Thread(target=operator)
    th.start()
    k = 0
    while th.is_alive() and k < 500:
        p.step(Frame(k, k / 15, img))
        k += 1
    th.join()
    p.step(Frame(k, k / 15, img))
    assert p.detector.threshold == values[-1]
