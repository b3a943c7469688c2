"""``saa bench --only scale``: every size, target count and decoder gets a row."""

from __future__ import annotations

import math

import numpy as np

from saa.bench import scale


def test_sky_frames_hold_the_asked_number_of_dark_targets():
    f0 = scale.sky_frames(2, (120, 160), targets=0, seed=3)
    f4 = scale.sky_frames(2, (120, 160), targets=4, seed=3)
    diff = f0[0].image.astype(int) - f4[0].image.astype(int)
    assert f4[0].image.shape == (120, 160) and f4[0].image.dtype == np.uint8
    assert 4 <= int((diff > 6).sum()) <= 4 * 5       # 1-px discs (up to 5 pixels each), darker


def test_run_reports_every_size_target_count_and_decoder(monkeypatch):
    monkeypatch.setattr(scale, "SIZES", (("tiny", (96, 128)), ("small", (120, 160))))
    monkeypatch.setattr(scale, "TARGETS", (0, 2))
    monkeypatch.setattr(scale, "E2E", (256, 256))         # the front ahead: the decoding modes differ
    rows = scale.run(quick=True)
    names = [r.name for r in rows]
    assert names[:2] == ["total stage work, tiny", "total stage work, small"]
    assert "peak RSS" in rows[1].note and "floor" in rows[0].note
    assert sum(r.group == "targets" for r in rows) == 2
    assert {r.name for r in rows if r.group == "decode"} >= {"decode only, PNG flight folder",
                                                            "decode only, FFV1 .mkv (lossless)"}
    e2e = {r.name: r for r in rows if r.group == "e2e"}
    for fmt in ("PNG flight folder", "FFV1 .mkv (lossless)"):
        for where in ("in turn", "on a thread", "in a worker process"):
            assert f"decode {where} + Pipeline.run, {fmt}" in e2e
        assert math.isfinite(e2e[f"decode in a worker process + Pipeline.run, {fmt}"].baseline_ms)
        assert "two-core bound" in e2e[f"decode in a worker process + Pipeline.run, {fmt}"].note
    for where in ("in turn", "in a worker process"):
        assert "peak memory" in e2e[f"saa detect, decode {where}, small"].note
    assert all(math.isfinite(r.ms_per_frame) and r.ms_per_frame > 0 for r in rows)
