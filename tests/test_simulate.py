"""The numba simulator against the plain-numpy reference, the exact GLS formula and invariants."""
import math

import numpy as np
import pytest

import reference
import sim
from sim import fast
from sim.kernels import kernel_table, run_direct

GAMMAS = [0.0, 0.5, 1.5, 2.2, 3.0, 9.0, 30.0]


def _assert_same_as_reference(real, ref):
    np.testing.assert_array_equal(real.avalanche_sizes, ref["sizes"][:-1])
    np.testing.assert_array_equal(real.avalanche_lifetimes, ref["lifetimes"][:-1])
    np.testing.assert_allclose(real.avalanche_stress, ref["stress"][:-1], rtol=1e-10, atol=0)
    assert real.final_avalanche_size == ref["sizes"][-1]
    assert real.sigma_c == pytest.approx(ref["stress"][-1], rel=1e-10, abs=0)
    np.testing.assert_array_equal(real.broken, ref["broken"])
    assert real.cluster_sizes.tolist() == reference.bfs_clusters(ref["broken"])


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("L", [4, 5, 8, 11, 15])
def test_matches_reference(L, gamma):
    for seed in range(3):
        th = sim.weibull_thresholds(L, 2.0, seed=1000 * L + seed)
        real = sim.simulate(L, gamma, thresholds=th)
        _assert_same_as_reference(real, reference.simulate(th, L, gamma))


@pytest.mark.parametrize("gamma", [0.0, 2.2, 9.0])
def test_matches_reference_uniform_thresholds_and_rho(gamma):
    # Another distribution and another Weibull shape through the same code.
    L = 9
    rng = np.random.default_rng(5)
    for th in (rng.random(L * L), sim.weibull_thresholds(L, 5.0, seed=3, sigma0=2.0)):
        _assert_same_as_reference(sim.simulate(L, gamma, thresholds=th),
                                  reference.simulate(th, L, gamma))


def test_ties_fail_in_the_same_step():
    # Equal thresholds: every fiber reaches its threshold at the first drive, one step.
    L = 6
    th = np.full(L * L, 0.75)
    real = sim.simulate(L, 1.0, thresholds=th)
    ref = reference.simulate(th, L, 1.0)
    assert ref["lifetimes"].tolist() == [1]
    _assert_same_as_reference(real, ref)
    assert real.sigma_c == 0.75 and real.n_avalanches == 0
    assert real.final_avalanche_size == L * L


@pytest.mark.parametrize("L", [2, 3, 16, 33, 64, 65, 129])
def test_gls_exact_formula(L):
    for seed in range(3 if L < 100 else 2):
        th = sim.weibull_thresholds(L, 2.0, seed=seed)
        real = sim.simulate(L, 0.0, thresholds=th)
        assert real.sigma_c == pytest.approx(reference.gls_sigma_c(th), rel=1e-10, abs=0)
        # GLS breaks fibers weakest first: the broken map is the sorted prefix.
        n = real.m1
        assert real.broken.sum() == n
        assert np.all(np.sort(th)[:n] == np.sort(th[real.broken.ravel()]))


@pytest.mark.parametrize("gamma", [0.0, 2.2, 9.0, 30.0])
def test_invariants(gamma):
    L = 33
    th = sim.weibull_thresholds(L, 2.0, seed=11)
    sizes, lifetimes, stress, order, start, load_err = run_direct(
        kernel_table(L, gamma), th, L, True, False)
    assert load_err < 1e-10                      # total load conserved inside avalanches
    assert np.all(np.diff(stress) > 0)           # F grows at every drive
    assert sizes.sum() == L * L                  # every fiber broken at the end
    assert sorted(order.tolist()) == list(range(L * L))
    assert np.all(lifetimes >= 1) and np.all(lifetimes <= sizes)
    np.testing.assert_array_equal(np.diff(start), sizes[:-1])


@pytest.mark.parametrize("gamma", [9.0, 30.0])
@pytest.mark.parametrize("L", [97, 101])
def test_intact_sums_against_compensated_variant(L, gamma):
    """Large gamma, where running-sum kernels lose the intact sum to cancellation."""
    for seed in range(2):
        th = sim.weibull_thresholds(L, 2.0, seed=seed)
        table = kernel_table(L, gamma)
        fast = run_direct(table, th, L, True, False)
        exact = run_direct(table, th, L, True, True)
        for a, b in zip(fast[:2], exact[:2]):      # sizes and lifetimes, catastrophic included
            np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(fast[2], exact[2], rtol=1e-12, atol=0)
        np.testing.assert_array_equal(fast[3], exact[3])
        assert fast[5] < 1e-10 and exact[5] < 1e-10
        assert 0.1 < fast[2][-1] < 0.5           # sigma_c sane, not a vanished load


