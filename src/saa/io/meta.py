"""``meta.json`` of a flight (or ``VIDEO.json`` beside a video): read and check it as a whole.

Every field the pipeline uses is checked for its type and range before the first frame,
and every problem is one :class:`~saa.core.errors.InputError` naming the file and field::

    fps          number in [MIN_FPS, MAX_FPS]
    hfov_deg     number in (0, 180)
    n_frames     integer >= 0
    camera       object: fx, fy, cx, cy finite numbers (fx, fy > 0; all four or none),
                 dist a list of finite numbers, width/height (optional) integers that
                 must equal the frame size; the principal point inside the image

A number written as a string, ``null`` or ``true`` is an error (JSON has numbers).
:func:`camera_from_meta` builds the camera after the frame size is known.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ..core.camera import Camera
from ..core.errors import ConfigError, InputError

#: The frame rates a source may have (frames per second).
MIN_FPS = 0.1
MAX_FPS = 1000.0
CAMERA_KEYS = ("fx", "fy", "cx", "cy")


def _number(where: str, key: str, v: Any, lo: float | None = None, hi: float | None = None, *,
            lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> float:
    where = f"{where}: {key}" if key else where
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{where}: must be a number, got {json.dumps(v)}")
    if not math.isfinite(v):
        raise InputError(f"{where}: must be a finite number, got {v}")
    if integer and int(v) != v:
        raise InputError(f"{where}: must be an integer, got {v}")
    if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and (v > hi or (hi_open and v == hi))):
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        rng = f"{lb}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{rb}"
        raise InputError(f"{where}: must be in {rng}, got {v:g}")
    return float(v)


def check_fps(where: str, key: str, v: Any) -> float:
    """A frame rate in [MIN_FPS, MAX_FPS]."""
    return _number(where, key, v, MIN_FPS, MAX_FPS)


def check_meta(meta: Any, where: str) -> dict[str, Any]:
    """Check a parsed meta.json (module docstring); return it."""
    if not isinstance(meta, dict):
        raise InputError(f"{where}: must hold a JSON object, got {type(meta).__name__}")
    if "fps" in meta:
        check_fps(where, "fps", meta["fps"])
    if "hfov_deg" in meta:
        _number(where, "hfov_deg", meta["hfov_deg"], 0, 180, lo_open=True, hi_open=True)
    if "n_frames" in meta:
        _number(where, "n_frames", meta["n_frames"], 0, None, integer=True)
    for k in ("width", "height"):
        if k in meta:
            _number(where, k, meta[k], 1, None, integer=True)
    cam = meta.get("camera")
    if cam is None and "camera" not in meta:
        return meta
    if not isinstance(cam, dict):
        raise InputError(f"{where}: camera: must be an object, got {json.dumps(cam)}")
    present = [k for k in CAMERA_KEYS if k in cam]
    if present and len(present) < len(CAMERA_KEYS):
        missing = [k for k in CAMERA_KEYS if k not in cam]
        raise InputError(f"{where}: camera: has {', '.join(present)} but not {', '.join(missing)} "
                         "(give all of fx, fy, cx, cy, or none)")
    for k in present:
        lo = 0.0 if k in ("fx", "fy") else None
        _number(where, f"camera.{k}", cam[k], lo, None, lo_open=lo is not None)
    if "dist" in cam:
        d = cam["dist"]
        if not isinstance(d, list):
            raise InputError(f"{where}: camera.dist: must be a list of numbers, got {json.dumps(d)}")
        if len(d) not in (0, 4, 5, 8, 12, 14):
            raise InputError(f"{where}: camera.dist: OpenCV takes 4, 5, 8, 12 or 14 coefficients, got {len(d)}")
        for i, v in enumerate(d):
            _number(where, f"camera.dist[{i}]", v)
    for k in ("width", "height"):
        if k in cam:
            _number(where, f"camera.{k}", cam[k], 1, None, integer=True)
    if "hfov_deg" in cam:
        _number(where, "camera.hfov_deg", cam["hfov_deg"], 0, 180, lo_open=True, hi_open=True)
    return meta


def read_meta(path: Path) -> dict[str, Any]:
    """Read and check a meta.json (``{}`` when the file is absent)."""
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: not valid JSON (nested too deeply)") from None
    return check_meta(meta, str(path))


def camera_from_meta(meta: dict[str, Any], width: int, height: int, hfov_deg: float | None,
                     where: str) -> Camera:
    """The camera of checked ``meta`` for frames of ``width x height`` (``hfov_deg`` wins)."""
    cam = meta.get("camera") if isinstance(meta.get("camera"), dict) else {}
    for k, n in (("width", width), ("height", height)):
        if k in cam and int(cam[k]) != n:
            raise InputError(f"{where}: camera.{k}: {int(cam[k])} does not match the frames' "
                             f"{width}x{height} (a camera block for another frame size)")
        if k in meta and int(meta[k]) != n:
            raise InputError(f"{where}: {k}: {int(meta[k])} does not match the frames' {width}x{height} "
                             "(a meta.json of another recording?)")
    try:
        if hfov_deg is None and "fx" in cam:
            c = Camera(width, height, float(cam["fx"]), float(cam["fy"]), float(cam["cx"]), float(cam["cy"]),
                       tuple(float(v) for v in cam.get("dist", ())))
            if not (-0.5 <= c.cx <= width - 0.5 and -0.5 <= c.cy <= height - 0.5):
                raise InputError(f"{where}: camera: principal point ({c.cx:g}, {c.cy:g}) lies outside the "
                                 f"{width}x{height} frames")
            return c
        h = hfov_deg if hfov_deg is not None else meta.get("hfov_deg", 51.0)
        return Camera.from_hfov(float(h), width, height)
    except ConfigError as exc:
        raise InputError(f"{where}: {exc}") from None
