"""The closed loop over the wire: a pymavlink vehicle process flies an encounter, the pipeline
sees it through the simulated camera on board, and its commands steer the vehicle."""

import json

import numpy as np

from saa.cli import main
from saa.sim.closedloop import fly, separation
from saa.sim.encounter import place_intruder

from _loop import encounter, fly_over_mavlink


def _intervals(ts):
    return np.diff(np.asarray(ts, float))


def test_closed_loop_over_mavlink_avoids_the_nmac_and_records_it(tmp_path):
    sp = encounter()
    without = fly(sp, None)
    assert without.sep.nmac                                      # unmitigated: a near mid-air collision
    summary, figures, vehicle = fly_over_mavlink(tmp_path, sp, record=tmp_path / "rec")
    t, own = np.asarray(vehicle["t"]), np.asarray(vehicle["ned"])
    assert t[-1] >= sp.scenario.duration_s - 0.1
    tr = place_intruder(sp.scenario, sp.scenario.intruders[0])
    sep = separation(t, own, np.array([tr.state(x)[0] for x in t]))
    assert not sep.nmac and sep.min_range_m > 2 * without.sep.min_range_m

    rx = vehicle["rx"]
    hb = _intervals(rx["HEARTBEAT"])
    # the companion's HEARTBEAT at 1 Hz: on a loaded machine one gap can stretch (2.7 s seen)
    assert np.all(hb > 0.8) and 0.9 <= np.median(hb) <= 1.1 and np.mean(hb < 1.3) >= 0.9
    sp_t = _intervals(rx["SET_POSITION_TARGET_GLOBAL_INT"])
    # setpoints at most 5 Hz: counted in 2 s windows at the receiver, where a loaded machine
    # delays one message and delivers the next on time (intervals 0.77 s then 0.14 s)
    arrive = np.asarray(rx["SET_POSITION_TARGET_GLOBAL_INT"], float)
    in_2s = np.searchsorted(arrive, arrive + 2.0, side="left") - np.arange(len(arrive))
    assert len(sp_t) >= 10 and in_2s.max() <= 11 and np.median(sp_t) >= 0.19    # ...
    assert np.median(sp_t) <= 0.5                                 # ... and at least PX4's 2 Hz
    assert vehicle["modes"][0][1] == "guided" and vehicle["modes"][-1][1] == "mission"   # and back
    col = vehicle.get("collisions", [])
    assert col and all(c[2] in (1, 2) for c in col)              # threat LOW (advisory) / HIGH (warning)
    for tid in {c[1] for c in col}:
        ts = [c[0] for c in col if c[1] == tid]
        assert len(ts) < 2 or np.min(_intervals(ts)) >= 0.45      # <= 2 Hz per track
    m = figures["mavlink"]
    assert m["received_per_s"]["ATTITUDE"] > 30 and m["bad_messages"] == 0 and m["link_losses"] == 0
    assert m.get("frames_without_attitude", 0) <= 2              # the state came over the link

    # the recording of the live run is a SOURCE that gives its results to the bit
    live = tmp_path / "res"
    assert main(["run", str(tmp_path / "rec"), "--out", str(tmp_path / "replay"), "--video", "none",
                 "--no-report", "--quiet", "--config", str(_advisory_config(tmp_path))]) == 0
    for name in ("detections.csv", "tracks.csv", "alerts.csv", "commands.csv", "candidates.csv"):
        assert (live / name).read_text() == (tmp_path / "replay" / name).read_text(), name
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["recorder"]["state_log"] is False and meta["recorder"]["dropped"] == 0


def _advisory_config(tmp_path):
    p = tmp_path / "advisory.toml"
    p.write_text('[avoid]\nact_on = "advisory"\n')
    return p
