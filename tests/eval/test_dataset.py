"""Dataset metrics on tiny hand-made cases (box match, Pd, false alarms, events, delay)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from saa.eval.dataset import (BoxMatchConfig, ClipScore, false_alarm_events, load_truth, markdown_table,
                              match_boxes, score_clip, summarise, write_docs_section)
from saa.io.flight import Truth


def _truth(frames, xs, ys, w=10.0, h=6.0) -> Truth:
    n = len(frames)
    f = np.asarray(frames, np.int64)
    return Truth(f, f / 10.0, np.zeros(n, np.int64), np.asarray(xs, float), np.asarray(ys, float),
                 np.full(n, np.nan), {"box_w": np.full(n, w), "box_h": np.full(n, h)})


def test_match_boxes_against_loop() -> None:
    rng = np.random.default_rng(3)
    det = rng.uniform(0, 60, (40, 2))
    boxes = np.column_stack([rng.uniform(0, 60, (5, 2)), rng.uniform(1, 20, (5, 2))])
    boxes[2, 2:] = np.nan  # centre-only object
    got = match_boxes(det, boxes, margin_px=2.0, gate_px=6.0)
    for m, (cx, cy, w, h) in enumerate(boxes):
        for n, (u, v) in enumerate(det):
            inside = (not math.isnan(w)) and abs(u - cx) <= w / 2 + 2 and abs(v - cy) <= h / 2 + 2
            assert got[m, n] == (inside or math.hypot(u - cx, v - cy) <= 6.0)
    assert match_boxes(np.zeros((0, 2)), boxes).shape == (5, 0)


def test_score_clip_hand_worked() -> None:
    # 20 frames at 10 fps, warm-up 1 s = frames 0..9 ignored. Target labelled on frames 0..19
    # at (50, 50), box 10x6, margin 2 -> |dx| <= 7, |dy| <= 5; gate 3.
    fps, n = 10.0, 20
    truth = _truth(range(20), [50] * 20, [50] * 20)
    det_f, det_xy = [], []
    for k in range(20):
        if k >= 3 and k % 2 == 1:          # hits on odd frames from 3: 3,5,...,19
            det_f.append(k); det_xy.append((56.5, 54.0))   # inside enlarged box, outside gate
    for k in (12, 13, 14):                  # one false alarm event of 3 frames at (5, 5)
        det_f.append(k); det_xy.append((5.0 + 0.5 * (k - 12), 5.0))
    det_f.append(18); det_xy.append((58.0, 50.0))          # 8 px right: outside box+margin -> false
    cfg = BoxMatchConfig(margin_px=2.0, gate_px=3.0, warmup_s=1.0, event_gap_frames=1, sustained_s=0.3)
    s = score_clip(det_f, det_xy, truth, n_frames=n, fps=fps, cfg=cfg, name="c", sensor="V", cls="DRONE")
    assert s.truth_pairs == 10                    # frames 10..19
    assert s.detected_pairs == 5                  # 11,13,15,17,19
    assert s.pd == pytest.approx(0.5)
    assert s.false_detections == 4                # 12,13,14 and the 8-px-off one
    assert s.fa_events == 2
    assert s.sustained_events == 1                # the 3-frame event lasts 0.3 s
    assert s.declaration_delay_s == pytest.approx(0.3)   # first hit on frame 3, first label frame 0
    assert s.eval_s == pytest.approx(1.0)


def test_score_clip_nothing() -> None:
    s = score_clip([], np.zeros((0, 2)), _truth([5], [1], [1]), n_frames=10, fps=1.0)
    assert s.detected_pairs == 0 and s.truth_pairs == 1 and s.eval_frames == 9 and math.isnan(s.declaration_delay_s)
    s = score_clip([4], [[0, 0]], Truth.empty(), n_frames=10, fps=1.0)
    assert s.false_detections == 1 and math.isnan(s.pd)


def test_detections_past_the_end_are_ignored() -> None:
    s = score_clip([30], [[0, 0]], Truth.empty(), n_frames=10, fps=1.0)
    assert s.false_detections == 0


def test_false_alarm_events_gap_and_gate() -> None:
    ev = false_alarm_events([0, 1, 4, 5, 5], [[0, 0], [1, 1], [2, 2], [2, 3], [40, 0]], gate_px=3, gap_frames=1)
    # frame 4 is 3 frames after frame 1 (> gap 1 + 1): a new event
    assert ev == [(0, 1, 1.0, 1.0), (4, 5, 2.0, 3.0), (5, 5, 40.0, 0.0)]
    assert false_alarm_events([], np.zeros((0, 2)), gate_px=1, gap_frames=0) == []


def test_scene_events_join_a_static_object_swept_by_a_pan() -> None:
    """A static object seen on frames 10..19 while the camera pans 30 px per frame: ten
    image events (each step beyond the 15 px gate), one scene event; a second object that
    really moves by 30 px per frame is split in both."""
    f = list(range(10, 20)) * 2
    raw = [(30.0 * k, 40.0) for k in range(10, 20)] + [(30.0 * k, 90.0) for k in range(10, 20)]
    scene = [(300.0, 40.0)] * 10 + [(30.0 * k, 90.0) for k in range(10, 20)]
    cfg = BoxMatchConfig(gate_px=15.0, warmup_s=0.0, event_gap_frames=5)
    s = score_clip(f, raw, Truth.empty(), n_frames=30, fps=30.0, cfg=cfg, det_scene=scene)
    assert s.fa_events == 20 and s.fa_events_scene == 11
    assert score_clip(f, raw, Truth.empty(), n_frames=30, fps=30.0, cfg=cfg).fa_events_scene is None
    with pytest.raises(ValueError, match="det_scene"):
        score_clip(f, raw, Truth.empty(), n_frames=30, fps=30.0, det_scene=scene[:3])


def test_summarise_pools_counts() -> None:
    a = ClipScore("a", "V", "DRONE", 100, 90, 60.0, 90, 90, 3, 1, 0, 0.5)
    b = ClipScore("b", "V", "DRONE", 100, 90, 60.0, 10, 0, 0, 0, 0, math.nan)
    c = ClipScore("c", "IR", "BIRD", 100, 90, 120.0, 50, 25, 0, 4, 2, 1.0)
    rows = summarise([a, b, c])
    by = {(r["sensor"], r["cls"]): r for r in rows}
    assert math.isnan(by[("V", "ALL")]["fa_per_min_scene"])     # not measured on these clips
    scened = summarise([ClipScore("d", "V", "DRONE", 100, 90, 60.0, 90, 90, 3, 4, 0, 0.5, 1)])
    assert scened[0]["fa_per_min_scene"] == pytest.approx(1.0) and scened[0]["fa_per_min"] == pytest.approx(4.0)
    assert by[("V", "DRONE")]["pd"] == pytest.approx(0.9)        # 90 / 100, not mean(1, 0)
    assert by[("V", "DRONE")]["fa_per_min"] == pytest.approx(0.5)
    assert by[("V", "DRONE")]["fd_per_min"] == pytest.approx(1.5)
    assert by[("V", "DRONE")]["never_declared"] == 1
    assert by[("V", "DRONE")]["clips_pd_ge_goal"] == 1
    assert by[("IR", "ALL")]["sustained"] == 2
    assert by[("V", "ALL")]["clips"] == 2
    md = markdown_table(rows, ["sensor", "cls", "pd"])
    assert "| V | DRONE | 90.0% |" in md


def test_load_truth_recognises_formats(tmp_path: Path) -> None:
    p = tmp_path / "x_LABELS.csv"
    p.write_text("frame,label,x,y,width,height\n2,DRONE,11,21,4,6\n")
    t = load_truth(p)
    assert (t.x[0], t.y[0], t.extra["box_w"][0]) == (12.0, 23.0, 4.0)
    q = tmp_path / "truth.csv"
    q.write_text("frame,time_s,target_id,x,y,range_m\n0,0.0,1,3.5,4.5,100\n")
    assert load_truth(tmp_path).x[0] == 3.5


def test_docs_section_replaced_not_duplicated(tmp_path: Path) -> None:
    p = tmp_path / "evaluation.md"
    p.write_text("# Evaluation\n\n## Theirs\n\ntext\n")
    write_docs_section(p, "first")
    write_docs_section(p, "second")
    text = p.read_text()
    assert text.count("## Real footage (Halmstad)") == 1 and "second" in text and "first" not in text
    assert text.startswith("# Evaluation\n\n## Theirs\n\ntext\n")


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="margin_px"):
        BoxMatchConfig(margin_px=-1)


def _tiny_dataset(root: Path, size: int = 1) -> Path:
    """A one-clip dataset in the Halmstad layout: a dark 3x3 target drifting right
    (``size`` times every length: frame, target, box, ground)."""
    import cv2

    d = root / "ds"
    (d / "Video_V").mkdir(parents=True)
    (d / "labels_csv" / "V").mkdir(parents=True)
    W, H, t = 96 * size, 64 * size, 3 * size
    vw = cv2.VideoWriter(str(d / "Video_V" / "V_DRONE_001.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
    rng = np.random.default_rng(0)
    lines = ["frame,label,x,y,width,height"]
    for k in range(45):
        img = np.clip(rng.normal(170, 2, (H, W)), 0, 255)
        img[50 * size:] = rng.uniform(40, 120, (H - 50 * size, W))       # textured ground
        x, y = size * (20 + 0.5 * k), 20 * size
        img[y:y + t, int(x):int(x) + t] = 90
        vw.write(cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR))
        lines.append(f"{k},DRONE,{int(x) - 2 * size + 1},{y - 2 * size + 1},{7 * size},{7 * size}")   # 1-based
    vw.release()
    (d / "labels_csv" / "V" / "V_DRONE_001_LABELS.csv").write_text("\n".join(lines) + "\n")
    (d / "sequences.csv").write_text(
        "sequence,sensor,cls,distance_bin,width,height,fps,n_frames,n_labelled_frames\n"
        f"V_DRONE_001,V,DRONE,MEDIUM,{W},{H},30.0,45,45\n")
    return d


def test_dataset_command_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from saa.cli import main

    d = _tiny_dataset(tmp_path)
    out = tmp_path / "runs" / "r1"
    docs = tmp_path / "evaluation.md"
    docs.write_text("# Evaluation\n\n## Someone else's section\n\nkeep me\n")
    rc = main(["dataset", str(d), "--out", str(out), "--quiet", "--docs", str(docs),
               "--set", "detect.max_targets=1", "--condition", "both", "--examples", "1"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    row = next(r for r in summary["rows"] if r["cls"] == "DRONE")
    assert row["clips"] == 1 and summary["frame_count_mismatches"] == []
    assert row["pd"] > 0.8                      # the drifting dark target is found
    assert row["terrain_sustained"] == 0
    assert (out / "clips.csv").is_file() and (out / "detections.csv").is_file()
    assert (out / "detections.csv").read_text().splitlines()[0].endswith(",scene_x,scene_y")
    assert math.isfinite(row["fa_per_min_scene"]) and row["fa_per_min_scene"] <= row["fa_per_min"] + 1e-9
    text = docs.read_text()
    assert "keep me" in text and "| r1 | V | 1 |" in text
    assert "--condition both" in text
    # running again replaces the table, does not duplicate it
    main(["dataset", str(d), "--out", str(out), "--quiet", "--docs", str(docs)])
    assert docs.read_text().count("halmstad-table:start") == 1


def test_dataset_command_at_half_scale(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--scale 0.5: frames and boxes resized alike, so the target is still matched; the
    detections are in the resized frame's pixels."""
    import csv
    import json

    from saa.cli import main

    d = _tiny_dataset(tmp_path, size=2)
    out = tmp_path / "runs" / "half"
    assert main(["dataset", str(d), "--out", str(out), "--quiet", "--scale", "0.5", "--examples", "1",
                 "--set", "detect.max_targets=1", "--condition", "both"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    row = next(r for r in summary["rows"] if r["cls"] == "DRONE")
    assert summary["scale"] == 0.5 and "--scale 0.5" in summary["command"]
    assert row["pd"] > 0.8                      # the clip of the test above, made at twice the size
    rows = list(csv.DictReader((out / "detections.csv").open()))
    assert rows and all(0 <= float(r["x"]) < 48 and 0 <= float(r["y"]) < 32 for r in rows)
    assert main(["dataset", str(d), "--out", str(tmp_path / "x"), "--quiet", "--scale", "1.5"]) == 2
    assert "--scale: must be in (0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, words", [
    (["--classes", "UFO"], "unknown class"),
    (["--limit", "0"], "--limit"),
    (["--clips", "V_DRONE_001,V_BIRD_999"], "V_BIRD_999"),
    (["--clips", "V_DRONE_001", "--classes", "BIRD"], "--clips"),
    (["--set", "nodot=1"], "STAGE.KEY=VALUE"),
    (["--set", "tbd.beta=2.0"], "beta"),
])
def test_dataset_command_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                                   words: str) -> None:
    from saa.cli import main

    d = _tiny_dataset(tmp_path)
    rc = main(["dataset", str(d), "--out", str(tmp_path / "o"), "--quiet"] + argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "summary.json").exists()


