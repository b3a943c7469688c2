"""Tests of the encounter-model reader and sampler (saa.sim.encounters, saa.sim.encounters_tracks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from saa.core.errors import InputError
from saa.sim.encounters import load_model
from saa.sim.encounters_tracks import FT, KT, encounter_rng, fly_track, sample_encounter


@pytest.fixture(scope="module")
def cor():
    return load_model("cor")


@pytest.fixture(scope="module")
def uncor():
    return load_model("uncor")


def _flat_counts(path, part):
    """The count line as the README describes it, read without the module."""
    text = path.read_text().splitlines()
    k = text.index(f"# N_{part}")
    return np.array(text[k + 1].split(), dtype=float)


def _chi2_ok(observed, probs, alpha=1e-3):
    """Chi-square goodness of fit, bins with expected count < 5 pooled."""
    observed = np.asarray(observed, float)
    exp = np.asarray(probs, float) * observed.sum()
    big = exp >= 5
    o = np.append(observed[big], observed[~big].sum())
    e = np.append(exp[big], exp[~big].sum())
    if e[-1] == 0:
        o, e = o[:-1], e[:-1]
    return stats.chisquare(o, e).pvalue > alpha


@pytest.mark.parametrize("name", ["cor", "uncor"])
def test_tables_follow_the_readme_layout(name, request):
    m = request.getfixturevalue(name)
    flat = _flat_counts(m.path, "initial")
    net = m.initial
    off = 0
    for i in range(len(net.labels)):
        pa = np.nonzero(net.G[:, i])[0]
        q = int(np.prod([net.r[p] for p in pa]))
        for j in (0, q - 1, q // 2):
            for b in range(net.r[i]):
                assert net.N[i][b, j] == flat[off + j * net.r[i] + b]
        off += net.r[i] * q
    assert off == len(flat)


def test_parent_configuration_is_mixed_radix_first_parent_fastest(uncor):
    net = uncor.initial
    rng = np.random.default_rng(3)
    i = uncor.var("\\dot \\psi")
    pa = net.parents[i]
    for _ in range(50):
        bins = np.array([rng.integers(0, r) for r in net.r])
        j, mult = 0, 1
        for p in pa:  # the obvious loop
            j += int(bins[p]) * mult
            mult *= int(net.r[p])
        assert net.config(i, bins) == j


@pytest.mark.parametrize("name,var", [("cor", "L"), ("cor", "A"), ("uncor", "G"), ("uncor", "A")])
def test_marginals_match_counts(name, var, request):
    """A root's marginal is its count row; a child of one root sums over the root's bins."""
    m = request.getfixturevalue(name)
    net = m.initial
    i = m.var(var)
    pa = net.parents[i]
    assert len(pa) <= 1 and all(len(net.parents[p]) == 0 for p in pa)
    if len(pa) == 0:
        p = net.N[i][:, 0] / net.N[i][:, 0].sum()
    else:
        root = net.N[pa[0]][:, 0] / net.N[pa[0]][:, 0].sum()
        p = sum(root[j] * net.probabilities(i, j) for j in range(len(root)))
    rng = np.random.default_rng(11)
    draws = np.array([m.sample_bins(rng)[i] for _ in range(3000)])
    assert _chi2_ok(np.bincount(draws, minlength=len(p)), p)


@pytest.mark.parametrize("name,var", [("cor", "v_1"), ("cor", "hmd"), ("uncor", "v"), ("uncor", "\\dot h")])
def test_conditional_tables_match_counts(name, var, request):
    """The most frequent parent configuration's sampled child bins follow its count column."""
    m = request.getfixturevalue(name)
    net = m.initial
    i = m.var(var)
    rng = np.random.default_rng(5)
    bins = m.sample_bins_batch(rng, 60000)
    cfg = bins[:, net.parents[i]] @ net.radix[i]
    j = np.bincount(cfg).argmax()
    child = bins[cfg == j, i]
    assert len(child) > 300
    assert _chi2_ok(np.bincount(child, minlength=net.r[i]), net.probabilities(i, int(j)))
    # the one-at-a-time sampler (the reference for the vectorised one) agrees on a root-to-leaf marginal
    one = np.array([m.sample_bins(rng)[i] for _ in range(1500)])
    table = np.array([np.bincount(one, minlength=net.r[i]), np.bincount(bins[:1500, i], minlength=net.r[i])])
    table = table[:, table.sum(axis=0) > 0]
    assert stats.chi2_contingency(table).pvalue > 1e-3


