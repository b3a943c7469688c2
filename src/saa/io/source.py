"""Frame sources: flight folders, image folders, video files, live cameras.

Every source yields :class:`saa.core.frame.Frame` records with 8-bit grey images and
offers ``meta`` (dict), ``fps``, ``state`` (a :class:`StateLog` or None) and
``camera(hfov_deg)``. Bad input raises :class:`saa.core.errors.InputError` with a
one-line message naming the file and the problem.
"""

from __future__ import annotations

import math
import queue
import threading
import logging
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.errors import InputError
from ..core.frame import Attitude, Frame
from .meta import camera_from_meta, check_fps, read_meta
from .paths import cv_path
from .state import STATE_REQUIRED, StateLog  # noqa: F401 - STATE_REQUIRED: re-exported
from .table import read_columns

log = logging.getLogger(__name__)

#: The smallest frame the pipeline takes (its filters need a few pixels each way).
MIN_FRAME_PX = 4

IMAGE_EXTS = {".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".jpg", ".jpeg"}
VIDEO_EXTS = {".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".ts"}
IGNORED_NAMES = {".DS_Store", "Thumbs.db", "desktop.ini"}

#: A flight recording (``saa record``, :mod:`saa.onboard.recorder`): the frames in segments,
#: folders ``video/NNNNNN/`` of PNG frames or files ``video/NNNNNN.mkv`` (FFV1, lossless grey),
#: each with its index ``video/NNNNNN.csv`` (frame, time_s), beside ``state.csv`` and ``meta.json``.
RECORDING_DIR = "video"


def to_grey(img: NDArray[np.generic], name: str) -> NDArray[np.uint8]:
    """Convert a decoded image to 8-bit grey (colour via OpenCV's BGR weights)."""
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.shape[2] == 1:
            img = img[:, :, 0]
        else:
            raise InputError(f"{name}: unsupported number of channels {img.shape[2]}")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def check_frame_size(img: NDArray[np.generic], name: str) -> tuple[int, int]:
    """``(width, height)`` of a frame, checked against :data:`MIN_FRAME_PX`."""
    h, w = img.shape[:2]
    if w < MIN_FRAME_PX or h < MIN_FRAME_PX:
        raise InputError(f"{name}: frame size {w}x{h} is below the smallest the pipeline takes, "
                         f"{MIN_FRAME_PX}x{MIN_FRAME_PX}")
    return (w, h)


class Source:
    """Base class: iterate to get frames."""

    path: Path
    meta: dict[str, object]
    state: StateLog | None = None
    fps: float = 15.0
    n_frames: int | None = None
    skipped: list[str]
    #: Frames the container announced but that could not be decoded (videos).
    missing: int = 0
    #: Where ``meta`` came from (named by errors about it).
    meta_path: str = "meta.json"

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - interface
        raise NotImplementedError

    def camera(self, hfov_deg: float | None = None) -> Camera:
        """The camera: full intrinsics from meta.json if given, else the field of view."""
        w, h = self.frame_size()
        return camera_from_meta(self.meta, w, h, hfov_deg, self.meta_path)

    def frame_size(self) -> tuple[int, int]:  # pragma: no cover - interface
        raise NotImplementedError

    def _attitude(self, index: int) -> Attitude | None:
        return self.state.at_frame(index) if self.state is not None else None


class ImageFolderSource(Source):
    """A folder of frames sorted by name, or a flight folder (``frames/`` + meta + state).

    Parameters
    ----------
    path : path
        Flight folder (with ``frames/``) or a plain folder of images.
    fps : float, optional
        Frame rate; overrides ``meta.json``; default 15.
    skip_bad_frames : bool
        Skip (and count) unreadable frames instead of failing.
    """

    def __init__(self, path: str | Path, *, fps: float | None = None, skip_bad_frames: bool = False) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such file or folder")
        if not self.path.is_dir():
            raise InputError(f"{self.path}: not a folder")
        frames_dir = self.path / "frames"
        self.frames_dir = frames_dir if frames_dir.is_dir() else self.path
        self.meta_path = str(self.path / "meta.json")
        self.meta = read_meta(self.path / "meta.json")
        self.fps = check_fps("--fps", "", fps) if fps is not None else float(self.meta.get("fps", 15.0))  # type: ignore[arg-type]
        state_path = self.path / "state.csv"
        self.state = StateLog.read(state_path) if state_path.is_file() else None
        self.files = self._list_frames()
        self.indices = self._frame_indices()
        self.n_frames = len(self.files)
        self.missing = int(self.indices[-1] + 1 - len(self.files))
        if self.missing:
            gap = next(p for p, i, j in zip(self.files, self.indices, self.indices[1:]) if j != i + 1)
            log.warning("%s: %d frame(s) missing from the numbering, the first after %s; the frames keep "
                        "their numbers (their attitude rows and times)", self.frames_dir, self.missing, gap.name)
        self.skip_bad_frames = skip_bad_frames
        self.skipped = []
        self._size: tuple[int, int] | None = None

    def _frame_indices(self) -> list[int]:
        """Each file's frame index: in a flight folder (``frames/000123.png``) the number in its
        name, so a frame lost from the recording leaves a gap instead of moving every later frame
        onto the attitude and truth rows of the one before; elsewhere the position in name order."""
        if self.frames_dir == self.path or not all(p.stem.isdigit() for p in self.files):
            return list(range(len(self.files)))
        self.files.sort(key=lambda p: int(p.stem))
        idx = [int(p.stem) for p in self.files]
        for a, b, i, j in zip(self.files, self.files[1:], idx, idx[1:]):
            if i == j:
                raise InputError(f"{b}: numbered as frame {j} like {a.name}")
        return idx

    def _list_frames(self) -> list[Path]:
        files = []
        for p in sorted(self.frames_dir.iterdir()):
            if p.name in IGNORED_NAMES or p.name.startswith("."):
                continue
            if p.is_dir():
                continue
            if self.frames_dir == self.path and p.name in {"meta.json", "state.csv", "truth.csv"}:
                continue
            if p.suffix.lower() not in IMAGE_EXTS:
                raise InputError(f"{p}: not an image file (expected one of {', '.join(sorted(IMAGE_EXTS))})")
            files.append(p)
        if not files:
            raise InputError(f"{self.frames_dir}: no frames found")
        return files

    def frame_size(self) -> tuple[int, int]:
        """The size of the first frame (the first decodable one with ``skip_bad_frames``)."""
        if self._size is None:
            for p in self.files if self.skip_bad_frames else self.files[:1]:
                img = self._read(p)
                if img is not None:
                    self._size = check_frame_size(img, str(p))
                    break
            else:
                what = "no frame decodes" if self.skip_bad_frames else "cannot decode image (corrupt or truncated)"
                raise InputError(f"{self.files[0] if not self.skip_bad_frames else self.frames_dir}: {what}")
        return self._size

    @staticmethod
    def _read(p: Path) -> NDArray[np.uint8] | None:
        try:
            data = np.fromfile(p, dtype=np.uint8)
        except OSError:
            return None
        if data.size == 0:
            return None
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if img is None:
            return None
        return to_grey(img, str(p))

    def __iter__(self) -> Iterator[Frame]:
        w, h = self.frame_size()
        for i, p in zip(self.indices, self.files):
            img = self._read(p)
            problem = None
            if img is None:
                problem = "cannot decode image (corrupt or truncated)"
            elif img.shape != (h, w):
                problem = f"frame size {img.shape[1]}x{img.shape[0]} differs from the first frame's {w}x{h}"
            if problem is not None:
                if self.skip_bad_frames:
                    log.warning("%s: %s; skipped", p, problem)
                    self.skipped.append(p.name)
                    continue
                raise InputError(f"{p}: {problem}")
            assert img is not None
            yield Frame(i, i / self.fps, img, self._attitude(i), p.name)


#: The FOURCC of FFmpeg's 8-bit grey pixel format.
_Y800 = cv2.VideoWriter_fourcc(*"Y800")


class VideoSource(Source):
    """A video file decoded with OpenCV (FFmpeg backend); colour converted to grey.

    The frames decoded are checked against the container's frame count (from its index, or
    its duration times its rate): a shortfall (a truncated or corrupt file) is an error at
    the end of the iteration, or with ``skip_bad_frames`` a warning and ``missing``. With
    ``skip_bad_frames`` an undecodable frame (the first one too) is skipped and decoding
    goes on after it.
    """

    #: Undecodable frames in a row after which the rest of the file counts as lost.
    MAX_BAD_RUN = 25

    def __init__(self, path: str | Path, *, fps: float | None = None, skip_bad_frames: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        self.skip_bad_frames = skip_bad_frames
        self.skipped = []
        self.missing = 0
        with cv_path(self.path) as p:
            cap = self._open(p)
            try:
                if not cap.isOpened():
                    raise InputError(f"{self.path}: cannot open video (unsupported, truncated or corrupt)")
                img = self._first_frame(cap)
                vfps = cap.get(cv2.CAP_PROP_FPS)
                n = cap.get(cv2.CAP_PROP_FRAME_COUNT)
            finally:
                cap.release()
        self._first = to_grey(img, str(self.path))
        self._size = check_frame_size(self._first, str(self.path))
        meta_path = self.path.with_suffix(".json")
        self.meta_path = str(meta_path)
        self.meta = read_meta(meta_path)
        if fps is not None:
            self.fps = check_fps("--fps", "", fps)
        elif "fps" in self.meta:
            self.fps = float(self.meta["fps"])  # type: ignore[arg-type]
        elif vfps and math.isfinite(vfps) and vfps > 0:
            self.fps = check_fps(str(self.path), "frame rate of the container (give --fps)", vfps)
        else:
            self.fps = 30.0
            log.warning("%s: the container states no frame rate; assuming 30 fps (give --fps)", self.path)
        self.n_frames = int(n) if n and math.isfinite(n) and n > 0 else None
        state_path = self.path.with_name(self.path.stem + "_state.csv")
        self.state = StateLog.read(state_path) if state_path.is_file() else None

    @staticmethod
    def _open(p: str) -> cv2.VideoCapture:
        """The capture; a grey stream (FFV1 grey, ``Y800``) decodes to one channel as it is,
        not to BGR and back (the same values: OpenCV's grey weights sum to one exactly)."""
        cap = cv2.VideoCapture(p)
        if cap.isOpened() and int(cap.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT)) == _Y800:
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        return cap

    def _first_frame(self, cap: cv2.VideoCapture) -> NDArray[np.generic]:
        tries = self.MAX_BAD_RUN if self.skip_bad_frames else 1
        for _ in range(tries):
            ok, img = cap.read()
            if ok and img is not None:
                return img
        raise InputError(f"{self.path}: video has no decodable frames")

    def frame_size(self) -> tuple[int, int]:
        return self._size

    def __iter__(self) -> Iterator[Frame]:
        w, h = self._size
        bad: list[tuple[int, str]] = []           # the current run of undecodable frames
        i = 0
        with cv_path(self.path) as p:
            cap = self._open(p)
            try:
                while self.n_frames is None or i < self.n_frames or not bad:
                    ok, img = cap.read()
                    problem = None
                    if not ok or img is None:
                        if self.n_frames is None or i >= self.n_frames or not self.skip_bad_frames:
                            break
                        problem = "cannot decode frame"
                    elif img.shape[:2] != (h, w):
                        problem = f"frame size {img.shape[1]}x{img.shape[0]} differs from the first frame's {w}x{h}"
                        if not self.skip_bad_frames:
                            raise InputError(f"{self.path}: frame {i}: {problem}")
                    if problem is not None:
                        bad.append((i, problem))
                        self.skipped.append(f"{self.path.name}#{i}")
                        i += 1
                        if len(bad) >= self.MAX_BAD_RUN:
                            break
                        continue
                    self._warn_skipped(bad)
                    yield Frame(i, i / self.fps, to_grey(img, f"{self.path}#{i}"), self._attitude(i),
                                f"{self.path.name}#{i}")
                    i += 1
            finally:
                cap.release()
        self._warn_skipped(bad)
        self._account(i)

    def _warn_skipped(self, bad: list[tuple[int, str]]) -> None:
        """One warning for a run of skipped frames."""
        if not bad:
            return
        a, b = bad[0][0], bad[-1][0]
        which = f"frame {a}" if a == b else f"frames {a}-{b}"
        log.warning("%s: %s: %s; skipped", self.path, which, bad[0][1])
        bad.clear()

    def _account(self, read: int) -> None:
        """Compare the frames read with the container's count (class docstring)."""
        n = self.n_frames
        if n is None or read >= n:
            return
        lost = n - read
        msg = (f"{self.path}: the video ended after {read} of the {n} frames its container announces "
               f"({n / self.fps:.2f} s at {self.fps:g} fps): truncated or corrupt")
        if not self.skip_bad_frames:
            raise InputError(msg + " (--skip-bad-frames processes what decodes)")
        self.missing = lost
        log.warning("%s; %d frame(s) missing", msg, lost)


class CameraSource(Source):
    """A live camera through OpenCV. Frames are grabbed on a thread; when the consumer is
    slower than the camera, older frames are dropped (counted in ``dropped``) so the
    pipeline never lags without bound."""

    def __init__(self, device: int | str, *, fps: float | None = None, max_frames: int | None = None,
                 capture: object | None = None, stall_s: float = 5.0) -> None:
        self.path = Path(str(device))
        self.device = device
        self.url = device if isinstance(device, str) and is_stream_url(device) else None
        # ``capture``: anything with OpenCV's read()/get()/isOpened()/release() (tests inject one)
        self.cap = capture if capture is not None else cv2.VideoCapture(device)
        what = f"stream {device}" if self.url else f"camera {device}"
        if not self.cap.isOpened():
            raise InputError(f"{what}: cannot open " + ("the stream" if what.startswith("stream") else "device"))
        cfps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (cfps if cfps and cfps > 0 else 30.0))
        self.meta = {}
        self.state = None
        self.skipped = []
        self.dropped = 0
        self.max_frames = max_frames
        self.stall_s = float(stall_s)           # no frame for this long: the camera stopped delivering
        self.stalled = False
        ok, img = self.cap.read()
        if not ok:
            raise InputError(f"{what}: no frames")
        self._first = to_grey(img, str(device))
        check_frame_size(self._first, what)

    def frame_size(self) -> tuple[int, int]:
        return (self._first.shape[1], self._first.shape[0])

    def __iter__(self) -> Iterator[Frame]:
        q: "queue.Queue[tuple[int, float, NDArray[np.uint8]]]" = queue.Queue(maxsize=1)
        stop = threading.Event()
        t0 = time.monotonic()

        def grab() -> None:
            i = 0
            while not stop.is_set():
                ok, img = self.cap.read()
                if not ok:
                    break
                item = (i, time.monotonic() - t0, to_grey(img, str(self.device)))
                i += 1
                try:
                    q.put_nowait(item)
                except queue.Full:
                    try:
                        q.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass
                    q.put_nowait(item)
            stop.set()

        th = threading.Thread(target=grab, daemon=True)
        th.start()
        n = 0
        last = time.monotonic()
        try:
            while not (stop.is_set() and q.empty()):
                try:
                    i, t, img = q.get(timeout=min(0.5, self.stall_s))
                except queue.Empty:
                    if time.monotonic() - last > self.stall_s:
                        self.stalled = True
                        log.warning("camera %s: no frame for %g s; the camera stopped delivering, "
                                    "the run ends here", self.device, self.stall_s)
                        break
                    continue
                last = time.monotonic()
                yield Frame(i, t, img, None, f"camera{self.device}#{i}")
                n += 1
                if self.max_frames is not None and n >= self.max_frames:
                    break
        finally:
            stop.set()
            th.join(timeout=2)
            self.cap.release()


class RecordingSource(Source):
    """A flight recording: ``video/NNNNNN/`` (PNG frames) or ``video/NNNNNN.mkv`` (FFV1) segments
    with their ``.csv`` index, ``state.csv``, ``meta.json``.

    Each frame gets the index and time it had when it was recorded (the segment's ``.csv``)
    and the attitude it carried (the ``state.csv`` row of its index; none without one), so
    the pipeline sees what it saw live. ``state`` (the attitude log the stabiliser
    interpolates) is the recorded ``state.csv`` only when the live run had one
    (``meta.json``: ``recorder.state_log``), as a flight folder's run does; a MAVLink-fed
    run had none. A recording cut short (a kill) reads up to its last complete frame: the
    segments are read in order, each as far as both its video and its index go, and the
    first segment that ends short ends the recording.
    """

    def __init__(self, path: str | Path, *, fps: float | None = None) -> None:
        self.path = Path(path)
        self.meta = read_meta(self.path / "meta.json")
        video = self.path / RECORDING_DIR
        self.segments = sorted([*video.glob("*.mkv"), *(p for p in video.glob("[0-9]*") if p.is_dir())])
        if not self.segments:
            raise InputError(f"{self.path / RECORDING_DIR}: no video segments")
        self.index: list[list[tuple[int, float]]] = []
        for seg in self.segments:
            rows = seg.with_suffix(".csv")
            if not rows.is_file():
                raise InputError(f"{rows}: missing (each video segment needs its frame index)")
            raw = read_columns(rows, ("frame", "time_s"), what="frame index")
            try:
                self.index.append([(int(f), float(t)) for f, t in zip(raw["frame"], raw["time_s"])])
            except ValueError as exc:
                raise InputError(f"{rows}: not a number ({exc})") from None
        state_path = self.path / "state.csv"
        with_rows = state_path.is_file() and state_path.read_text(encoding="utf-8").count("\n") > 1
        log = StateLog.read(state_path) if with_rows else None   # header only: no frame had an attitude
        self.attitude_log = log
        rec = self.meta.get("recorder", {})
        self.state = log if isinstance(rec, dict) and rec.get("state_log") else None
        self.fps = float(fps if fps is not None else self.meta.get("fps", 15.0))  # type: ignore[arg-type]
        self.n_frames = sum(len(rows) for rows in self.index)
        self.skipped = []
        img = next((im for im in self._images(self.segments[0])), None)
        if img is None:
            raise InputError(f"{self.segments[0]}: no decodable frames")
        self._size = (img.shape[1], img.shape[0])

    @staticmethod
    def _open(video: Path) -> "cv2.VideoCapture":
        cap = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
        if not cap.isOpened():
            raise InputError(f"{video}: cannot open video (unsupported or corrupt)")
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)        # FFV1 grey decodes to one channel as is
        return cap

    @classmethod
    def _images(cls, seg: Path) -> Iterator[NDArray[np.generic]]:
        """A segment's frames in order, up to the first that does not decode (or is missing)."""
        if seg.is_dir():                             # PNG frames 000000.png, 000001.png, ...
            k = 0
            while True:
                img = ImageFolderSource._read(seg / f"{k:06d}.png")
                if img is None:
                    return
                yield img
                k += 1
        cap = cls._open(seg)
        try:
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    return
                yield img
        finally:
            cap.release()

    def frame_size(self) -> tuple[int, int]:
        return self._size

    def __iter__(self) -> Iterator[Frame]:
        log = self.attitude_log
        for seg, rows in zip(self.segments, self.index):
            images = self._images(seg)
            n = 0
            try:
                for (index, t), img in zip(rows, images):
                    n += 1
                    att = log.at_frame(index) if log is not None else None
                    yield Frame(index, t, to_grey(img, f"{seg}#{index}"), att, f"{seg.name}#{index}")
            finally:
                images.close()
            if n < len(rows):
                return                               # cut short: up to the last complete frame