def test_dataset_select_clips_by_name() -> None:
    import argparse

    from saa.cli.dataset import _select
    from saa.io.halmstad import Clip

    clips = [Clip(sequence=f"V_{k}_{i:03d}", sensor="V", cls=k, distance_bin="MEDIUM", width=640, height=512, fps=30.0,
                  n_frames=300, n_labelled_frames=300, video=Path("x.mp4"), labels=Path("x.csv"))
             for k in ("DRONE", "BIRD") for i in range(1, 4)]
    ns = argparse.Namespace(sensor=None, classes=None, bins=None, limit=None, clips="V_BIRD_002, V_DRONE_003")
    assert [c.sequence for c in _select(clips, ns)] == ["V_DRONE_003", "V_BIRD_002"]   # dataset order
    ns.limit, ns.classes = 1, "DRONE"                                                     # other filters still apply
    assert [c.sequence for c in _select(clips, ns)] == ["V_DRONE_003"]


def test_dataset_command_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from saa.cli import main

    assert main(["dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "sequences.csv" in capsys.readouterr().err


def test_dataset_config_profile_and_set_overrides() -> None:
    import argparse

    from saa.cli.dataset import build_config

    def ns(**kw: object) -> argparse.Namespace:
        base = dict(set=[], config=None, filter=None, condition="none")
        base.update(kw)
        return argparse.Namespace(**base)

    cfg = build_config(ns())
    assert cfg.tbd.filter == "bank" and cfg.video_conditioning and cfg.declare.enabled
    off = build_config(ns(set=["declare.enabled=false", "declare.min_snr=3.0"]))
    assert not off.declare.enabled and off.declare.min_snr == 3.0 and off.video_conditioning
    chapter = build_config(ns(filter="hmm"))
    assert chapter.tbd.filter == "hmm" and not chapter.declare.enabled
