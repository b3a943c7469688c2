"""Tests of encounter-model closed-loop batches: flight, fitted sensor, metrics, executor, CLI."""

from __future__ import annotations

import csv
import json
import math
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from saa.avoid.avoider import AvoidConfig, Avoider
from saa.cli import main
from saa.core.camera import Camera
from saa.core.errors import InputError
from saa.eval.stats import wilson
from saa.pipeline.array import array_avoid_config
from saa.pipeline.config import PipelineConfig
from saa.sim.closedloop_flight import World, fly
from saa.sim.closedloop_metrics import (
    approach_class,
    breakdown,
    model_summary,
    ratio_interval,
)
from saa.sim.closedloop_model import (
    COLUMNS,
    BatchOptions,
    fly_chunk,
    fly_encounter,
    fly_fast,
    sample,
    straight_open_loop,
)
from saa.sim.closedloop_sets import EncounterSpec
from saa.sim.executor import RowJournal, run_tasks
from saa.sim.sensormodel import FittedPerception, SensorModel, fit_logistic

SM = SensorModel("wide51", a=-8.0 * math.log(800.0), b=8.0, angle_sd_rad=1e-3, latency_s=1.0)


def _opts(**kw):
    kw.setdefault("sensor", {"wide51": SM.to_dict()})
    return BatchOptions(**{"model": "cor", "seed": 3, "fidelity": "fast", "fps": 5.0, **kw})


# --------------------------------------------------------------------------- flight
def test_straight_open_loop_is_the_point_mass_flight():
    o = _opts()
    for i in range(3):
        e = sample(o, i)
        scn = e.scenario()
        spec = EncounterSpec("cor", i, e.seed, scn, e.closing_mps)
        a = straight_open_loop(spec, e)
        b = fly(spec, None, World(scn, [e.trajectory()]))
        assert np.allclose(a.own, b.own, atol=1e-6) and np.allclose(a.intr, b.intr, atol=1e-9)
        assert a.sep.nmac == b.sep.nmac and a.sep.miss_h_m == pytest.approx(b.sep.miss_h_m, abs=1e-6)


@pytest.mark.parametrize("cameras", [1, 3])
def test_fast_flight_started_late_equals_the_whole_flight(cameras):
    """Flying from the frame before the sensor's first warning (or not at all when none comes)
    gives the flight of the whole loop from frame 0."""
    o = _opts(cameras=cameras)
    yaws = tuple(math.radians(y) for y in o.yaws_deg())
    flown = 0
    for i in range(6):
        e = sample(o, i)
        scn = e.scenario()
        spec = EncounterSpec("cor", i, e.seed, scn, e.closing_mps)
        without = straight_open_loop(spec, e)
        late = fly_fast(o, e, spec, PipelineConfig(), without)
        cam = scn.camera()
        fp = FittedPerception(cam, Avoider(array_avoid_config(AvoidConfig(), cameras), cam), SM, seed=e.seed,
                              fps=scn.fps, n_frames=scn.n_frames, yaws_rad=yaws)

        def perceive(t, k, world, fp=fp):
            p, v = world.intruder_states()[0]
            return fp.step(t, world.ship.position, world.ship.velocity, world.ship.attitude(), p, v)

        whole = fly(spec, perceive, World(scn, [e.trajectory()]))
        np.testing.assert_allclose(late.own, whole.own, atol=1e-6)
        assert late.sep.nmac == whole.sep.nmac and late.sep.miss_h_m == pytest.approx(whole.sep.miss_h_m, abs=1e-6)
        assert late.t_first_cmd_s == whole.t_first_cmd_s or not (math.isfinite(late.t_first_cmd_s)
                                                                 or math.isfinite(whole.t_first_cmd_s))
        flown += math.isfinite(whole.t_first_cmd_s)
    assert flown >= 2  # some encounters were avoided, so the late start was exercised


def test_array_sensor_sees_by_the_most_central_camera():
    cam = Camera.from_hfov(51.0, 1024, 768)
    yaws = tuple(math.radians(y) for y in (-51.0, 0.0, 51.0))
    fp = FittedPerception(cam, Avoider(AvoidConfig(), cam), SM, yaws_rad=yaws)
    one = FittedPerception(cam, Avoider(AvoidConfig(), cam), SM)
    own = np.array([0.0, 0.0, -500.0])
    for az in (-70.0, -30.0, 0.0, 20.0, 60.0, 76.0, 80.0):
        a = math.radians(az)
        tgt = own + 1000.0 * np.array([math.cos(a), math.sin(a), -0.01])
        b, _e, r, vis = fp.los(own, (0.0, 0.0, 0.0), tgt)
        assert vis == (abs(az) <= 76.5) and r == pytest.approx(1000.0 * math.sqrt(1.0001))
        if vis:
            assert b == pytest.approx(a, abs=1e-12)
        vis1 = one.los(own, (0.0, 0.0, 0.0), tgt)[3]
        assert vis1 == (abs(az) <= 25.5)