def test_transition_follows_its_table(uncor):
    m = uncor
    tn = m.transition
    rng = np.random.default_rng(8)
    bins0 = m.sample_bins(rng)
    vals0 = np.array([m.value(i, int(b), rng) for i, b in enumerate(bins0)])
    k_next, _k_now, i = next(d for d in m.dynamic if tn.labels[d[0]] == "\\dot \\psi(t+1)")
    tb = np.zeros(len(tn.labels), np.int64)
    tb[m.known[:, 0]] = bins0[m.known[:, 1]]
    out = []
    for _ in range(2000):
        b, v = bins0.copy(), vals0.copy()
        m.step_rates(b, v, rng)
        out.append(b[i])
    # psidot(t+1)'s parents are variables at t only in this model (checked), so its column is fixed
    assert all(tn.labels[p].endswith("(t+1)") is False for p in tn.parents[k_next])
    j = tn.config(k_next, tb)
    assert _chi2_ok(np.bincount(out, minlength=tn.r[k_next]), tn.probabilities(k_next, j))


def test_rate_held_when_its_bin_stays_and_not_resampled():
    m2 = load_model("uncor")
    m2.resample = np.zeros_like(m2.resample)
    rng = np.random.default_rng(1)
    bins = m2.sample_bins(rng)
    vals = np.array([m2.value(i, int(b), rng) for i, b in enumerate(bins)])
    for _ in range(100):
        b0, v0 = bins.copy(), vals.copy()
        m2.step_rates(bins, vals, rng)
        for _k, _kt, i in m2.dynamic:
            if bins[i] == b0[i]:
                assert vals[i] == v0[i]
            e = m2.edges[i]
            assert e[bins[i]] <= vals[i] <= e[bins[i] + 1] or vals[i] == 0.0


def test_fly_track_respects_limits_and_integrates():
    n = 30
    vdot = np.full(n, 3.0)
    hdot = np.full(n, 40.0)
    psidot = np.full(n, math.radians(3.0))
    pos, vel, psi, _ = fly_track(30.0, vdot, hdot, psidot, (10.0, 60.0))
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= 60.0 + 1e-9 and speed.min() >= 10.0 - 1e-9
    assert np.all(np.abs(vel[:, 2]) <= speed * math.sin(math.pi / 4) + 1e-9)
    assert psi[-1] == pytest.approx(math.radians(3.0) * n)
    assert -pos[-1, 2] == pytest.approx(np.sum(np.minimum(40.0, speed[:-1] * math.sin(math.pi / 4))), rel=1e-9)


