"""One contract for every assessor (:class:`saa.assess.AssessorProtocol`), the assessor
under each looming rule: types, which tracks are assessed, reset, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from saa.assess import LEVELS, AssessConfig, Assessor, AssessorProtocol
from saa.core.types import Alert, Track


def _track(tid: int, k: int, status: str = "confirmed", rate: float = 0.0) -> Track:
    return Track(tid, np.array([320.0, 240.0]), 0.01 + rate * k / 15, 0.0, rate, 0.0,
                 np.array([2e-4, 2e-4]), status, hits=k + 1, age=k + 1, score=5.0 * 1.02 ** k)


def _frames(n: int = 60) -> list[list[Track]]:
    """A steady (constant-bearing) track 2, a crossing track 1, a tentative track 3."""
    return [[_track(1, k, rate=0.05), _track(2, k), _track(3, k, "tentative")] for k in range(n)]


@pytest.fixture(params=["off", "veto", "require"])
def make(request):
    return lambda: Assessor(AssessConfig(looming=request.param, warn_persist_s=1.0))


def _run(a, frames):
    return [a.step(k / 15, ts) for k, ts in enumerate(frames)]


def test_one_alert_per_assessed_track(make):
    a = make()
    assert isinstance(a, AssessorProtocol)
    for alerts in _run(a, _frames()):
        assert all(isinstance(x, Alert) and x.level in LEVELS for x in alerts)
        assert [x.track_id for x in alerts] == [1, 2]              # sorted, no tentative track


def test_a_steady_line_of_sight_alerts_and_a_crossing_one_does_not(make):
    last = _run(make(), _frames())[-1]
    levels = {x.track_id: x.level for x in last}
    assert levels[1] == "none" and levels[2] != "none"


def test_reset_and_determinism(make):
    a = make()
    frames = _frames()
    first = _run(a, frames)
    a.reset()
    again, other = _run(a, frames), _run(make(), frames)
    key = [[(x.track_id, x.level, x.reason) for x in al] for al in first]
    assert key == [[(x.track_id, x.level, x.reason) for x in al] for al in again]
    assert key == [[(x.track_id, x.level, x.reason) for x in al] for al in other]
