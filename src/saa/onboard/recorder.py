"""Flight recorder: frames losslessly to PNG (default) or FFV1 in Matroska, with their state and meta.

::

    FLIGHT/
      video/000000/     codec "png" (default): the segment's frames, 000000.png, 000001.png, ...
                        (lossless 8-bit grey, zlib level 1 with run-length matching)
      video/000000.mkv  codec "ffv1": FFV1 (lossless 8-bit grey) through OpenCV's VideoWriter (FFmpeg)
      video/000000.csv  frame,time_s: one row per frame of the segment, in video order
      ...               segments of ``segment_frames`` frames

Why PNG by default: on the same 1024x768 sky frames it writes about as fast as FFV1 and as
small (17 against 14-17 ms of CPU per frame, 338 against 336 kB), and decodes three times
faster (6-7 against 18 ms), and a replay's decoding shares the two cores with the pipeline
(``saa bench --only scale``, rows ``decode`` and ``e2e``; ``docs/evaluation.md``).
      state.csv         frame,time_s,roll_rad,pitch_rad,yaw_rad[,lat_deg,lon_deg,alt_m,...]
                        one row per frame that carried an attitude (exact: floats as repr)
      meta.json         the source's meta + "recorder": {codec, state_log, frames, dropped, ...}

A recording is a SOURCE (:class:`saa.io.source.RecordingSource`): the frames come back with
the index, time and attitude they had, so ``saa run FLIGHT`` gives the results of the live
run that made it, to the bit. The folder is written in place (not staged), so a recording
stopped by a kill reads up to its last complete frame: a segment's index rows are flushed
after the frame went to the encoder, and the reader stops in the first segment whose video
ends before its index (the muxer's unwritten buffer, at most about 1 MiB, is lost).

The caller (the pipeline's loop) never waits: :meth:`FlightRecorder.__call__` puts the frame
in a bounded queue (``queue_s`` seconds of frames) of one of ``writers`` writer threads,
which take the segments in turn (OpenCV's FFV1 encoder uses one core; the writers encode
two segments at once on two); a frame that finds its queue full is dropped and counted
(``dropped``). A full disk (free space
under ``min_free_bytes``, or an ``OSError`` while writing) stops the recording with one
warning line and leaves what was written readable; processing goes on.
"""

from __future__ import annotations

import math
import os
import queue
import shutil
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from ..core.errors import InputError
from ..core.frame import Frame
from ..io.atomic import write_json
from ..io.source import RECORDING_DIR, StateLog

STATE_HEADER = ("frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad")

#: State columns a frame can bring from the autopilot link (:meth:`saa.onboard.link.MavlinkLink.extras`).
LINK_EXTRA = ("lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps", "utc_s")


def _num(v: Any) -> str:
    """A number that reads back to the same float (``repr``); NaN as ``nan``."""
    return repr(float(v))


#: The codecs (``FlightRecorder(codec=)``) and their containers.
CODECS = {"png": "folder", "ffv1": "matroska"}

#: PNG settings of a recording: zlib level 1 with run-length matching (the fastest to write and
#: to read of the levels and strategies, and the smallest of the fast ones; module docstring).
PNG_PARAMS = (cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE)


