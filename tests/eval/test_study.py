"""The study: grid bookkeeping, one tiny real flight, the claim statistics on built cells."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saa.cli import main
from saa.eval.curves import thresholds_from_scores
from saa.eval.evaluate import EvalConfig, evaluate
from saa.eval.results import FlightTruth, Table
from saa.eval.study import (
    CellResult, FlightJob, StudyConfig, cell_row, drop_difference, jobs, paired_pd_difference, run_flight,
)
from saa.eval.studyreport import claims, claims_markdown, markdown_table
from saa.io.flight import Truth

from _eval_helpers import straight_truth

FPS = 10.0


def test_jobs_cover_the_grid_with_distinct_seeds():
    cfg = StudyConfig(snr=(4.0, 2.0), clouds=(0.0, 0.3), jitter_px=(0.0, 1.0, 2.0), flights=3)
    js = jobs(cfg)
    assert len(js) == 2 * 3 * (3 + 2 * 3)
    assert len({j.seed for j in js}) == len(js)
    assert sum(j.kind == "free" for j in js) == 2 * 3 * 3
    assert jobs(cfg) == js  # deterministic


def test_bad_config_is_rejected():
    with pytest.raises(Exception, match="filters"):
        StudyConfig(filters=("kalman",))
    with pytest.raises(Exception, match="flights"):
        StudyConfig(flights=0)


def test_tiny_real_flight_runs_every_filter():
    cfg = StudyConfig(filters=("hmm", "bank"), snr=(4.0,), clouds=(0.0,), jitter_px=(0.0,), flights=1,
                      width=64, height=48, duration_s=0.8, fps=10.0)
    r = run_flight(cfg, FlightJob("present", 4.0, 0.0, 0.0, 0, 7))
    assert r.flight.n_frames == 8 and len(r.flight.truth) == 8
    assert set(r.outputs) == {"hmm", "bank"}
    c = r.outputs["bank"]["candidates"]
    assert {"frame", "rank", "x", "y", "score", "statistic"} <= set(c.num)
    assert len(c) > 0 and c.frame.max() == 7
    free = run_flight(cfg, FlightJob("free", math.nan, 0.0, 0.0, 0, 8))
    assert len(free.flight.truth) == 0 and free.flight.n_frames == 8


def _cell(filt, t, flights, strength, rng, *, snr=4.0, jitter=0.0, free=False):
    """Synthetic flights: per frame a target candidate (evidence ``strength`` + noise, peak
    score 1) and a clutter candidate (evidence noise, peak score 0.4); the frame statistic is
    the larger evidence and the rank follows it (the detector drops the clutter peak when
    the target ranks first, 0.4 < 0.5 x 1)."""
    evs = []
    for k in range(flights):
        n = int(t.frame.max()) + 1
        f = np.concatenate([np.arange(n), np.arange(n)])
        on = rng.normal(strength, 1.0, n) if not free else rng.normal(0, 1, n)
        off = rng.normal(0.0, 1.0, n)
        stat = np.maximum(on, off)  # the frame statistic; rank 0 is whichever is larger
        rank = np.concatenate([(on < off).astype(float), (on >= off).astype(float)])
        xy = np.vstack([np.column_stack([t.x, t.y]) if not free else np.full((n, 2), 300.0), np.full((n, 2), 200.0)])
        cand = Table.from_columns(frame=f, rank=rank, x=xy[:, 0], y=xy[:, 1], score=np.r_[np.ones(n), np.full(n, 0.4)],
                                  statistic=np.concatenate([stat, stat]))
        truth = Truth.empty() if free else t
        ft = FlightTruth(truth, n, FPS, f"{filt}-{k}")
        det = Table.from_columns(frame=[], x=[], y=[], score=[], time_s=[])
        evs.append(evaluate(ft, det, candidates=cand, cfg=EvalConfig(), filter_name=filt,
                            thresholds=np.linspace(-4, 8, 121)))
    return evs


def test_paired_difference_and_claims_on_built_cells(rng, tmp_path):
    t = straight_truth(60)
    cfg = StudyConfig(filters=("hmm", "bank"), snr=(4.0,), clouds=(0.0,), jitter_px=(0.0, 1.0), flights=5,
                      fa_per_frame=0.05)
    cells = []
    for f, s0, s1 in (("bank", 3.0, 1.0), ("hmm", 1.5, 1.2)):  # bank better, but loses more to jitter
        for j, s in ((0.0, s0), (1.0, s1)):
            cells.append(CellResult(f, 4.0, 0.0, j, _cell(f, t, 5, s, rng, jitter=j),
                                    _cell(f, t, 5, 0.0, rng, jitter=j, free=True)))
    bank0 = [c for c in cells if c.filter == "bank" and c.jitter_px == 0.0]
    hmm0 = [c for c in cells if c.filter == "hmm" and c.jitter_px == 0.0]
    d = paired_pd_difference(bank0, hmm0, fa_per_frame=0.05)
    assert d[1] > 0 and d[1] <= d[0] <= d[2]
    dd = drop_difference(bank0, [c for c in cells if c.filter == "bank" and c.jitter_px == 1.0],
                         hmm0, [c for c in cells if c.filter == "hmm" and c.jitter_px == 1.0], fa_per_frame=0.05)
    assert dd[2] < 0  # the bank loses more
    c = claims(cfg, cells)
    assert c["bank_vs_hmm_pd"]["all matched"]["verdict"] == "holds"
    assert c["jitter"]["bank_minus"]["all vs hmm"]["verdict"].endswith("(claim holds)")
    text = claims_markdown(c)
    assert "Claim 1" in text and "Claim 3" in text
    from saa.eval.studyreport import plots

    for c_ in cells:  # the plots need both jitter levels of every filter: present above
        c_.clouds = 0.0
    files = plots(cfg, cells, tmp_path / "img")
    assert len(files) == 5 and all(p.stat().st_size > 1000 for p in files)
    row = cell_row(cfg, cells[0])
    assert 0 <= row["pd_matched_fa"] <= 1 and row["fa_pf_matched"] <= 0.05
    assert "| bank |" in markdown_table([row], cfg)


@pytest.mark.parametrize("argv", [["--snr", "abc"], ["--filters", "kalman"], ["--size", "big"], ["--flights", "0"]])
def test_study_cli_bad_input(tmp_path, capsys, argv):
    try:
        rc = main(["study", *argv, "--out", str(tmp_path / "o")])
    except SystemExit as exc:  # argparse's own usage errors exit 2 as well
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("saa study: ") and "Traceback" not in err[0]
    assert not (tmp_path / "o").exists()
