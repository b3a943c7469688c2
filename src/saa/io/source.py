"""Frame sources: flight folders, image folders, video files, live cameras.

Every source yields :class:`saa.core.frame.Frame` records with 8-bit grey images and
offers ``meta`` (dict), ``fps``, ``state`` (a :class:`StateLog` or None) and
``camera(hfov_deg)``. Bad input raises :class:`saa.core.errors.InputError` with a
one-line message naming the file and the problem.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.camera import Camera
from ..core.errors import InputError
from ..core.frame import Attitude, Frame
from .table import read_columns

IMAGE_EXTS = {".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".jpg", ".jpeg"}
VIDEO_EXTS = {".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".ts"}
IGNORED_NAMES = {".DS_Store", "Thumbs.db", "desktop.ini"}

STATE_REQUIRED = ("frame", "time_s", "roll_rad", "pitch_rad", "yaw_rad")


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


@dataclass(frozen=True)
class StateLog:
    """Platform state per frame from ``state.csv`` (attitude in radians).

    Attributes
    ----------
    frame : (N,) int64
    time_s, roll, pitch, yaw : (N,) float64
    extra : dict of str to (N,) float64
        Optional columns (lat_deg, lon_deg, alt_m, vn_mps, ...).
    """

    frame: NDArray[np.int64]
    time_s: NDArray[np.float64]
    roll: NDArray[np.float64]
    pitch: NDArray[np.float64]
    yaw: NDArray[np.float64]
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @classmethod
    def read(cls, path: str | Path) -> "StateLog":
        """Read and validate a state log; NaN, gaps in columns or bad numbers are errors."""
        path = Path(path)
        raw = read_columns(path, STATE_REQUIRED, what="state log")
        cols: dict[str, list[float]] = {}
        for h, vals in raw.items():
            out = []
            for i, c in enumerate(vals):
                try:
                    v = float(c)
                except ValueError:
                    raise InputError(f"{path}: line {i + 2}: column {h}: not a number: {c!r}") from None
                if not math.isfinite(v) and h in STATE_REQUIRED:
                    raise InputError(f"{path}: line {i + 2}: column {h}: {c} is not a finite number")
                out.append(v)
            cols[h] = out
        if not cols["frame"]:
            raise InputError(f"{path}: no rows")
        fr = np.asarray(cols["frame"], dtype=np.int64)
        if np.any(np.diff(fr) <= 0):
            raise InputError(f"{path}: frame column must be strictly increasing")
        extra = {h: np.asarray(v) for h, v in cols.items() if h not in STATE_REQUIRED}
        return cls(fr, np.asarray(cols["time_s"]), np.asarray(cols["roll_rad"]),
                   np.asarray(cols["pitch_rad"]), np.asarray(cols["yaw_rad"]), extra)

    def at_frame(self, index: int) -> Attitude | None:
        """The attitude logged for frame ``index`` (None if that frame has no row)."""
        i = int(np.searchsorted(self.frame, index))
        if i < len(self.frame) and self.frame[i] == index:
            return Attitude(float(self.roll[i]), float(self.pitch[i]), float(self.yaw[i]))
        return None

    def at_time(self, t: float) -> Attitude:
        """Attitude linearly interpolated at time ``t`` (yaw unwrapped first)."""
        yaw = np.unwrap(self.yaw)
        return Attitude(float(np.interp(t, self.time_s, self.roll)),
                        float(np.interp(t, self.time_s, self.pitch)),
                        float(np.interp(t, self.time_s, yaw)))


class Source:
    """Base class: iterate to get frames."""

    path: Path
    meta: dict[str, object]
    state: StateLog | None = None
    fps: float = 15.0
    n_frames: int | None = None
    skipped: list[str]

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - interface
        raise NotImplementedError

    def camera(self, hfov_deg: float | None = None) -> Camera:
        """The camera: full intrinsics from meta.json if given, else the field of view."""
        w, h = self.frame_size()
        return Camera.from_meta(self.meta, w, h, hfov_deg)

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
        self.meta = self._read_meta()
        self.fps = float(fps if fps is not None else self.meta.get("fps", 15.0))  # type: ignore[arg-type]
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise InputError(f"{self.path}: fps must be positive, got {self.fps}")
        state_path = self.path / "state.csv"
        self.state = StateLog.read(state_path) if state_path.is_file() else None
        self.files = self._list_frames()
        self.n_frames = len(self.files)
        self.skip_bad_frames = skip_bad_frames
        self.skipped = []
        self._size: tuple[int, int] | None = None

    def _read_meta(self) -> dict[str, object]:
        p = self.path / "meta.json"
        if not p.is_file():
            return {}
        try:
            meta = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{p}: not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise InputError(f"{p}: must hold a JSON object")
        return meta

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
        if self._size is None:
            img = self._read(self.files[0])
            if img is None:
                raise InputError(f"{self.files[0]}: cannot decode image (corrupt or truncated)")
            self._size = (img.shape[1], img.shape[0])
        return self._size

    @staticmethod
    def _read(p: Path) -> NDArray[np.uint8] | None:
        data = np.fromfile(p, dtype=np.uint8)
        if data.size == 0:
            return None
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if img is None:
            return None
        return to_grey(img, str(p))

    def __iter__(self) -> Iterator[Frame]:
        w, h = self.frame_size()
        for i, p in enumerate(self.files):
            img = self._read(p)
            problem = None
            if img is None:
                problem = "cannot decode image (corrupt or truncated)"
            elif img.shape != (h, w):
                problem = f"frame size {img.shape[1]}x{img.shape[0]} differs from the first frame's {w}x{h}"
            if problem is not None:
                if self.skip_bad_frames:
                    warnings.warn(f"{p}: {problem}; skipped", stacklevel=2)
                    self.skipped.append(p.name)
                    continue
                raise InputError(f"{p}: {problem}")
            assert img is not None
            yield Frame(i, i / self.fps, img, self._attitude(i), p.name)


class VideoSource(Source):
    """A video file decoded with OpenCV (FFmpeg backend); colour converted to grey."""

    def __init__(self, path: str | Path, *, fps: float | None = None, skip_bad_frames: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise InputError(f"{self.path}: cannot open video (unsupported or corrupt)")
        ok, img = cap.read()
        if not ok or img is None:
            cap.release()
            raise InputError(f"{self.path}: video has no decodable frames")
        self._first = to_grey(img, str(self.path))
        vfps = cap.get(cv2.CAP_PROP_FPS)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        meta_path = self.path.with_suffix(".json")
        self.meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.fps = float(fps or self.meta.get("fps") or (vfps if vfps and vfps > 0 else 30.0))  # type: ignore[arg-type]
        self.n_frames = n if n > 0 else None
        state_path = self.path.with_name(self.path.stem + "_state.csv")
        self.state = StateLog.read(state_path) if state_path.is_file() else None
        self.skipped = []

    def frame_size(self) -> tuple[int, int]:
        return (self._first.shape[1], self._first.shape[0])

    def __iter__(self) -> Iterator[Frame]:
        cap = cv2.VideoCapture(str(self.path))
        try:
            i = 0
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    break
                grey = to_grey(img, f"{self.path}#{i}")
                yield Frame(i, i / self.fps, grey, self._attitude(i), f"{self.path.name}#{i}")
                i += 1
        finally:
            cap.release()


class CameraSource(Source):
    """A live camera through OpenCV. Frames are grabbed on a thread; when the consumer is
    slower than the camera, older frames are dropped (counted in ``dropped``) so the
    pipeline never lags without bound."""

    def __init__(self, device: int | str, *, fps: float | None = None, max_frames: int | None = None,
                 capture: object | None = None) -> None:
        self.path = Path(str(device))
        self.device = device
        # ``capture``: anything with OpenCV's read()/get()/isOpened()/release() (tests inject one)
        self.cap = capture if capture is not None else cv2.VideoCapture(device)
        if not self.cap.isOpened():
            raise InputError(f"camera {device}: cannot open device")
        cfps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (cfps if cfps and cfps > 0 else 30.0))
        self.meta = {}
        self.state = None
        self.skipped = []
        self.dropped = 0
        self.max_frames = max_frames
        ok, img = self.cap.read()
        if not ok:
            raise InputError(f"camera {device}: no frames")
        self._first = to_grey(img, str(device))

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
        try:
            while not (stop.is_set() and q.empty()):
                try:
                    i, t, img = q.get(timeout=0.5)
                except queue.Empty:
                    continue
                yield Frame(i, t, img, None, f"camera{self.device}#{i}")
                n += 1
                if self.max_frames is not None and n >= self.max_frames:
                    break
        finally:
            stop.set()
            th.join(timeout=2)
            self.cap.release()


def open_source(spec: str | Path, *, fps: float | None = None, skip_bad_frames: bool = False) -> Source:
    """Open a flight folder, image folder, video file, or ``camera:N`` live device."""
    s = str(spec)
    if s.startswith("camera:"):
        dev = s.split(":", 1)[1]
        return CameraSource(int(dev) if dev.isdigit() else dev, fps=fps)
    p = Path(s)
    if p.is_dir():
        return ImageFolderSource(p, fps=fps, skip_bad_frames=skip_bad_frames)
    if p.is_file():
        if p.suffix.lower() in VIDEO_EXTS:
            return VideoSource(p, fps=fps, skip_bad_frames=skip_bad_frames)
        raise InputError(f"{p}: not a folder of frames nor a video file ({', '.join(sorted(VIDEO_EXTS))})")
    raise InputError(f"{p}: no such file or folder")