class _PngSegment:
    """A segment of PNG frames (``video/NNNNNN/PPPPPP.png``), written as a VideoWriter is: each
    frame's file is complete before :meth:`write` returns (its index row comes after)."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir()
        self.folder = folder
        self.n = 0

    def write(self, image: np.ndarray) -> None:
        ok, buf = cv2.imencode(".png", image, list(PNG_PARAMS))
        if not ok:
            raise OSError(f"{self.folder}: cannot encode frame {self.n} as PNG")
        with open(self.folder / f"{self.n:06d}.png", "wb") as f:
            f.write(buf.tobytes())
        self.n += 1

    def release(self) -> None:
        pass


class FlightRecorder:
    """Record frames (and the state each carried) into ``out``.

    Parameters
    ----------
    out : path
        The recording folder: created; an existing non-empty one is an :class:`InputError`.
    size : (width, height)
    fps : float
        The frame rate written into the video and meta.json.
    meta : dict
        The source's meta (camera, fps, ...) kept in meta.json.
    state : StateLog, optional
        The source's attitude log; its rows (every column) are recorded per frame, and the
        recording's ``state`` is a log again (``recorder.state_log``).
    extras : callable, optional
        ``frame -> dict`` of further state columns (:data:`LINK_EXTRA`) for each frame.
    queue_s : float
        Seconds of frames the writer may fall behind before frames are dropped.
    min_free_bytes : int
        Stop (disk full) when the free space falls below this.
    block : bool
        Wait for room in the queue instead of dropping (converting a file, not a live feed).
    writers, segment_frames : int
        Writer threads, and frames per video segment (the writers take segments in turn).
    codec : {"png", "ffv1"}
        How the frames are stored (module docstring).
    """

    def __init__(self, out: str | Path, size: tuple[int, int], fps: float, meta: dict[str, Any] | None = None,
                 *, state: StateLog | None = None, extras: Callable[[Frame], dict[str, float]] | None = None,
                 queue_s: float = 3.0, min_free_bytes: int = 64 << 20, source: str = "", block: bool = False,
                 writers: int = 2, segment_frames: int = 64, codec: str = "png") -> None:
        if codec not in CODECS:
            raise ValueError(f"codec: must be one of {', '.join(CODECS)}, got {codec!r}")
        self.codec = codec
        self.out = Path(out)
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise InputError(f"{self.out}: exists and is not an empty folder (a recording is never overwritten)")
        try:
            (self.out / RECORDING_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{self.out}: cannot create the folder ({exc.strerror})") from None
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.state = state
        self.extras = extras
        self.min_free_bytes = int(min_free_bytes)
        self.block = block
        self.segment_frames = int(segment_frames)
        self.frames = 0
        self.offered = 0
        self.dropped = 0
        self.failed: str | None = None
        self.started = time.monotonic()
        self.write_s = 0.0
        self._count_lock = threading.Lock()
        self._extra_cols = list(state.extra) if state is not None else (list(LINK_EXTRA) if extras else [])
        self._meta = dict(meta or {})
        self._meta["fps"] = self.fps
        self._rec: dict[str, Any] = {
            "video": RECORDING_DIR, "codec": codec.upper(), "container": CODECS[codec],
            "segment_frames": self.segment_frames,
            "source": str(source), "state_log": state is not None,
            "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"), "complete": False,
        }
        self._write_meta()
        self._state = open(self.out / "state.csv", "w", encoding="utf-8", newline="")
        self._state.write(",".join(STATE_HEADER + tuple(self._extra_cols)) + "\n")
        self._state.flush()
        if codec == "ffv1":
            self._probe = cv2.VideoWriter(str(self.out / RECORDING_DIR / ".probe.mkv"), cv2.CAP_FFMPEG,
                                          cv2.VideoWriter_fourcc(*"FFV1"), self.fps, self.size, False)
            ok = self._probe.isOpened()
            self._probe.release()
            (self.out / RECORDING_DIR / ".probe.mkv").unlink(missing_ok=True)
            if not ok:
                raise InputError(f"{self.out / RECORDING_DIR}: cannot open an FFV1 video writer")
        depth = max(2, int(queue_s * fps / max(writers, 1)))
        self._queues: list[queue.Queue[tuple[int, int, Frame] | None]] = [queue.Queue(maxsize=depth) for _ in range(writers)]
        self._threads = [threading.Thread(target=self._drain, args=(q,), name=f"saa-recorder-{i}", daemon=True)
                         for i, q in enumerate(self._queues)]
        for th in self._threads:
            th.start()

    # ------------------------------------------------------------------ the loop's side
    def __call__(self, frame: Frame, result: Any = None) -> None:
        """Queue ``frame`` for writing (a per-frame observer; never blocks unless ``block``)."""
        if self.failed is not None:
            return
        if frame.image.shape != (self.size[1], self.size[0]):
            self._fail(f"frame {frame.index} is {frame.image.shape[1]}x{frame.image.shape[0]}, "
                       f"the recording {self.size[0]}x{self.size[1]}")
            return
        seg, pos = divmod(self.offered, self.segment_frames)
        self.offered += 1
        try:
            self._queues[seg % len(self._queues)].put((seg, pos, frame), block=self.block)
        except queue.Full:
            self.dropped += 1
            return
        row = self._state_row(frame, self.extras(frame) if self.extras is not None else {})
        if row is not None:
            try:
                self._state.write(row)
                self._state.flush()
            except OSError as exc:
                self._fail(f"state.csv: {exc.strerror or exc}; recording stopped at frame {frame.index}")

    # ------------------------------------------------------------------ the writer threads
    def _drain(self, q: "queue.Queue[tuple[int, int, Frame] | None]") -> None:
        current: tuple[int, Any, Any] | None = None     # (segment, VideoWriter, index file)
        while True:
            item = q.get()
            if item is None or self.failed is not None:
                if current is not None:                 # the segment stays readable
                    self._end_segment(current)
                    current = None
                if item is None:
                    return
                continue
            seg, pos, frame = item
            t0 = time.perf_counter()
            try:
                if current is None or current[0] != seg:
                    if current is not None:
                        self._end_segment(current)
                    current = self._begin_segment(seg)
                if self.frames % 16 == 0 and shutil.disk_usage(self.out).free < self.min_free_bytes:
                    raise OSError(28, "No space left on device")
                current[1].write(frame.image)
                current[2].write(f"{frame.index},{_num(frame.time_s)}\n")
                current[2].flush()
                if pos == self.segment_frames - 1:      # the segment's last frame: finish it now
                    self._end_segment(current)
                    current = None
                with self._count_lock:
                    self.frames += 1
            except OSError as exc:
                self._fail(f"{exc.strerror or exc}; recording stopped at frame {frame.index}")
            with self._count_lock:
                self.write_s += time.perf_counter() - t0

    def _begin_segment(self, seg: int) -> tuple[int, Any, Any]:
        base = self.out / RECORDING_DIR / f"{seg:06d}"
        if self.codec == "png":
            writer: Any = _PngSegment(base)
        else:
            writer = cv2.VideoWriter(str(base.with_suffix(".mkv")), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"),
                                     self.fps, self.size, False)
            if not writer.isOpened():
                raise OSError(f"{base}.mkv: cannot open an FFV1 video writer")
        index = open(base.with_suffix(".csv"), "w", encoding="utf-8", newline="")
        index.write("frame,time_s\n")
        return seg, writer, index

    @staticmethod
    def _end_segment(current: tuple[int, Any, Any]) -> None:
        current[1].release()
        try:
            current[2].close()
        except OSError:
            pass

    def _state_row(self, frame: Frame, extra: dict[str, float]) -> str | None:
        if self.state is not None:                   # the source's own log row, every column
            i = int(np.searchsorted(self.state.frame, frame.index))
            if i >= len(self.state.frame) or self.state.frame[i] != frame.index:
                return None
            s = self.state
            vals = [s.time_s[i], s.roll[i], s.pitch[i], s.yaw[i]] + [s.extra[c][i] for c in self._extra_cols]
            return f"{frame.index}," + ",".join(_num(v) for v in vals) + "\n"
        a = frame.attitude
        if a is None:
            return None
        vals = [frame.time_s, a.roll, a.pitch, a.yaw] + [extra.get(c, math.nan) for c in self._extra_cols]
        return f"{frame.index}," + ",".join(_num(v) for v in vals) + "\n"

    def _fail(self, why: str) -> None:
        if self.failed is None:
            self.failed = why
            print(f"saa: warning: recorder {self.out}: {why}; processing goes on", file=sys.stderr)

    # ------------------------------------------------------------------ end
    def close(self) -> dict[str, Any]:
        """Write the queued frames, close the files, complete meta.json; the recorder's figures."""
        for q in self._queues:
            q.put(None)
        for th in self._threads:
            th.join()
        try:
            self._state.close()
        except OSError as exc:
            self._fail(f"state.csv: {exc.strerror or exc}")
        wall = time.monotonic() - self.started
        busy = self.write_s / len(self._threads)
        self._rec.update(frames=self.frames, dropped=self.dropped, complete=self.failed is None,
                         fault=self.failed, wall_s=round(wall, 3), writers=len(self._threads),
                         write_fps=round(self.frames / busy, 2) if busy > 0 else None)
        try:
            self._write_meta()
        except OSError as exc:
            self._fail(f"meta.json: {exc.strerror or exc}")
        return dict(self._rec)

    def _write_meta(self) -> None:
        write_json(self.out / "meta.json", {**self._meta, "recorder": self._rec})


__all__ = ["CODECS", "FlightRecorder", "LINK_EXTRA", "STATE_HEADER"]
