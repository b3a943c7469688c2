"""Test media: tiny videos written with OpenCV, their index moved first, cut or corrupted."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"udta"}


def write_mp4(path: Path, n: int = 30, size: tuple[int, int] = (64, 48), fps: float = 15.0) -> Path:
    """An MPEG-4 Part 2 video of ``n`` moving-noise frames (index last, as OpenCV writes it)."""
    w, h = size
    rng = np.random.default_rng(0)
    base = (rng.random((h, w)) * 200 + 20).astype(np.uint8)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h), True)
    assert vw.isOpened()
    for i in range(n):
        vw.write(cv2.cvtColor(np.roll(base, i, axis=1), cv2.COLOR_GRAY2BGR))
    vw.release()
    return path


def _atoms(data: bytes, start: int = 0, end: int | None = None):
    end = len(data) if end is None else end
    i = start
    while i + 8 <= end:
        size, kind = struct.unpack(">I4s", data[i:i + 8])
        hdr = 8
        if size == 1:
            size = struct.unpack(">Q", data[i + 8:i + 16])[0]
            hdr = 16
        elif size == 0:
            size = end - i
        yield i, size, hdr, kind
        i += size


def _shift_offsets(moov: bytearray, delta: int, start: int = 8, end: int | None = None) -> None:
    for i, size, hdr, kind in list(_atoms(bytes(moov), start, end)):
        if kind in CONTAINERS:
            _shift_offsets(moov, delta, i + hdr, i + size)
        elif kind == b"stco":
            n = struct.unpack(">I", moov[i + 12:i + 16])[0]
            for k in range(n):
                p = i + 16 + 4 * k
                struct.pack_into(">I", moov, p, struct.unpack(">I", moov[p:p + 4])[0] + delta)
        elif kind == b"co64":
            n = struct.unpack(">I", moov[i + 12:i + 16])[0]
            for k in range(n):
                p = i + 16 + 8 * k
                struct.pack_into(">Q", moov, p, struct.unpack(">Q", moov[p:p + 8])[0] + delta)


def index_first(src: Path, dst: Path) -> Path:
    """Rewrite an MP4 with its ``moov`` index before the media data ("fast start")."""
    data = src.read_bytes()
    atoms = list(_atoms(data))
    moov_i = next(a for a in atoms if a[3] == b"moov")
    moov = bytearray(data[moov_i[0]:moov_i[0] + moov_i[1]])
    first_mdat = next(a for a in atoms if a[3] == b"mdat")
    _shift_offsets(moov, len(moov), 8, len(moov))
    out = bytearray()
    for i, size, _, kind in atoms:
        if i == first_mdat[0]:
            out += moov
        if kind != b"moov":
            out += data[i:i + size]
    dst.write_bytes(bytes(out))
    return dst


def cut(src: Path, dst: Path, fraction: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[:int(len(data) * fraction)])
    return dst


def corrupt_middle(src: Path, dst: Path, fraction: float = 0.3) -> Path:
    """Overwrite the middle ``fraction`` of the media data with zeros (index kept)."""
    data = bytearray(src.read_bytes())
    mdat = next(a for a in _atoms(bytes(data)) if a[3] == b"mdat")
    a0 = mdat[0] + mdat[2]
    n = mdat[1] - mdat[2]
    lo = a0 + int(n * (0.5 - fraction / 2))
    data[lo:lo + int(n * fraction)] = bytes(int(n * fraction))
    dst.write_bytes(bytes(data))
    return dst
