"""Annotated video: detections, track IDs, bearing/elevation, alert level, heading command.

Lossless (FFV1 in Matroska, ``annotated.mkv``) or high quality (MPEG-4 Part 2,
``annotated.mp4``). The file appears under its final name only when complete.
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..io.paths import cv_path
from ..pipeline.pipeline import FrameResult

LEVEL_BGR = {"none": (80, 200, 80), "advisory": (0, 200, 255), "warning": (0, 0, 255)}
STATUS_BGR = {"tentative": (200, 200, 0), "confirmed": (0, 255, 0), "coasting": (160, 160, 160)}
FORMATS = {"lossless": ("FFV1", ".mkv"), "high": ("mp4v", ".mp4")}


def annotate(image: NDArray[np.uint8], r: FrameResult, camera: Camera) -> NDArray[np.uint8]:
    """A BGR copy of ``image`` with the frame's results drawn on it."""
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    h, w = image.shape
    scale = max(0.4, min(1.0, w / 1400))
    font = cv2.FONT_HERSHEY_SIMPLEX
    for x, y in r.detections.xy:
        cv2.circle(img, (int(round(x)), int(round(y))), 6, (255, 255, 0), 1, cv2.LINE_AA)
    levels = {a.track_id: a.level for a in r.alerts}
    for t in r.tracks:
        x, y = int(round(t.xy[0])), int(round(t.xy[1]))
        col = LEVEL_BGR.get(levels.get(t.track_id, "none"), (0, 255, 0)) if t.status == "confirmed" \
            else STATUS_BGR.get(t.status, (255, 255, 255))
        cv2.rectangle(img, (x - 10, y - 10), (x + 10, y + 10), col, 1)
        label = f"#{t.track_id} {math.degrees(t.bearing):+.1f}/{math.degrees(t.elevation):+.1f} deg"
        cv2.putText(img, label, (x + 13, y - 4), font, 0.4 * scale / 0.7, col, 1, cv2.LINE_AA)
    worst = "none"
    for a in r.alerts:
        if a.level == "warning" or (a.level == "advisory" and worst == "none"):
            worst = a.level
    cv2.rectangle(img, (0, 0), (w, int(28 * scale)), (0, 0, 0), -1)
    txt = f"frame {r.index}  t={r.time_s:6.2f}s  gamma={r.statistic:7.3f}  stab={r.transform.method}"
    cv2.putText(img, txt, (6, int(19 * scale)), font, 0.55 * scale, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(img, worst.upper(), (w - int(140 * scale), int(19 * scale)), font, 0.6 * scale,
                LEVEL_BGR[worst], 2, cv2.LINE_AA)
    c = r.command
    if c.active:
        cx, cy = w // 2, h - int(40 * scale)
        ang = math.radians(c.heading_cmd_deg)
        tip = (int(cx + 30 * math.sin(ang)), int(cy - 30 * math.cos(ang)))
        cv2.arrowedLine(img, (cx, cy), tip, (0, 0, 255), 2, cv2.LINE_AA, tipLength=0.3)
        cv2.putText(img, f"AVOID {c.heading_cmd_deg:+.1f} deg", (cx + 40, cy), font, 0.55 * scale,
                    (0, 0, 255), 1, cv2.LINE_AA)
    return img


class AnnotatedVideo:
    """Write annotated frames to ``OUT/annotated.mkv`` (lossless) or ``.mp4`` (high)."""

    def __init__(self, out: str | os.PathLike[str], camera: Camera, *, fps: float, quality: str = "lossless") -> None:
        if quality not in FORMATS:
            raise ValueError(f"quality must be one of {', '.join(FORMATS)}, got {quality!r}")
        fourcc, ext = FORMATS[quality]
        self.path = Path(out) / f"annotated{ext}"
        self.tmp = Path(out) / f".annotated.partial{ext}"
        self.camera = camera
        self._names = contextlib.ExitStack()       # a UTF-8 name for the file while it is written
        self.writer = cv2.VideoWriter(self._names.enter_context(cv_path(self.tmp)), cv2.VideoWriter_fourcc(*fourcc), float(fps),
                                      (camera.width, camera.height), True)
        if quality == "high":
            self.writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
        if not self.writer.isOpened():
            self._names.close()
            raise OSError(f"{self.path}: cannot open a {fourcc} video writer")

    def write(self, image: NDArray[np.uint8], r: FrameResult) -> None:
        self.writer.write(annotate(image, r, self.camera))

    def close(self) -> str:
        self.writer.release()
        self._names.close()
        os.replace(self.tmp, self.path)
        return self.path.name

    def abort(self) -> None:
        self.writer.release()
        self._names.close()
        self.tmp.unlink(missing_ok=True)
