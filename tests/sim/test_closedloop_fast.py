"""The fast fidelity's outcome table against a recorded one, and its exact shortcuts.

``fast_reference.json`` holds the rows (CSV text, the columns of ``table.csv``) of a few
small batches flown by the straightforward loop: the own-ship stepped with the
``max``/``min`` clips and the velocity recomputed per sub-step, the intruder's state
interpolated per frame, the sensor's line of sight by NumPy products. The loop as it is
must give the same table byte for byte. To record it again (only where a change of the
outcomes is intended and shown): ``PYTHONPATH=src python tests/sim/test_closedloop_fast.py``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from saa.cli.closedloop_model import default_sensor_model
from saa.pipeline.config import PipelineConfig
from saa.sim.closedloop_flight import World
from saa.sim.closedloop_model import COLUMNS, BatchOptions, fly_encounter, sample
from saa.sim.sensormodel import FittedPerception, load_sensor_model

REFERENCE = Path(__file__).with_name("fast_reference.json")

#: name: (options, number of encounters)
BATCHES = {
    "cor-1cam": ({"model": "cor", "seed": 11, "cameras": 1}, 16),
    "cor-3cam": ({"model": "cor", "seed": 12, "cameras": 3}, 24),
    "uncor-3cam": ({"model": "uncor", "seed": 13, "cameras": 3}, 16),
    "cor-5cam": ({"model": "cor", "seed": 14, "cameras": 5}, 8),
    "cor-1cam-15fps": ({"model": "cor", "seed": 15, "cameras": 1, "fps": 15.0}, 6),
}


def _opts(kw: dict) -> BatchOptions:
    return BatchOptions(**{"fidelity": "fast", "fps": 5.0, "sensor": default_sensor_model()["lenses"],
                           "config": PipelineConfig(), **kw})


def table_text(name: str) -> str:
    kw, n = BATCHES[name]
    opts = _opts(kw)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(fly_encounter(opts, i) for i in range(n))
    return buf.getvalue()


@pytest.mark.parametrize("name", sorted(BATCHES))
def test_fast_table_is_the_recorded_one(name):
    ref = json.loads(REFERENCE.read_text())[name]
    got = table_text(name)
    assert got == ref
    rows = list(csv.DictReader(io.StringIO(got)))
    assert any(r["t_first_cmd_s"] for r in rows)  # the closed loop was flown


def test_tabulated_intruder_states_are_the_interpolated_ones():
    opts = _opts({"model": "cor", "seed": 5})
    for i in range(4):
        e = sample(opts, i)
        scn = e.scenario()
        tr = e.trajectory()
        times = [k / 7.0 for k in range(-3, scn.n_frames + 20)]  # before, along and past the track
        w = World(scn, [tr])
        w.tabulate(times)
        for t in times:
            w.time_s = t
            (p, v), = w.intruder_states()
            p0, v0, _ = tr.state(t)
            assert p.tolist() == p0.tolist() and v.tolist() == v0.tolist()


@pytest.mark.parametrize("cameras", [1, 3])
def test_sensor_line_of_sight_is_the_numpy_products(cameras):
    """:meth:`FittedPerception.los` on floats against the products written with NumPy."""
    from saa.avoid.avoider import AvoidConfig, Avoider
    from saa.core.geometry import R_BODY_FROM_CAM, body_from_cam, ned_from_body
    from saa.sim.closedloop_flight import camera_los

    opts = _opts({"model": "cor", "seed": 5, "cameras": cameras})
    cam = sample(opts, 0).scenario().camera()
    yaws = tuple(math.radians(y) for y in opts.yaws_deg())
    fp = FittedPerception(cam, Avoider(AvoidConfig(), cam), load_sensor_model(opts.sensor["wide51"]), yaws_rad=yaws)
    rng = np.random.default_rng(1)
    seen = 0
    for _ in range(3000):
        own = rng.uniform(-500, 500, 3) + [0, 0, -600]
        tgt = own + rng.normal(0, 1, 3) * [2000, 2000, 100]
        att = (0.0, 0.0, 0.0) if rng.random() < 0.2 else tuple(rng.uniform(-0.5, 0.5, 3) * [1, 0.2, 6])
        d_body = ned_from_body(*att).T @ (tgt - own)
        if cameras == 1:
            d = R_BODY_FROM_CAM.T @ d_body
            b, e, vis = camera_los(cam, d)
            want = (b, e, float(np.linalg.norm(d)), vis)
        else:
            best = None
            for y in yaws:
                b, e, vis = camera_los(cam, body_from_cam(y).T @ d_body)
                if vis and (best is None or abs(b) < abs(best[0] - best[2])):
                    best = (b + y, e, y)
            want = ((best[0], best[1]) if best else (math.nan, math.nan)) + (float(np.linalg.norm(d_body)),
                                                                             best is not None)
        got = fp.los(own, att, tgt)
        seen += want[3]
        assert repr(got) == repr(want)
    assert seen > 300


def test_attitude_matrix_is_ned_from_body():
    from saa.core.geometry import ned_from_body
    from saa.sim.sensormodel import _ned_from_body

    rng = np.random.default_rng(3)
    for _ in range(5000):
        att = [rng.uniform(-math.pi, math.pi) if rng.random() < 0.8 else float(rng.choice([0.0, -0.0]))
               for _ in range(3)]
        assert _ned_from_body(*att).tolist() == ned_from_body(*att).tolist()


@pytest.mark.parametrize("cameras", [1, 3])
def test_intruder_outside_the_cone_is_in_no_image(cameras):
    """:meth:`FittedPerception._outside` only where :meth:`FittedPerception.los` sees nothing, and
    it holds for most directions off the nose (so the shortcut is taken)."""
    from saa.avoid.avoider import AvoidConfig, Avoider

    opts = _opts({"model": "cor", "seed": 5, "cameras": cameras})
    cam = sample(opts, 0).scenario().camera()
    yaws = tuple(math.radians(y) for y in opts.yaws_deg())
    fp = FittedPerception(cam, Avoider(AvoidConfig(), cam), load_sensor_model(opts.sensor["wide51"]), yaws_rad=yaws)
    rng = np.random.default_rng(2)
    outside = near_edge = 0
    for _ in range(6000):
        own = np.array([0.0, 0.0, -600.0])
        tgt = own + rng.normal(0, 1, 3) * [1500, 1500, 300]
        att = (rng.uniform(-0.6, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi))
        out = fp._outside(own, att, tgt)
        vis = fp.los(own, att, tgt)[3]
        assert not (out and vis)
        outside += out
        near_edge += vis
    assert 0.3 * 6000 < outside < 0.95 * 6000 and near_edge > 100
    five = FittedPerception(cam, Avoider(AvoidConfig(), cam), load_sensor_model(opts.sensor["wide51"]), yaws_rad=(-1.8, -0.9, 0, 0.9, 1.8))
    assert not five._outside(np.zeros(3), (0.0, 0.0, 0.0), np.array([-1000.0, 0.0, 0.0]))  # reaches past 90 deg


if __name__ == "__main__":
    REFERENCE.write_text(json.dumps({name: table_text(name) for name in sorted(BATCHES)}, indent=1) + "\n")
    print(f"wrote {REFERENCE}", file=sys.stderr)
