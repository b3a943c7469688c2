"""One contract for every avoider (:class:`saa.avoid.AvoiderProtocol`): the avoider acting on
warnings or on advisories: types, inactive without a conflict, reset, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from saa.avoid import AvoidConfig, Avoider, AvoiderProtocol
from saa.core.camera import Camera
from saa.core.types import Alert, Command, Track

CAM = Camera.from_hfov(51.0, 640, 480)


def _frames(n: int = 45):
    """A confirmed track slightly right of the nose: a warning from frame 10 to 25."""
    out = []
    for k in range(n):
        tr = Track(1, np.array([340.0, 240.0]), 0.03, 0.0, 0.0, 0.0, np.array([2e-4, 2e-4]), "confirmed")
        level = "warning" if 10 <= k < 25 else "none"
        out.append(([tr], [Alert(1, level, "test")]))
    return out


@pytest.fixture(params=["warning", "advisory"])
def make(request):
    return lambda: Avoider(AvoidConfig(act_on=request.param, hold_s=0.5), CAM)


def _run(av, frames):
    return [av.step(k / 15, ts, al) for k, (ts, al) in enumerate(frames)]


def test_commands_only_in_conflict(make):
    av = make()
    assert isinstance(av, AvoiderProtocol)
    cmds = _run(av, _frames())
    assert all(isinstance(c, Command) for c in cmds)
    assert not any(c.active for c in cmds[:10]) and all(c.active for c in cmds[10:25])
    assert cmds[24].heading_cmd_deg < 0                     # threat on the right: turn left
    assert repr(make().step(0.0, [], [])) == repr(Command())


def test_reset_and_determinism(make):
    av = make()
    frames = _frames()
    first = _run(av, frames)
    av.reset()
    assert av.phase == "idle"
    assert repr(_run(av, frames)) == repr(first) == repr(_run(make(), frames))   # NaN-safe