def test_seed_reproducible_bit_for_bit():
    a = sim.simulate(17, 2.2, seed=7)
    b = sim.simulate(17, 2.2, seed=7)
    assert a.sigma_c == b.sigma_c
    for name in ("avalanche_sizes", "avalanche_lifetimes", "avalanche_stress",
                 "broken", "cluster_sizes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = sim.simulate(17, 2.2, seed=8)
    assert c.sigma_c != a.sigma_c
    seq = np.random.SeedSequence([2002, 17, 3])
    assert sim.simulate(9, 1.0, seed=seq).sigma_c == sim.simulate(
        9, 1.0, thresholds=sim.weibull_thresholds(9, 2.0, np.random.SeedSequence([2002, 17, 3]))
    ).sigma_c


def test_realization_fields():
    r = sim.simulate(21, 3.0, seed=1)
    assert r.broken.shape == (21, 21) and r.broken.dtype == bool
    for name in ("avalanche_sizes", "avalanche_lifetimes", "cluster_sizes"):
        assert getattr(r, name).dtype == np.int64
    assert r.avalanche_stress.dtype == np.float64
    assert np.all(np.diff(r.cluster_sizes) <= 0)
    assert r.m1 == r.broken.sum() == r.cluster_sizes.sum()
    assert r.m0 == len(r.cluster_sizes)
    assert r.m2 == int((r.cluster_sizes ** 2).sum())
    assert r.avalanche_sizes.sum() + r.final_avalanche_size == r.N
    assert r.avalanche_sizes.sum() == r.m1
    assert r.broken_fraction == r.m1 / 441
    assert r.sigma_c > r.avalanche_stress.max()


def test_weibull_thresholds_follow_spec():
    u = np.random.default_rng(3).random(25)
    # The C library's log1p (Python's math), not numpy's: that takes SVML's on AVX-512 CPUs.
    np.testing.assert_array_equal(sim.weibull_thresholds(5, 2.0, 3),
                                  np.array([math.sqrt(-math.log1p(-x)) for x in u.tolist()]))
    th = sim.weibull_thresholds(257, 2.0, seed=0, sigma0=1.5)
    # Mean of Weibull(rho=2, sigma0) is sigma0 * Gamma(1.5) = sigma0 * sqrt(pi)/2.
    assert th.mean() == pytest.approx(1.5 * np.sqrt(np.pi) / 2, rel=0.01)


@pytest.mark.parametrize("kwargs, match", [
    (dict(L=1, gamma=1.0), "L must be at least 2"),
    (dict(L=4.5, gamma=1.0), "L must be an integer"),
    (dict(L=8, gamma=-0.1), "gamma must be a finite number >= 0"),
    (dict(L=8, gamma=float("nan")), "gamma"),
    (dict(L=8, gamma=float("inf")), "gamma"),
    (dict(L=257, gamma=200.0), "too large for L = 257"),
    (dict(L=2, gamma=3000.0), "too large for L = 2"),
    (dict(L=8, gamma=1.0, rho=0.0), "rho must be"),
    (dict(L=8, gamma=1.0, rho=-2.0), "rho must be"),
    (dict(L=8, gamma=1.0, sigma0=0.0), "sigma0 must be"),
    (dict(L=8, gamma=1.0, thresholds=np.ones(63)), "thresholds must hold N = L\\*L = 64"),
    (dict(L=8, gamma=1.0, thresholds=np.r_[np.ones(63), np.nan]), "finite; site 63"),
    (dict(L=8, gamma=1.0, thresholds=np.r_[np.ones(63), np.inf]), "finite; site 63"),
    (dict(L=8, gamma=1.0, thresholds=np.r_[-1.0, np.ones(63)]), ">= 0; site 0"),
    (dict(L=8, gamma=1.0, seed=1, thresholds=np.ones(64)), "either seed or thresholds"),
    (dict(L=8, gamma=1.0, thresholds=np.r_[np.ones(63), 1e101]), "<= 1e\\+100 .*; site 63"),
    (dict(L=8, gamma=1.0, rho=0.001), "rho = 0.001 .* use rho >= 0.0157"),
    (dict(L=8, gamma=1.0, sigma0=1e308), "sigma0 must be between"),
    (dict(L=8, gamma=1.0, sigma0=1e-300), "sigma0 must be between"),
    (dict(L=16386, gamma=1.0), "at most 16385"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.simulate(**kwargs)


@pytest.mark.parametrize("method", ["direct", "fast"])
@pytest.mark.parametrize("gamma", [0.0, 2.2, 9.0])
def test_extreme_accepted_parameters(gamma, method):
    """The widest Weibull laws and the largest thresholds accepted still follow SPEC.

    (Without ``check``: a transfer below one ulp of its receiver's threshold is absorbed by
    the margin, as by the reference's load, so the sequence is exact; but across 100 decades
    of thresholds the sum of such absorbed bits moves the load-conservation diagnostic.)
    """
    L = 7
    rho_min = float(np.log10(53 * np.log(2)) / 100) * 1.001
    cases = [sim.weibull_thresholds(L, rho_min, seed=3),        # thresholds up to ~1e100
             sim.weibull_thresholds(L, 2.0, seed=4, sigma0=1e-100),
             np.r_[np.full(L * L - 1, 0.5), 1e100]]
    for th in cases:
        assert np.all(np.isfinite(th)) and th.max() <= 1e100
        real = sim.simulate(L, gamma, thresholds=th, method=method)
        _assert_same_as_reference(real, reference.simulate(th, L, gamma))


def test_thresholds_as_map():
    th = sim.weibull_thresholds(6, 2.0, seed=4)
    a = sim.simulate(6, 2.2, thresholds=th)
    b = sim.simulate(6, 2.2, thresholds=th.reshape(6, 6))
    assert a.sigma_c == b.sigma_c


# ---- the certain catastrophe: both methods stop where the rest can only break every fiber


def _run(method, th, L, gamma, stop):
    """(sizes, lifetimes, stress, order, start, fibers left unsimulated or None)."""
    if method == "direct":
        return run_direct(kernel_table(L, gamma), th, L, False, False, stop) + (None,)
    R, B, pmax = fast.default_params(L, gamma)
    kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = fast.fast_tables(L, gamma, R, B)
    out = fast.run_fast(th, L, kernel_table(L, gamma), kfar, kf_hat, kmin, ndy, ndx, nw, R, B,
                        T, pmax, far_scale, False, stop_when_certain=stop)
    return out[:5] + (out[6][5],)


@pytest.mark.parametrize("method", ["direct", "fast"])
@pytest.mark.parametrize("gamma", [0.0, 1.0, 2.2, 9.0])
def test_the_stop_when_certain_changes_nothing_reported(method, gamma):
    """Stopped where the catastrophic avalanche is certain, a run reports what it reports run
    to the last fiber, bit for bit: every avalanche's size (the catastrophic one's too), every
    drive's stress, every lifetime but the catastrophic one's, the failure order up to its
    start; the rest of ``order`` is the fibers left, in site order."""
    L = 17
    shorter = 0
    for seed in range(4):
        for dist in ("weibull", "uniform"):
            th = sim.draw_thresholds(L, seed, sim.Disorder(dist, 2.0, 1.0, 0.0, 1.0))
            full = _run(method, th, L, gamma, False)
            cut = _run(method, th, L, gamma, True)
            for a, b in ((full[0], cut[0]), (full[2], cut[2]), (full[4], cut[4]),
                         (full[1][:-1], cut[1][:-1])):
                np.testing.assert_array_equal(a, b)
            n = int(full[4][-1])
            np.testing.assert_array_equal(full[3][:n], cut[3][:n])
            assert sorted(cut[3].tolist()) == list(range(L * L))
            assert 1 <= cut[1][-1] <= full[1][-1]
            shorter += cut[1][-1] < full[1][-1]
            if method == "fast":
                assert full[5] == 0
                left = cut[5]
                assert 0 < left < full[0][-1]            # it stopped, inside the avalanche
                assert np.all(np.diff(cut[3][L * L - left:]) > 0)   # the rest, in site order
                # when it stopped, the load F exceeded the thresholds of the fibers left
                F = cut[2][-1] * L * L
                assert F > th[cut[3][L * L - left:]].sum()
    assert shorter >= 4


@pytest.mark.parametrize("method", ["direct", "fast"])
@pytest.mark.parametrize("eps", [0.005, 1e-7])
def test_an_avalanche_that_stops_just_short_of_certain_runs_on(method, eps):
    """Global load sharing on 9 fibers: one of threshold w, eight of threshold 1. The first
    drive breaks the weak one; the others then carry 9w/8 = 1 - eps, under their thresholds,
    and the avalanche stops, although F = 9w is only a fraction eps/(1 - eps) short of the
    thresholds left (8). A stop any less careful than that (F over 99.5 % of the thresholds,
    or over 1 - 1e-7 of them) takes it for the catastrophic one; the right answer is two
    avalanches, the second at F = 8 breaking all eight."""
    w = 8.0 / 9.0 * (1.0 - eps)
    th = np.r_[w, np.ones(8)]
    real = sim.simulate(3, 0.0, thresholds=th, method=method)
    assert real.n_avalanches == 1 and real.avalanche_sizes.tolist() == [1]
    assert real.sigma_c == pytest.approx(8.0 / 9.0, rel=1e-12)
    assert real.final_avalanche_size == 8
    ref = reference.simulate(th, 3, 0.0)
    _assert_same_as_reference(real, ref)
    # and where F does exceed them, the first avalanche is the catastrophic one
    th[0] = 8.0 / 9.0 * (1.0 + 1e-6)
    real = sim.simulate(3, 0.0, thresholds=th, method=method)
    assert real.n_avalanches == 0 and real.final_avalanche_size == 9
    assert real.sigma_c == pytest.approx(th[0], rel=1e-12)