def test_fly_encounter_is_reproducible_and_avoids():
    o = _opts()
    rows = [fly_encounter(o, i) for i in range(8)]
    assert rows == [fly_encounter(o, i) for i in range(8)]
    assert set(COLUMNS) <= set(rows[0])
    assert all(r["nmac_without"] for r in rows)  # NMAC-risk sampling
    assert sum(r["nmac_with"] for r in rows) < len(rows)
    assert all(r["t_first_cmd_s"] != "" for r in rows if not r["nmac_with"])


def test_fit_logistic_recovers_known_parameters():
    rng = np.random.default_rng(0)
    r = rng.uniform(100, 3000, 20000)
    a, b = -6.0 * math.log(900.0), 6.0
    hit = rng.random(r.size) < 1 / (1 + np.exp(a + b * np.log(r)))
    fa, fb = fit_logistic(np.log(r), hit)
    assert fb == pytest.approx(b, rel=0.08) and math.exp(-fa / fb) == pytest.approx(900.0, rel=0.03)
    # the obvious check: the fit's log-likelihood is no worse than the truth's
    def ll(aa, bb):
        p = 1 / (1 + np.exp(aa + bb * np.log(r)))
        return np.sum(np.where(hit, np.log(p), np.log1p(-p)))
    assert ll(fa, fb) >= ll(a, b) - 1e-6


# --------------------------------------------------------------------------- metrics
def _row(i, nw, nwi, lw=True, lwi=True, w=1.0, t="20.0", approach=180.0):
    return {"index": i, "nmac_without": nw, "nmac_with": nwi, "lowc_without": lw, "lowc_with": lwi, "weight": w,
            "tcpa_at_first_cmd_s": t, "approach_deg": approach, "closing_mps": 60.0, "layer": 1,
            "category": "vfr"}


def test_model_summary_counts_and_intervals():
    rows = [_row(i, True, i < 3) for i in range(30)] + [_row(30, False, True, False, True, t="")]
    s = model_summary(rows)
    assert s["nmac_without_count"] == 30 and s["nmac_with_count"] == 4
    assert s["risk_ratio"] == pytest.approx(4 / 30)
    assert s["induced_nmac"] == 1 and s["induced_lowc"] == 1
    assert s["risk_ratio_ci"] == pytest.approx(list(wilson(4, 30)))
    assert s["lowc_ratio"] == pytest.approx(31 / 30)
    assert s["alerted_fraction"] == pytest.approx(30 / 31)
    assert s["alert_before_pilot_response"] == 1.0


def test_weighted_ratio_and_bootstrap_interval():
    rows = [_row(i, True, i % 4 == 0, w=1.0 + i) for i in range(40)]
    s = model_summary(rows)
    w = 1.0 + np.arange(40)
    assert s["weighted"] and s["risk_ratio"] == pytest.approx(w[::4].sum() / w.sum())
    lo, hi = s["risk_ratio_ci"]
    assert lo < s["risk_ratio"] < hi
    assert all(math.isnan(v) for v in ratio_interval(0, 0, 5))  # no unmitigated event


def test_breakdown_classes():
    assert approach_class(180) == "head-on" and approach_class(-170) == "head-on"
    assert approach_class(90) == "crossing" and approach_class(10) == "overtaking"
    rows = [_row(0, True, False, approach=180), _row(1, True, True, approach=90)]
    b = breakdown(rows)
    assert b["approach"]["head-on"]["risk_ratio"] == 0.0 and b["approach"]["crossing"]["risk_ratio"] == 1.0


# --------------------------------------------------------------------------- executor
def test_row_journal_resumes_after_a_torn_line(tmp_path):
    p = tmp_path / "t.csv"
    j = RowJournal(p, ["index", "v"])
    j.add([{"index": 0, "v": 0}, {"index": 1, "v": 1}])
    j.close()
    with open(p, "a") as f:
        f.write("2,")  # killed mid-row
    j2 = RowJournal(p, ["index", "v"])
    assert j2.done() == {0, 1}
    j2.add([{"index": 2, "v": 4}])
    j2.close()
    assert list(csv.DictReader(open(p))) == [{"index": "0", "v": "0"}, {"index": "1", "v": "1"},
                                             {"index": "2", "v": "4"}]
    with pytest.raises(InputError, match="columns"):
        RowJournal(p, ["index", "w"])


