"""One contract for every tracker (:class:`saa.track.TrackerProtocol`): both back ends of
:class:`saa.track.Tracker`: types, confirmation, bad input, reset, determinism, inputs left
unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from saa.core.camera import Camera
from saa.core.frame import Attitude
from saa.core.types import Detections, Track
from saa.track import Tracker, TrackerConfig, TrackerProtocol

CAM = Camera.from_hfov(51.0, 640, 480)


def _detections(n: int = 12, seed: int = 0) -> list[Detections]:
    """A target drifting right, 1.5 px a frame, and one random false detection a frame."""
    r = np.random.default_rng(seed)
    out = []
    for k in range(n):
        xy = np.array([[200.0 + 1.5 * k, 240.0], r.uniform([0, 0], [639, 479])]) + [r.normal(0, 0.3, 2), [0, 0]]
        out.append(Detections(xy, np.array([5.0, 1.0])))
    return out


@pytest.fixture(params=["lean", "stonesoup"])
def make(request):
    return lambda: Tracker(TrackerConfig(backend=request.param, confirm_m=3, confirm_n=4), CAM)


def _run(trk, dets, attitude=None):
    return [trk.step(k / 15, d, attitude) for k, d in enumerate(dets)]


def _key(tracks: list[Track]):
    return [(t.track_id, t.status, t.xy.round(9).tolist(), round(t.bearing_rate, 12)) for t in tracks]


def test_tracks_the_target_with_stable_ids(make):
    trk = make()
    assert isinstance(trk, TrackerProtocol)
    out = _run(trk, _detections())
    assert all(isinstance(ts, list) and all(isinstance(t, Track) for t in ts) for ts in out)
    last = [t for t in out[-1] if t.status == "confirmed"]
    assert len(last) == 1 and last[0].track_id >= 1
    assert abs(last[0].xy[0] - (200 + 1.5 * 11)) < 1.5 and abs(last[0].xy[1] - 240) < 1.5
    assert [t.track_id for t in out[-1]] == sorted(t.track_id for t in out[-1])


def test_empty_frames_and_attitude(make):
    trk = make()
    assert trk.step(0.0, Detections.empty(), Attitude(0.0, 0.0, 0.0)) == []
    out = _run(trk, _detections(), Attitude(0.01, 0.02, 0.3))
    assert trk.frame == "level" and any(t.status == "confirmed" for t in out[-1])


def test_time_going_backwards_raises(make):
    trk = make()
    trk.step(1.0, Detections.empty())
    with pytest.raises(ValueError, match="backwards"):
        trk.step(0.5, Detections.empty())
    with pytest.raises(ValueError, match="finite"):
        trk.step(float("nan"), Detections.empty())


def test_reset_restores_initial_behaviour_and_ids(make):
    trk = make()
    dets = _detections()
    first = _run(trk, dets)
    trk.reset()
    again = _run(trk, dets)
    assert [_key(a) for a in first] == [_key(b) for b in again]


def test_same_input_same_output_and_input_untouched(make):
    dets = _detections(seed=5)
    copies = [d.xy.copy() for d in dets]
    a, b = _run(make(), dets), _run(make(), dets)
    assert [_key(x) for x in a] == [_key(y) for y in b]
    for d, c in zip(dets, copies):
        np.testing.assert_array_equal(d.xy, c)
