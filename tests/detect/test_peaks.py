"""greedy_suppress against the rule written out directly."""

from __future__ import annotations


from saa.detect.peaks import greedy_suppress


def _reference(xy, order, radius, max_keep, allow):
    kept = []
    for i in order:
        ok = True
        for j in kept:
            near = max(abs(xy[i][0] - xy[j][0]), abs(xy[i][1] - xy[j][1])) < radius
            if near and not (allow is not None and allow(i, j)):
                ok = False
        if ok and len(kept) < max_keep:
            kept.append(i)
    return kept


def test_greedy_suppress_matches_the_direct_rule(rng):
    for _ in range(50):
        n = int(rng.integers(0, 30))
        xy = rng.integers(0, 40, (n, 2)).astype(float)
        amp = rng.random(n)
        order = list(rng.permutation(n))
        radius, cap = float(rng.integers(1, 12)), int(rng.integers(1, 8))
        for allow in (None, lambda i, j: amp[i] >= 0.5 * amp[j]):
            assert greedy_suppress(xy, order, radius_px=radius, max_keep=cap, allow=allow) == \
                _reference(xy.tolist(), order, radius, cap, allow)
