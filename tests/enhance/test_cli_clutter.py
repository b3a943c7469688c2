"""``saa clutter-study``: the persistence rule replayed on the recorded declarations, and a tiny run."""

from __future__ import annotations

import json

import numpy as np

from saa.cli import main
from saa.cli.clutter import declared, score_flight
from saa.detect.persistence import Persistence


def _rec(xy, score, ref=None, rebase=None, stat=9.0):
    return {"stat": stat, "xy": xy, "score": score, "ref": xy if ref is None else ref, "rebase": rebase}


def test_declared_replays_the_rule_on_reference_positions_with_rebasings() -> None:
    """A point steady in the raw frame, a re-base that moves the reference by +20 px, and a
    one-frame point: replayed exactly as Persistence sees it in the pipeline."""
    M = [[1.0, 0.0, 20.0], [0.0, 1.0, 0.0]]
    recs = [
        _rec([[50.0, 60.0]], [5.0]),
        _rec([[50.0, 60.0], [200.0, 10.0]], [5.0, 6.0], ref=[[70.0, 60.0], [220.0, 10.0]], rebase=M),
        _rec([[50.0, 60.0], [120.0, 90.0]], [5.0, 3.0], ref=[[70.0, 60.0], [140.0, 90.0]]),
    ]
    got = declared(recs, True, 4.0, (2, 3))
    assert got == [[], [[50.0, 60.0]], [[50.0, 60.0]]]          # (120, 90) is below the threshold
    assert declared(recs, True, 4.0, (1, 1)) == [[[50.0, 60.0]], [[50.0, 60.0], [200.0, 10.0]], [[50.0, 60.0]]]
    # the same sequence through Persistence directly, in reference px
    p = Persistence(2, 3, 12.0, 15)
    flags = [p.step([[50, 60]]).tolist()]
    p.shift(np.array(M))
    flags += [p.step([[220, 10], [70, 60]]).tolist()]             # best first: the score-6 point
    assert flags == [[False], [False, True]]
    # the chapter chain: the frame statistic decides, every recorded point is a candidate
    assert declared([_rec([[5.0, 5.0]], [0.0], stat=3.0)], False, 4.0) == [[]]
    assert declared([_rec([[5.0, 5.0]], [0.0], stat=5.0)], False, 4.0) == [[[5.0, 5.0]]]


def test_score_flight_counts_the_false_declarations_the_rule_leaves() -> None:
    truth = [{"vis": [(50.0, 60.0)], "near": [False]} for _ in range(3)]
    recs = [_rec([[50.0, 60.0], [100.0, 60.0]], [5.0, 5.0]) if k == 1 else _rec([[50.0, 60.0]], [5.0])
            for k in range(3)]
    fl = {"truth": truth, "rec": {"after": recs}, "fps": 15.0}
    off = score_flight(fl, "after", 4.0, 0, (1, 1))
    on = score_flight(fl, "after", 4.0, 0, (2, 3))
    assert (off["tp"], off["fa"]) == (3, 1)
    assert (on["tp"], on["fa"]) == (2, 0)                          # first frame waits; the one-frame point goes


def test_tiny_study_runs_and_records_the_rule(tmp_path) -> None:
    out = tmp_path / "study"
    rc = main(["clutter-study", "--out", str(out), "--covers", "0", "--jitter", "0", "--seeds", "1",
               "--duration", "1", "--free-duration", "1", "--size", "160x120", "--chains", "after"])
    assert rc == 0
    d = json.loads((out / "study.json").read_text())
    assert d["confirm"] == [2, 3]
    assert {"ref", "rebase"} <= set(d["flights"][0]["rec"]["after"][0])
    assert "| target x1 |" in (out / "table.md").read_text()
    assert main(["clutter-study", "--out", str(tmp_path / "bad"), "--confirm", "3", "2"]) == 2
    assert not (tmp_path / "bad").exists()


def test_set_overrides_reach_both_chains_and_a_bad_one_is_one_line(tmp_path, capsys) -> None:
    from saa.cli.clutter import _chains

    chains = _chains(overrides={"tbd": {"beta": 0.97}})
    assert chains["before"].tbd.beta == chains["after"].tbd.beta == 0.97
    assert chains["after"].tbd.filter == "local" and chains["after"].detect.threshold == -1e9
    out = tmp_path / "study"
    assert main(["clutter-study", "--out", str(out), "--covers", "0", "--jitter", "0", "--seeds", "1",
                 "--duration", "1", "--free-duration", "0", "--size", "160x120", "--chains", "after",
                 "--set", "tbd.beta=0.97"]) == 0
    assert json.loads((out / "study.json").read_text())["overrides"] == {"tbd": {"beta": 0.97}}
    capsys.readouterr()
    assert main(["clutter-study", "--out", str(tmp_path / "bad"), "--set", "tbd.beta=2"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "tbd.beta" in err[0] and not (tmp_path / "bad").exists()


def test_rescore_scores_the_records_again_without_rendering(tmp_path, capsys) -> None:
    out = tmp_path / "study"
    assert main(["clutter-study", "--out", str(out), "--covers", "0", "--jitter", "0", "--seeds", "1",
                 "--duration", "2", "--free-duration", "0", "--size", "160x120", "--chains", "after"]) == 0
    table = (out / "table.md").read_text()
    capsys.readouterr()
    assert main(["clutter-study", "--out", str(out), "--rescore", "--thresholds", "4.81", "1e9", "--warmup", "0"]) == 0
    low = capsys.readouterr().out
    assert "| after | 1e+09 |" in low and "| 0.000 |" in low          # nothing passes a huge threshold
    assert (out / "table.md").read_text() == table
    assert main(["clutter-study", "--out", str(tmp_path / "none"), "--rescore"]) == 2
    assert "study.json: no such file" in capsys.readouterr().err