def _wait_for_port(port, limit_s):
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"no scheduler on port {port} after {limit_s} s")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cluster_of_separate_processes_on_loopback():
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, stopped at the end."""
    dask = shutil.which("dask") or str(__import__("pathlib").Path(sys.executable).with_name("dask"))
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", "--idle-timeout", "300"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        _wait_for_port(port, 120.0)
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--no-dashboard", "--no-nanny",
                                           "--host", "127.0.0.1", "--death-timeout", "120"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        # the same rows as in this process, whichever worker flew which encounter
        jobs = [(_opts(), [i]) for i in range(2)]
        here, there = [], []
        run_tasks(fly_chunk, jobs, workers=1, on_result=lambda r: here.extend(r[0]))
        run_tasks(fly_chunk, jobs, scheduler=addr, on_result=lambda r: there.extend(r[0]))
        assert sorted(there, key=lambda r: r["index"]) == here
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


# --------------------------------------------------------------------------- CLI
def _sensor_file(tmp_path):
    f = tmp_path / "sensor.json"
    f.write_text(json.dumps({"lenses": {"wide51": SM.to_dict()}}))
    return f


def test_cli_closedloop_model_fast_resumes(tmp_path, capsys):
    f = _sensor_file(tmp_path)
    base = ["closedloop", "--model", "cor", "--fidelity", "fast", "--n", "6", "--seed", "3", "--workers", "1",
            "--sensor-model", str(f)]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    d = json.loads((tmp_path / "a" / "closedloop.json").read_text())
    for k in ("encounters", "nmac_with", "nmac_without", "risk_ratio", "risk_ratio_ci", "lowc_with",
              "lowc_without", "induced_nmac", "breakdown"):
        assert k in d
    assert d["encounters"] == 6
    full = (tmp_path / "a" / "table.csv").read_text()
    # a killed run: two rows and a torn third kept; the rerun flies the rest and gives the same table
    (tmp_path / "b").mkdir()
    lines = (tmp_path / "a" / "encounters.csv").read_text().splitlines(keepends=True)
    (tmp_path / "b" / "encounters.csv").write_text("".join(lines[:3]) + lines[3][:10])
    shutil.copy(tmp_path / "a" / "options.json", tmp_path / "b" / "options.json")
    assert main(base + ["--out", str(tmp_path / "b")]) == 0
    d2 = json.loads((tmp_path / "b" / "closedloop.json").read_text())
    assert d2["flown_now"] == 4
    assert (tmp_path / "b" / "table.csv").read_text() == full
    capsys.readouterr()


def test_cli_closedloop_model_bad_input(tmp_path, capsys):
    assert main(["closedloop", "--model", "cor", "--n", "0", "--out", str(tmp_path / "x")]) == 2
    assert main(["closedloop", "--model", "cor", "--fidelity", "fast", "--sensor-model", str(tmp_path / "no.json"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "no.json" in capsys.readouterr().err
    assert main(["closedloop", "--model", "cor", "--scheduler", "127.0.0.1:1", "--out", str(tmp_path / "x")]) == 2
    assert main(["closedloop", "--model", "cor", "--cameras", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--cameras" in capsys.readouterr().err


def test_fitted_table_is_the_hit_rate_per_range_bin():
    from saa.sim.sensormodel import RANGE_EDGES_M, fit_sensor_model

    rng = np.random.default_rng(2)
    r = rng.uniform(0, 2400, 6000)
    truth = np.where(r < 500, 0.2, 0.9)  # not monotone in range: lost when resolved
    hit = rng.random(r.size) < truth
    rec = {"lens": "wide51", "range_m": list(r), "hit": list(hit), "angle_err": [(1e-3, -1e-3)] * 10,
           "t_track": 1.0, "t_cmd": 3.5, "index": 0}
    sm = fit_sensor_model([rec], "wide51")
    for c, p in zip(sm.table_range_m, sm.table_pd):
        i = int(np.digitize(c, RANGE_EDGES_M)) - 1
        sel = (r >= RANGE_EDGES_M[i]) & (r < RANGE_EDGES_M[i + 1])
        assert p == pytest.approx(hit[sel].mean())  # the obvious per-bin count
    assert sm.pd(125.0) == pytest.approx(sm.table_pd[0]) and sm.pd(10_000.0) == pytest.approx(sm.table_pd[-1])
    assert sm.latency_s == 2.5 and sm.angle_sd_rad == pytest.approx(1e-3)
    assert sm.range_at(0.95) < 3000.0 and sm.range_at(0.1) == math.inf
