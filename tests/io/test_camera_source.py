"""Live camera source: a fast camera and a slow consumer drop frames explicitly, never lag."""

from __future__ import annotations

import time

import numpy as np

from saa.io.source import CameraSource


class FakeCapture:
    """A camera that produces ``n`` frames as fast as it is read, then stops."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.i = 0

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return True

    def get(self, prop: int) -> float:
        return 1000.0

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self.i >= self.n:
            return False, None
        self.i += 1
        time.sleep(0.001)  # a 1000 fps camera
        return True, np.full((8, 10, 3), self.i % 256, np.uint8)

    def release(self) -> None:
        pass


def test_slow_consumer_drops_and_counts() -> None:
    src = CameraSource(0, capture=FakeCapture(300))
    got = []
    for frame in src:
        got.append(frame.index)
        time.sleep(0.01)  # a pipeline at 100 fps
    assert src.dropped > 0
    assert len(got) + src.dropped == 299  # one frame read at open to learn the size
    assert all(b > a for a, b in zip(got, got[1:])), "frames arrive in order"
    assert got[-1] >= 290, "the newest frames are delivered, not a backlog"


def test_max_frames_stops() -> None:
    src = CameraSource(0, capture=FakeCapture(1000), max_frames=5)
    assert len(list(src)) == 5
