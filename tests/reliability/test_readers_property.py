"""Every reader, on generated input: valid values or the project's InputError, nothing else.

Readers: frames (image files of a folder), meta.json, state.csv, truth.csv, the results
CSVs, TOML configs. Inputs are mixtures of well-formed and broken pieces (numbers, NaN,
inf, empty fields, text, wrong field counts, missing columns, bytes that are not UTF-8).
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from saa.core.camera import Camera
from saa.core.errors import InputError
from saa.eval.results import CANDIDATE_COLUMNS, DETECTION_COLUMNS, TRACK_COLUMNS, read_table
from saa.io.flight import TRUTH_REQUIRED, Truth
from saa.io.meta import camera_from_meta, check_meta, read_meta
from saa.io.source import MIN_FRAME_PX, STATE_REQUIRED, ImageFolderSource, StateLog
from saa.pipeline.config import PipelineConfig, load_config

SETTINGS = settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------------------- pieces
NUMBER_TEXT = st.one_of(
    st.integers(-5, 200).map(str),
    st.floats(allow_nan=False, allow_infinity=False, width=32).map(repr),
    st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e309", "abc", " 3 ", "0x10", "1,5", "--1", "1e-400", "true"]),
)


def _csv(header: list[str], rows: list[list[str]]) -> str:
    return "\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n"


@st.composite
def csv_text(draw: st.DrawFn, required: tuple[str, ...]) -> bytes:
    """A CSV close to a valid one of ``required`` columns, often broken somewhere."""
    header = list(required)
    if draw(st.booleans()):
        header.remove(draw(st.sampled_from(header)))       # a missing column
    if draw(st.booleans()):
        header.append(draw(st.sampled_from(["extra", "snr", "status", "visible"])))
    n = draw(st.integers(0, 8))
    monotone = draw(st.booleans())
    rows = []
    for i in range(n):
        row = []
        for h in header:
            if monotone and h in ("frame", "time_s") and draw(st.integers(0, 4)) > 0:
                row.append(str(i) if h == "frame" else f"{i / 15:.6f}")
            else:
                row.append(draw(NUMBER_TEXT))
        if draw(st.integers(0, 9)) == 0:
            row = row[:-1]                                   # a short row
        rows.append(row)
    text = _csv(header, rows).encode()
    if draw(st.integers(0, 9)) == 0:
        text += b"\xff\xfe broken"                        # not UTF-8
    return text


_TMP = Path(tempfile.mkdtemp(prefix="saa-prop-"))


def _file(name: str, data: bytes) -> Path:
    d = Path(tempfile.mkdtemp(dir=_TMP))
    p = d / name
    p.write_bytes(data)
    return p


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    shutil.rmtree(_TMP, ignore_errors=True)


# ---------------------------------------------------------------------------- state.csv
@SETTINGS
@given(csv_text(STATE_REQUIRED))
def test_state_log(data: bytes) -> None:
    try:
        s = StateLog.read(_file("state.csv", data))
    except InputError:
        return
    assert len(s.frame) > 0 and s.frame.dtype == np.int64
    assert np.all(np.diff(s.frame) > 0) and np.all(np.diff(s.time_s) > 0)
    for a in (s.time_s, s.roll, s.pitch, s.yaw):
        assert np.all(np.isfinite(a))
    att = s.at_time(float(s.time_s[0]))
    assert att is not None and math.isfinite(att.roll)


# ---------------------------------------------------------------------------- truth.csv
@SETTINGS
@given(csv_text(TRUTH_REQUIRED))
def test_truth(data: bytes) -> None:
    try:
        t = Truth.read(_file("truth.csv", data))
    except InputError:
        return
    assert np.all(t.frame >= 0) and np.all(t.target_id >= 0)
    assert np.all(np.isfinite(t.time_s)) and np.all(np.isfinite(t.range_m))
    assert np.array_equal(np.isnan(t.x), np.isnan(t.y))
    assert not np.isinf(t.x).any() and not np.isinf(t.y).any()


# ---------------------------------------------------------------------------- results CSVs
@SETTINGS
@given(st.sampled_from([DETECTION_COLUMNS, CANDIDATE_COLUMNS, TRACK_COLUMNS]).flatmap(
    lambda cols: st.tuples(st.just(cols), csv_text(cols))))
def test_results_tables(case: tuple[tuple[str, ...], bytes]) -> None:
    cols, data = case
    try:
        t = read_table(_file("detections.csv", data), cols)
    except InputError:
        return
    for c in cols:
        assert c in t.num
    for c in ("frame", "x", "y", "time_s"):
        if c in cols:
            assert np.all(np.isfinite(t.num[c]))
    assert np.all(t.num["frame"] >= 0) and np.all(t.num["frame"] == np.round(t.num["frame"]))


# ---------------------------------------------------------------------------- meta.json
JSON_NUMBERISH = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 5000),
                           st.none(), st.booleans(), st.text(max_size=4), st.lists(st.integers(), max_size=2))


@st.composite
def meta_json(draw: st.DrawFn) -> bytes:
    meta: dict[str, object] = {}
    for k in ("fps", "hfov_deg", "n_frames"):
        if draw(st.booleans()):
            meta[k] = draw(st.one_of(JSON_NUMBERISH, st.floats(1, 60)))
    if draw(st.booleans()):
        cam: dict[str, object] = {}
        for k in ("fx", "fy", "cx", "cy", "width", "height", "hfov_deg"):
            if draw(st.integers(0, 3)) > 0:
                cam[k] = draw(st.one_of(JSON_NUMBERISH, st.floats(1, 400), st.sampled_from([64, 48, 320, 240])))
        if draw(st.booleans()):
            cam["dist"] = draw(st.one_of(st.lists(st.floats(-1, 1), max_size=6),
                                         st.lists(JSON_NUMBERISH, max_size=5), JSON_NUMBERISH))
        meta["camera"] = draw(st.one_of(st.just(cam), JSON_NUMBERISH)) if draw(st.integers(0, 5)) == 0 else cam
    text = json.dumps(meta, allow_nan=True)
    choice = draw(st.integers(0, 12))
    if choice == 0:
        text = text[: len(text) // 2]
    elif choice == 1:
        text = json.dumps([meta])
    elif choice == 2:
        return text.encode() + b"\xff"
    return text.encode()


@settings(max_examples=30, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(meta_json(), st.sampled_from([(64, 48), (320, 240)]))
def test_meta_json(data: bytes, size: tuple[int, int]) -> None:
    p = _file("meta.json", data)
    try:
        meta = read_meta(p)
        cam = camera_from_meta(meta, size[0], size[1], None, str(p))
    except InputError as exc:
        assert "meta.json" in str(exc)
        return
    assert isinstance(cam, Camera)
    assert (cam.width, cam.height) == size
    vals = [cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist]
    assert all(math.isfinite(v) for v in vals) and cam.fx > 0 and cam.fy > 0
    assert 0 < cam.hfov_deg < 180
    lam, dl = cam.pixel_to_los([0.0, size[0] - 1.0], [0.0, size[1] - 1.0])
    assert np.all(np.isfinite(lam)) and np.all(np.isfinite(dl))
    if "fps" in meta:
        assert 0.1 <= meta["fps"] <= 1000


def test_meta_json_named_in_errors(tmp_path: Path) -> None:
    for bad in ({"fps": "15"}, {"fps": None}, {"camera": {"fx": 100.0}}, {"hfov_deg": 0},
                {"camera": {"fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0, "dist": [float("nan"), 0, 0, 0]}}):
        p = tmp_path / "meta.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(InputError, match="meta.json"):
            check_meta(json.loads(p.read_text()), str(p))


# ---------------------------------------------------------------------------- frames
@st.composite
def image_bytes(draw: st.DrawFn) -> bytes:
    w = draw(st.integers(1, 24))
    h = draw(st.integers(1, 24))
    ch = draw(st.sampled_from([1, 3, 4]))
    depth = draw(st.sampled_from([np.uint8, np.uint16]))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 16)))
    img = rng.integers(0, np.iinfo(depth).max, size=(h, w) if ch == 1 else (h, w, ch)).astype(depth)
    ext = draw(st.sampled_from([".png", ".tif", ".bmp"] if depth == np.uint8 else [".png", ".tif"]))
    ok, buf = cv2.imencode(ext, img)
    assert ok
    data = buf.tobytes()
    cut = draw(st.integers(0, 4))
    if cut == 0:
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif cut == 1:
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
    return ext.encode() + b"|" + data


@SETTINGS
@given(st.lists(image_bytes(), min_size=1, max_size=3), st.booleans())
def test_frames(images: list[bytes], skip: bool) -> None:
    d = Path(tempfile.mkdtemp(dir=_TMP))
    for i, blob in enumerate(images):
        ext, data = blob.split(b"|", 1)
        (d / f"{i:03d}{ext.decode()}").write_bytes(data)
    try:
        src = ImageFolderSource(d, skip_bad_frames=skip)
        w, h = src.frame_size()
        frames = list(src)
    except InputError:
        return
    assert w >= MIN_FRAME_PX and h >= MIN_FRAME_PX
    assert len(frames) + len(src.skipped) == len(images)
    for f in frames:
        assert f.image.dtype == np.uint8 and f.image.shape == (h, w)


# ---------------------------------------------------------------------------- TOML configs
TOML_VALUE = st.one_of(st.integers(-3, 10 ** 6).map(str), st.floats(allow_nan=True, allow_infinity=True).map(
    lambda v: "nan" if v != v else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))),
    st.sampled_from(['"auto"', '"prc"', '"local"', '"x"', "true", "false", "[1, 2]", "[]", '"1.5"', "{}"]))
SECTIONS = {"detect": ["threshold", "confirm_frames", "confirm_window_frames", "nope"],
            "stabilise": ["method", "imu_offset_s"], "hmm": ["beta", "n_iter"], "camera": ["hfov_deg", "lens"],
            "track": ["gate_px"], "nosuch": ["x"]}


@st.composite
def toml_text(draw: st.DrawFn) -> bytes:
    lines = []
    for sec in draw(st.lists(st.sampled_from(sorted(SECTIONS)), max_size=3, unique=True)):
        lines.append(f"[{sec}]")
        for key in draw(st.lists(st.sampled_from(SECTIONS[sec]), max_size=3, unique=True)):
            lines.append(f"{key} = {draw(TOML_VALUE)}")
    text = "\n".join(lines).encode()
    k = draw(st.integers(0, 10))
    if k == 0:
        text += b"\n[broken"
    elif k == 1:
        text += b"\n# \xff\xfe"
    return text


@SETTINGS
@given(toml_text())
def test_toml_config(data: bytes) -> None:
    try:
        cfg = load_config(_file("c.toml", data))
    except InputError:
        return
    assert isinstance(cfg, PipelineConfig)
