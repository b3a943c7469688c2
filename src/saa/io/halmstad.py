"""The Halmstad drone-detection dataset: label CSVs and the clip index.

Svanström, Alonso-Fernandez, Englund, "A dataset for multi-sensor drone detection",
*Data in Brief* 39 (2021). The copy this project uses is laid out as::

    DATASET/
      Video_IR/IR_<CLASS>_<NNN>.mp4      320x256 thermal, 30 fps, H.264
      Video_V/V_<CLASS>_<NNN>.mp4        640x512 visible, 30 fps, H.264
      labels_csv/IR/<seq>_LABELS.csv     frame,label,x,y,width,height
      labels_csv/V/<seq>_LABELS.csv
      sequences.csv                      one row per clip

Label convention (the dataset README): ``frame`` is a 0-based index of decoded
frames; ``x, y`` is the top-left corner of the box in MATLAB's **1-based** pixel
coordinates (pixel (1, 1) has its centre at (1, 1)); one row per object per frame.
This module converts to the project's convention (0-based, (0, 0) the centre of the
top-left pixel)::

    cx = x - 1 + w / 2,    cy = y - 1 + h / 2

and keeps the box size, so the box covers ``[cx - w/2, cx + w/2] x [cy - h/2, cy + h/2]``
in 0-based coordinates.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from .flight import Truth

LABEL_HEADER = ("frame", "label", "x", "y", "width", "height")
#: Class names in the dataset, and the integer code stored in ``Truth.extra["class_id"]``.
CLASSES = ("AIRPLANE", "BIRD", "DRONE", "HELICOPTER")
SENSORS = ("IR", "V")
DEFAULT_FPS = 30.0


def is_label_csv(path: str | Path) -> bool:
    """Whether ``path`` is a Halmstad label CSV (judged by its header line)."""
    p = Path(path)
    if not p.is_file() or p.suffix.lower() != ".csv":
        return False
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError):
        return False
    return tuple(h.strip().lower() for h in first.split(",")) == LABEL_HEADER


def read_labels(path: str | Path, *, fps: float = DEFAULT_FPS) -> Truth:
    """Read one Halmstad label CSV into :class:`saa.io.flight.Truth`.

    Parameters
    ----------
    path : str or Path
        ``<seq>_LABELS.csv`` with the header ``frame,label,x,y,width,height``.
    fps : float
        Frame rate used to fill ``time_s = frame / fps`` (the dataset is 30 fps).

    Returns
    -------
    Truth
        One row per object per frame. ``x, y``: box centre in 0-based pixels;
        ``range_m``: NaN (the dataset has no metric range); ``target_id``: the
        object's order within its frame (0, 1, ...); ``extra``: ``box_w``,
        ``box_h`` (pixels) and ``class_id`` (index into :data:`CLASSES`).

    Raises
    ------
    InputError
        Missing file, wrong header, a field that is not a number, an unknown
        class, a negative frame or a non-positive box size; the message names the
        file and the line.

    Notes
    -----
    MATLAB stores the top-left corner in 1-based coordinates, so the centre in
    0-based coordinates is ``cx = x - 1 + w/2``, ``cy = y - 1 + h/2``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "V_DRONE_001_LABELS.csv"
    >>> _ = p.write_text("frame,label,x,y,width,height\\n3,DRONE,11,21,4,6\\n")
    >>> t = read_labels(p)
    >>> float(t.x[0]), float(t.y[0]), float(t.time_s[0])
    (12.0, 23.0, 0.1)
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such label file")
    if not (fps > 0 and math.isfinite(fps)):
        raise InputError(f"{p}: fps must be positive, got {fps}")
    with open(p, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(h.strip().lower() for h in rows[0]) != LABEL_HEADER:
        raise InputError(f"{p}: not a Halmstad label CSV (header must be {','.join(LABEL_HEADER)})")
    frame, cls_id, x, y, w, h = [], [], [], [], [], []
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(LABEL_HEADER):
            raise InputError(f"{p}: line {ln}: expected 6 fields, got {len(row)}")
        label = row[1].strip().upper()
        if label not in CLASSES:
            raise InputError(f"{p}: line {ln}: unknown class {row[1]!r} (expected one of {', '.join(CLASSES)})")
        try:
            f = float(row[0])
            vals = [float(c) for c in row[2:]]
        except ValueError:
            raise InputError(f"{p}: line {ln}: not a number in {row!r}") from None
        if f < 0 or f != int(f):
            raise InputError(f"{p}: line {ln}: frame must be a non-negative integer, got {row[0]!r}")
        if not all(math.isfinite(v) for v in vals) or vals[2] <= 0 or vals[3] <= 0:
            raise InputError(f"{p}: line {ln}: box must be finite with positive width and height")
        frame.append(int(f))
        cls_id.append(CLASSES.index(label))
        x.append(vals[0])
        y.append(vals[1])
        w.append(vals[2])
        h.append(vals[3])
    fr = np.asarray(frame, dtype=np.int64)
    bw = np.asarray(w, dtype=float)
    bh = np.asarray(h, dtype=float)
    cx = np.asarray(x, dtype=float) - 1.0 + bw / 2.0
    cy = np.asarray(y, dtype=float) - 1.0 + bh / 2.0
    order = np.argsort(fr, kind="stable")
    fr, cx, cy, bw, bh = fr[order], cx[order], cy[order], bw[order], bh[order]
    cid = np.asarray(cls_id, dtype=float)[order]
    # target_id: order of the object within its frame (0, 1, ...).
    tid = np.zeros(len(fr), dtype=np.int64)
    if len(fr):
        starts = np.r_[0, np.flatnonzero(np.diff(fr)) + 1]
        run = np.repeat(starts, np.diff(np.r_[starts, len(fr)]))
        tid = np.arange(len(fr)) - run
    return Truth(fr, fr / float(fps), tid, cx, cy, np.full(len(fr), np.nan),
                 {"box_w": bw, "box_h": bh, "class_id": cid})


@dataclass(frozen=True)
class Clip:
    """One row of ``sequences.csv`` with the paths of its video and labels."""

    sequence: str
    sensor: str
    cls: str
    distance_bin: str
    width: int
    height: int
    fps: float
    n_frames: int
    n_labelled_frames: int
    video: Path
    labels: Path
    global_shift_px: float = math.nan


def read_sequences(dataset_dir: str | Path) -> list[Clip]:
    """Read the clip index ``sequences.csv`` of a Halmstad dataset folder.

    Only clips whose video and label files are present are returned, so a copy
    with part of the dataset held out reads as what it holds.

    Raises
    ------
    InputError
        The folder or its ``sequences.csv`` is missing or lacks a required column.
    """
    d = Path(dataset_dir)
    idx = d / "sequences.csv"
    if not idx.is_file():
        raise InputError(f"{d}: not a Halmstad dataset folder (no sequences.csv)")
    with open(idx, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        need = ("sequence", "sensor", "cls", "distance_bin", "width", "height", "fps", "n_frames",
                "n_labelled_frames")
        missing = [c for c in need if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"{idx}: missing column(s) {', '.join(missing)}")
        clips = []
        for ln, r in enumerate(reader, start=2):
            s, sensor = r["sequence"].strip(), r["sensor"].strip().upper()
            video = d / f"Video_{sensor}" / f"{s}.mp4"
            labels = d / "labels_csv" / sensor / f"{s}_LABELS.csv"
            if not (video.is_file() and labels.is_file()):
                continue
            try:
                shift = r.get("global_shift_p90_px_per_5frames") or "nan"
                clips.append(Clip(s, sensor, r["cls"].strip().upper(), r["distance_bin"].strip().upper(),
                                  int(r["width"]), int(r["height"]), float(r["fps"]), int(r["n_frames"]),
                                  int(r["n_labelled_frames"]), video, labels, float(shift)))
            except ValueError:
                raise InputError(f"{idx}: line {ln}: bad number in {s!r}") from None
    return clips


def labels_for_video(video: str | Path) -> Path | None:
    """The label CSV belonging to a dataset clip ``.../Video_<S>/<seq>.mp4``, if present."""
    v = Path(video)
    sensor = v.parent.name.removeprefix("Video_")
    cand = v.parent.parent / "labels_csv" / sensor / f"{v.stem}_LABELS.csv"
    return cand if cand.is_file() else None
