"""``saa evaluate``: table, metrics.json, plots; bad input is one line and exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from saa.cli import main
from saa.io.atomic import write_csv, write_json
from saa.io.flight import FlightWriter


def _flight(path, n=40, fps=10.0, target=True):
    with FlightWriter(path, meta={"fps": fps}, with_truth=True) as fw:
        for k in range(n):
            fw.add_frame(np.zeros((8, 8), np.uint8))
            if target:
                fw.add_truth([k, k / fps, 1, 10.0 + k, 20.0, 2000.0 - 40 * k])


def _results(path, n=40, fps=10.0, delay=10, filt="hmm", seed=0):
    rng = np.random.default_rng(seed)
    det = [[k, k / fps, 10.0 + k, 20.0, 1.0] for k in range(delay, n)] + [[5, 0.5, 90.0, 90.0, 0.7]]
    write_csv(path / "detections.csv", ["frame", "time_s", "x", "y", "score"], det)
    cand = [[k, k / fps, 0, 10.0 + k, 20.0, 0.9, k / n] for k in range(n)]
    cand += [[k, k / fps, 1, *rng.uniform(50, 100, 2), rng.random() * 0.9, k / n] for k in range(n)]
    write_csv(path / "candidates.csv", ["frame", "time_s", "rank", "x", "y", "score", "statistic"], cand)
    write_csv(path / "tracks.csv", ["frame", "time_s", "track_id", "x", "y", "status"],
              [[k, k / fps, 1, 10.0 + k, 20.0, "confirmed"] for k in range(delay, n)])
    write_json(path / "run.json", {"config": {"tbd": {"filter": filt}}, "n_frames": n, "fps": fps})


def test_evaluate_single_run(tmp_path, capsys):
    _flight(tmp_path / "f")
    (tmp_path / "out").mkdir()
    _results(tmp_path / "out")
    assert main(["evaluate", str(tmp_path / "out"), "--truth", str(tmp_path / "f")]) == 0
    text = capsys.readouterr().out
    assert "Pd" in text and "hmm" in text
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["frame"]["pd"] == pytest.approx(30 / 40)
    assert m["frame"]["n_false_alarms"] == 1
    assert m["frame"]["fa_per_hour"] == pytest.approx(1 / (4.0 / 3600))
    assert m["declarations"][0]["frame"] == 10
    assert m["declarations"][0]["range_m"] == pytest.approx(1600.0)
    assert m["aot"]["n_false_tracks"] == 0
    assert len(m["curve"]["pd"]) == len(m["curve"]["thresholds"])
    assert (tmp_path / "out" / "roc.png").stat().st_size > 1000
    assert (tmp_path / "out" / "declaration.png").is_file()


def test_evaluate_folders_pairs_by_name(tmp_path, capsys):
    for name, filt, d in (("a", "hmm", 5), ("b", "bank", 0), ("c", "bank", 20)):
        _flight(tmp_path / "flights" / name)
        (tmp_path / "runs" / name).mkdir(parents=True)
        _results(tmp_path / "runs" / name, delay=d, filt=filt)
    assert main(["evaluate", str(tmp_path / "runs"), "--truth", str(tmp_path / "flights"), "--gate-px", "3"]) == 0
    out = capsys.readouterr().out
    assert "all bank" in out
    m = json.loads((tmp_path / "runs" / "metrics.json").read_text())
    assert [r["name"] for r in m["runs"]] == ["a", "b", "c"]
    pooled = [r for r in m["summary"] if r["label"] == "all bank"][0]
    assert pooled["pd"] == pytest.approx((40 + 20) / 80)
    assert (tmp_path / "runs" / "b" / "metrics.json").is_file()
    assert m["config"]["gate_px"] == 3.0


@pytest.mark.parametrize("case", ["no_out", "no_truth", "bad_csv", "unpaired"])
def test_bad_input_exits_2(tmp_path, capsys, case):
    _flight(tmp_path / "f")
    (tmp_path / "out").mkdir()
    _results(tmp_path / "out")
    args = ["evaluate", str(tmp_path / "out"), "--truth", str(tmp_path / "f")]
    if case == "no_out":
        args[1] = str(tmp_path / "missing")
    elif case == "no_truth":
        args[3] = str(tmp_path / "nope")
    elif case == "bad_csv":
        (tmp_path / "out" / "detections.csv").write_text("frame,time_s,x,y,score\n1,0.1,abc,2,1\n")
    else:
        (tmp_path / "runs" / "zz").mkdir(parents=True)
        _results(tmp_path / "runs" / "zz")
        args[1] = str(tmp_path / "runs")
        args[3] = str(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("saa evaluate: ")
    if case != "no_out":
        assert not (tmp_path / "out" / "metrics.json").exists() or case == "unpaired"


def test_sweep_inputs_replays_the_detector_rule():
    from saa.eval.evaluate import sweep_inputs
    from saa.eval.results import Table

    c = Table.from_columns(frame=[0, 0, 0, 0, 1, 1], rank=[0, 1, 2, 3, 1, 0], x=[0, 1, 2, 3, 4, 5],
                           y=[0] * 6, score=[1.0, 0.6, 0.4, 0.55, 0.09, 0.2], statistic=[2, 2, 2, 2, 3, 3])
    sel, v = sweep_inputs(c, relative_score=0.5, max_targets=3)
    # frame 0: ranks 0 and 1 (0.6 >= 0.5), rank 2 fails, rank 3 is beyond max_targets;
    # frame 1: rank 0 only (0.09 < 0.5 * 0.2)
    assert sel["x"].tolist() == [0, 1, 5] and v.tolist() == [2, 2, 3]
    sel, v = sweep_inputs(c, "score")
    assert len(sel) == 6 and v.tolist() == c["score"].tolist()


def test_alerts_and_presence_roc(tmp_path):
    """Target visible in frames 0-19 only: the frame-level presence ROC is reported, and an
    alerts file is summarised (first alert, time to CPA there)."""
    from saa.eval.evaluate import evaluate_dir

    with FlightWriter(tmp_path / "f", meta={"fps": 10.0}, with_truth=True, truth_extra=("tcpa_s",)) as fw:
        for k in range(40):
            fw.add_frame(np.zeros((8, 8), np.uint8))
            x = 10.0 + k if k < 20 else ""
            fw.add_truth([k, k / 10, 1, x, 20.0 if k < 20 else "", 1000.0 - 10 * k, 30.0 - k / 10])
    out = tmp_path / "out"
    out.mkdir()
    _results(out, delay=0)
    write_csv(out / "alerts.csv", ["frame", "time_s", "track_id", "level"], [[12, 1.2, 1, "warning"]])
    ev = evaluate_dir(out, tmp_path / "f")
    assert ev.alerts == {"n_alerts": 1, "n_tracks_alerted": 1, "first_alert_frame": 12,
                         "first_alert_time_s": 1.2, "tcpa_at_first_alert_s": pytest.approx(28.8)}
    assert ev.presence is not None
    pd, pfa = np.array(ev.presence["pd"]), np.array(ev.presence["pfa"])
    assert pd[0] == 1.0 and pfa[0] == 1.0 and pd[-1] == 0.0
    assert ev.frame.n_truth == 20
