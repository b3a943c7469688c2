"""Ad-hoc Viterbi filter (Algorithm 10.2): loop reference, branches, detection."""

from __future__ import annotations

import numpy as np
import pytest

from _tbd_helpers import moving_dot_frames
from saa.tbd import TBDConfig, ViterbiFilter
from saa.tbd.measurement import robust_scale
from saa.tbd.viterbi import predecessor_offsets

#: Allowed moves (a down, b right) per branch for reach 1, written out by hand.
HAND_OFFSETS = {
    (0, 1): {(0, 0), (-1, 1), (0, 1), (1, 1)},     # right
    (0, -1): {(0, 0), (-1, -1), (0, -1), (1, -1)},  # left
    (1, 0): {(0, 0), (1, -1), (1, 0), (1, 1)},      # down
    (-1, 0): {(0, 0), (-1, -1), (-1, 0), (-1, 1)},  # up
}
BRANCHES = [(0, 1), (0, -1), (1, 0), (-1, 0)]


def loop_viterbi(frames, beta=0.75):
    """F_k^r(i,j) = beta max_{(a,b) in P_r} F_{k-1}^r(i-a, j-b) + (1-beta) Y_k(i,j)/sigma_k."""
    H, W = frames[0].shape
    F = [np.zeros((H, W)) for _ in BRANCHES]
    for Y in frames:
        _, s = robust_scale(Y)
        newF = []
        for r, d in enumerate(BRANCHES):
            G = np.empty((H, W))
            for i in range(H):
                for j in range(W):
                    best = -np.inf
                    for a, b in HAND_OFFSETS[d]:
                        ii, jj = i - a, j - b
                        if 0 <= ii < H and 0 <= jj < W:
                            best = max(best, F[r][ii, jj])
                    G[i, j] = beta * best + (1 - beta) * float(Y[i, j]) / s
            newF.append(G)
        F = newF
        comb = np.maximum.reduce(F)
        yield float(comb.max()), comb, F


def test_offsets_match_hand_written_sets():
    for d, want in HAND_OFFSETS.items():
        assert set(predecessor_offsets(d, 1)) == want


def test_matches_loop_reference_over_many_frames(rng):
    shape = (12, 16)
    f = ViterbiFilter(TBDConfig(filter="viterbi"), shape)
    frames, _ = moving_dot_frames(shape, 30, start_xy=(1, 2), velocity_xy=(0.5, 0.3),
                                  amplitude=3.0, sigma=1.0, rng=rng)
    for Y, (gamma, comb, F) in zip(frames, loop_viterbi(frames)):
        out = f.step(Y)
        np.testing.assert_allclose(out.posterior, comb, rtol=1e-5, atol=1e-5)
        assert out.statistic == pytest.approx(gamma, rel=1e-5)
        iy, ix = np.unravel_index(np.argmax(comb), comb.shape)
        assert out.location_xy == (float(ix), float(iy))
        assert np.isnan(out.log_norm)
        assert out.branch == int(np.argmax([Fr[iy, ix] for Fr in F]))


@pytest.mark.parametrize("branch,velocity", [(0, (1, 0)), (1, (-1, 0)), (2, (0, 1)), (3, (0, -1))])
def test_branch_matching_the_motion_wins(branch, velocity):
    shape = (40, 40)
    f = ViterbiFilter(TBDConfig(filter="viterbi"), shape)
    for k in range(20):
        Y = np.full(shape, 0.1, np.float32)
        Y[::2, ::2] = 0.3   # a non-degenerate noise scale
        Y[20 + velocity[1] * k, 20 + velocity[0] * k] = 5.0
        out = f.step(Y)
    assert out.branch == branch
    assert out.location_xy == (20.0 + velocity[0] * 19, 20.0 + velocity[1] * 19)
