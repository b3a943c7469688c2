"""Threshold calibration: reproducible, ordered by the budget, sane against the data."""

from __future__ import annotations

import numpy as np
import pytest

from saa.eval.calibrate import calibrate, sky_frames
from saa.cli import main
from saa.core.errors import ConfigError

SMALL = dict(frames=160, shape=(40, 48), burn_in=20, block_frames=10)


@pytest.mark.parametrize("name", ["hmm", "viterbi", "bank"])
def test_reproducible_and_above_the_observed_maxima(name):
    a = calibrate(name, seed=3, **SMALL)
    b = calibrate(name, seed=3, **SMALL)
    assert a == b
    assert a.n_blocks == 14
    assert a.threshold > a.max_observed > a.mean
    assert a.filter == name and a.threshold == pytest.approx(
        a.gumbel_loc - a.gumbel_scale * np.log(-np.log1p(-a.exceed_prob_per_block)))


def test_stricter_budget_gives_higher_threshold():
    lo = calibrate("hmm", budget_hours=1.0, **SMALL)
    hi = calibrate("hmm", budget_hours=100.0, **SMALL)
    assert hi.threshold > lo.threshold
    assert lo.exceed_prob_per_block == pytest.approx(10 / (3600 * 15))


def test_sky_frames_are_seeded_uint8():
    a = list(sky_frames((8, 10), 3, seed=1))
    b = list(sky_frames((8, 10), 3, seed=1))
    assert all(x.dtype == np.uint8 and x.shape == (8, 10) for x in a)
    assert all((x == y).all() for x, y in zip(a, b))
    assert not (a[0] == a[1]).all()


def test_too_few_frames_raise():
    with pytest.raises(ConfigError, match="frames"):
        calibrate("hmm", frames=50, shape=(40, 48), burn_in=20, block_frames=10)


def test_cli_prints_threshold_and_rejects_bad_input(capsys):
    rc = main(["calibrate", "--filter", "hmm", "--frames", "160", "--size", "48x40",
               "--burn-in", "20", "--block-frames", "10"])
    out = capsys.readouterr().out
    assert rc == 0 and "threshold" in out and "Gumbel" in out
    assert main(["calibrate", "--size", "big"]) == 2
    assert main(["calibrate", "--frames", "10", "--size", "48x40"]) == 2
    assert "frames" in capsys.readouterr().err