@pytest.mark.parametrize("name", ["cor", "uncor"])
def test_encounters_meet_their_cpa_and_limits(name, request):
    m = request.getfixturevalue(name)
    for idx in range(25):
        e = sample_encounter(m, idx, 4, nmac_risk=True)
        tr = e.trajectory()
        p, v, _ = tr.state(e.t_cpa_s)
        own = np.array([e.own_speed_mps * e.t_cpa_s, 0.0, -e.own_alt_m])
        d = p - own
        u = v[:2] - np.array([e.own_speed_mps, 0.0])
        assert math.hypot(d[0], d[1]) == pytest.approx(abs(e.hmd_m), abs=1e-6)
        assert -d[2] == pytest.approx(e.vmd_m, abs=1e-6)
        assert abs(d[:2] @ u) < 1e-6 * max(1.0, np.linalg.norm(u))
        assert abs(e.hmd_m) <= 500 * FT + 1e-6 and abs(e.vmd_m) <= 100 * FT + 1e-6
        assert 50 * KT - 1e-9 <= e.own_speed_mps <= 115 * KT + 1e-9
        sp = np.linalg.norm(e.track_vel, axis=1)
        assert np.all(np.abs(e.track_vel[:, 2]) <= sp * math.sin(math.pi / 4) + 1e-9)
        assert np.all(sp >= 20 * KT - 1e-9)
        assert np.all(np.abs(np.degrees(e.track_turn)) <= 8.0 + 1e-9)
        assert 15.0 <= e.t_cpa_s <= 40.0
        scn = e.scenario()
        assert scn.own_alt_m == e.own_alt_m and scn.intruders[0].wingspan_m == e.wingspan_m


def test_seed_gives_the_same_encounter_in_any_order(cor):
    a = [sample_encounter(cor, i, 9) for i in (0, 1, 2, 3)]
    b = [sample_encounter(cor, i, 9) for i in (3, 2, 1, 0)][::-1]
    for x, y in zip(a, b):
        assert x.describe() == y.describe()
        assert np.array_equal(x.track_pos, y.track_pos)
    assert a[0].describe() != sample_encounter(cor, 0, 10).describe()
    assert encounter_rng(9, 2).random() == encounter_rng(9, 2).random()


def test_bad_model_file_names_the_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_model(tmp_path / "nope.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("# labels_initial\n\"a\"\n# G_initial\n0\n# r_initial\n2\n# N_initial\n1 2 3\n")
    with pytest.raises(InputError, match="bad.txt"):
        load_model(bad)


def _fly_track_reference(v0, vdot, hdot, psidot, v_lim, dt=1.0):
    """fly_track with NumPy arrays and np.clip, step by step as its docstring states it."""
    n = len(vdot)
    pos, vel, psi = np.zeros((n + 1, 3)), np.zeros((n + 1, 3)), np.zeros(n + 1)
    v = float(np.clip(v0, *v_lim))
    for k in range(n + 1):
        hd = float(np.clip(hdot[min(k, n - 1)], -v * math.sin(math.pi / 4), v * math.sin(math.pi / 4)))
        vh = math.sqrt(max(v * v - hd * hd, 0.0))
        vel[k] = (vh * math.cos(psi[k]), vh * math.sin(psi[k]), -hd)
        if k == n:
            break
        psi[k + 1] = psi[k] + psidot[k] * dt
        mid = 0.5 * (psi[k] + psi[k + 1])
        pos[k + 1] = pos[k] + dt * np.array([vh * math.cos(mid), vh * math.sin(mid), -hd])
        v = float(np.clip(v + vdot[k] * dt, *v_lim))
    return pos, vel, psi


def test_fly_track_is_the_array_integration_bit_for_bit():
    rng = np.random.default_rng(8)
    for _ in range(30):
        n = int(rng.integers(1, 50))
        args = (rng.uniform(5, 90), rng.normal(0, 3, n), rng.normal(0, 30, n), rng.normal(0, 0.1, n), (10.0, 80.0))
        got, want = fly_track(*args), _fly_track_reference(*args)
        for g, w in zip(got[:3], want):
            assert g.tolist() == w.tolist()


def test_network_draw_is_the_searchsorted_draw():
    m = load_model("cor")
    net = m.initial
    rng_a, rng_b = np.random.default_rng(2), np.random.default_rng(2)
    for _ in range(300):
        bins = m.sample_bins(np.random.default_rng(int(rng_a.integers(1 << 30))))
        rng_b.integers(1 << 30)
        for i in net.order:
            cdf = net.cdf[i][:, net.config(i, bins)]
            want = int(min(np.searchsorted(cdf, rng_b.random() * cdf[-1], side="right"), len(cdf) - 1))
            assert net.draw(i, bins, rng_a) == want
