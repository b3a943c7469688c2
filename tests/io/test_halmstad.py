"""Halmstad label reader (1-based MATLAB boxes -> 0-based centres), clip index, video input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from saa.core.errors import InputError
from saa.io.halmstad import CLASSES, is_label_csv, labels_for_video, read_labels, read_sequences
from saa.io.source import open_source

HEADER = "frame,label,x,y,width,height\n"


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_centre_is_zero_based(tmp_path: Path) -> None:
    # README convention: cx = x - 1 + w/2, cy = y - 1 + h/2 (hand-worked below).
    p = _write(tmp_path / "V_DRONE_001_LABELS.csv",
               HEADER + "0,DRONE,1,1,2,2\n5,AIRPLANE,101.5,51.25,20,10\n5,BIRD,10,10,4,4\n")
    t = read_labels(p)
    assert len(t) == 3
    np.testing.assert_allclose(t.x, [1.0, 110.5, 11.0])
    np.testing.assert_allclose(t.y, [1.0, 55.25, 11.0])
    np.testing.assert_allclose(t.extra["box_w"], [2, 20, 4])
    np.testing.assert_allclose(t.extra["box_h"], [2, 10, 4])
    assert [CLASSES[int(c)] for c in t.extra["class_id"]] == ["DRONE", "AIRPLANE", "BIRD"]
    np.testing.assert_array_equal(t.frame, [0, 5, 5])
    np.testing.assert_array_equal(t.target_id, [0, 0, 1])  # per object within a frame
    np.testing.assert_allclose(t.time_s, [0.0, 5 / 30, 5 / 30])
    assert np.isnan(t.range_m).all()
    assert is_label_csv(p)


def test_centre_matches_a_drawn_blob(tmp_path: Path) -> None:
    # Draw a 3x3 blob centred on numpy pixel (col 20, row 7); a MATLAB box exactly around it
    # has 1-based top-left (20 - 1.5 + 1, 7 - 1.5 + 1) = (19.5, 6.5) and size 3x3.
    img = np.zeros((16, 32))
    img[6:9, 19:22] = 1.0
    rows, cols = np.nonzero(img)
    p = _write(tmp_path / "a.csv", HEADER + "0,DRONE,19.5,6.5,3,3\n")
    t = read_labels(p)
    assert t.x[0] == pytest.approx(cols.mean()) and t.y[0] == pytest.approx(rows.mean())


def test_rows_sorted_by_frame(tmp_path: Path) -> None:
    p = _write(tmp_path / "a.csv", HEADER + "2,DRONE,1,1,2,2\n0,DRONE,1,1,2,2\n2,BIRD,5,5,2,2\n")
    t = read_labels(p)
    np.testing.assert_array_equal(t.frame, [0, 2, 2])
    np.testing.assert_array_equal(t.target_id, [0, 0, 1])


@pytest.mark.parametrize("body, words", [
    ("0,DRONE,1,1,2\n", "expected 6 fields"),
    ("0,UFO,1,1,2,2\n", "unknown class"),
    ("0,DRONE,a,1,2,2\n", "not a number"),
    ("-1,DRONE,1,1,2,2\n", "non-negative integer"),
    ("0,DRONE,1,1,0,2\n", "positive width"),
])
def test_bad_rows_raise(tmp_path: Path, body: str, words: str) -> None:
    p = _write(tmp_path / "a.csv", HEADER + body)
    with pytest.raises(InputError, match=words):
        read_labels(p)


def test_bad_header_and_missing_file(tmp_path: Path) -> None:
    p = _write(tmp_path / "a.csv", "frame,time_s,x,y\n")
    assert not is_label_csv(p)
    with pytest.raises(InputError, match="not a Halmstad label CSV"):
        read_labels(p)
    with pytest.raises(InputError, match="no such label file"):
        read_labels(tmp_path / "missing.csv")


def test_empty_labels(tmp_path: Path) -> None:
    t = read_labels(_write(tmp_path / "a.csv", HEADER))
    assert len(t) == 0 and t.extra["box_w"].shape == (0,)


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> None:
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h), True)
    assert vw.isOpened(), "headless OpenCV should write mp4v"
    for f in frames:
        vw.write(f)
    vw.release()


def test_mp4_round_trip_colour_to_grey(tmp_path: Path) -> None:
    # Colour frames with a bright square moving right: read back grey, same count and size,
    # the square where it was written (lossy codec: tolerance on intensity, not on position).
    frames = []
    for k in range(12):
        f = np.full((64, 80, 3), (40, 90, 160), np.uint8)
        f[20:36, 10 + 4 * k:26 + 4 * k] = 250
        frames.append(f)
    path = tmp_path / "clip.mp4"
    _write_video(path, frames)
    src = open_source(path)
    got = list(src)
    assert len(got) == 12 and src.fps == pytest.approx(30.0)
    assert src.frame_size() == (80, 64)
    expect_bg = cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY)[0, 0]
    for k, fr in enumerate(got):
        assert fr.image.dtype == np.uint8 and fr.image.shape == (64, 80)
        assert fr.index == k and fr.time_s == pytest.approx(k / 30.0)
        col = np.argmax(fr.image[28].astype(int) > 200)
        assert abs(col - (10 + 4 * k)) <= 2
        assert abs(int(np.median(fr.image)) - int(expect_bg)) <= 6


def test_read_sequences_and_labels_for_video(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    (d / "Video_V").mkdir(parents=True)
    (d / "labels_csv" / "V").mkdir(parents=True)
    _write_video(d / "Video_V" / "V_DRONE_001.mp4", [np.zeros((32, 32, 3), np.uint8)] * 3)
    _write(d / "labels_csv" / "V" / "V_DRONE_001_LABELS.csv", HEADER + "0,DRONE,1,1,2,2\n")
    _write(d / "sequences.csv",
           "sequence,sensor,cls,distance_bin,width,height,fps,n_frames,n_labelled_frames\n"
           "V_DRONE_001,V,DRONE,MEDIUM,32,32,30.0,3,1\n"
           "V_DRONE_002,V,DRONE,DISTANT,32,32,30.0,3,1\n")  # held out: no files
    clips = read_sequences(d)
    assert [c.sequence for c in clips] == ["V_DRONE_001"]
    assert clips[0].n_frames == 3 and clips[0].cls == "DRONE"
    assert labels_for_video(clips[0].video) == clips[0].labels
    with pytest.raises(InputError, match="sequences.csv"):
        read_sequences(tmp_path)