def is_recording(path: Path) -> bool:
    """Whether ``path`` is a flight recording folder (:class:`RecordingSource`)."""
    return (path / RECORDING_DIR).is_dir() and (path / "meta.json").is_file() and not (path / "frames").is_dir()


def is_stream_url(spec: str) -> bool:
    """Whether ``spec`` names a network stream (``scheme://...``, e.g. an IP camera's RTSP URL)."""
    import re

    return re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", spec) is not None and not spec.startswith("file://")


def open_source(spec: str | Path, *, fps: float | None = None, skip_bad_frames: bool = False) -> Source:
    """Open a flight folder, flight recording, image folder, video file, ``camera:N`` live device or
    a stream URL (``rtsp://...``: :class:`CameraSource` through OpenCV's FFmpeg back end)."""
    s = str(spec)
    if s.startswith("camera:"):
        dev = s.split(":", 1)[1]
        return CameraSource(int(dev) if dev.isdigit() else dev, fps=fps)
    if is_stream_url(s):                             # rtsp://, http://, udp://: a live stream through FFmpeg
        return CameraSource(s, fps=fps)
    p = Path(s)
    if p.is_dir() and is_recording(p):
        return RecordingSource(p, fps=fps)
    if p.is_dir():
        return ImageFolderSource(p, fps=fps, skip_bad_frames=skip_bad_frames)
    if p.is_file():
        if p.suffix.lower() in VIDEO_EXTS:
            return VideoSource(p, fps=fps, skip_bad_frames=skip_bad_frames)
        raise InputError(f"{p}: not a folder of frames nor a video file ({', '.join(sorted(VIDEO_EXTS))})")
    raise InputError(f"{p}: no such file or folder")
