"""Threshold distributions (SPEC): Weibull of any shape and scale, and uniform on [low, high).

The simulator against the plain-numpy reference and the exact GLS formula for each; the draw
by inverse transform from the same uniform numbers; refusals; the GLS limits and Hemmer and
Hansen's burst distribution; campaigns over a distribution and with a count per L.
"""
import math
import pathlib

import h5py
import numpy as np
import pytest
from scipy.integrate import quad, simpson
from scipy.special import gammaln

import reference
import sim
from campaign.spec import SpecError, load_spec, parse_spec
from campaign.tasks import spec_grid
from conftest import results_by_task, run_campaign_cli, write_spec
from sim.disorder import Disorder, gls_burst_distribution

DISORDERS = [Disorder("weibull", 2.0, 1.0), Disorder("weibull", 1.0, 1.0),
             Disorder("weibull", 5.0, 2.5), Disorder("uniform", low=0.0, high=1.0),
             Disorder("uniform", low=0.3, high=2.0)]
IDS = ["weibull2", "weibull1", "weibull5-2.5", "uniform01", "uniform0.3-2"]


def _kwargs(d):
    return dict(distribution=d.distribution, rho=d.rho, sigma0=d.sigma0, low=d.low, high=d.high)


def _c_power(x, e):
    """x ** e by the C library (Python's math), with the exact shortcuts of numpy's power."""
    if e == 0.5:
        return math.sqrt(x)
    if e == 2.0:
        return x * x
    if e == -1.0:
        return 1.0 / x
    return math.pow(x, e)


@pytest.mark.parametrize("d", DISORDERS, ids=IDS)
def test_draw_is_the_inverse_transform_of_the_same_u(d):
    """By the C library's log1p and pow, value by value: the same on every CPU (numpy's own
    log1p and power take SVML's on CPUs with AVX-512, which differs in the last bit)."""
    u = np.random.default_rng(7).random(81)
    th = sim.draw_thresholds(9, 7, d)
    if d.distribution == "weibull":
        want = [d.sigma0 * _c_power(-math.log1p(-x), 1.0 / d.rho) for x in u.tolist()]
        np.testing.assert_array_equal(th, np.array(want))
    else:
        np.testing.assert_array_equal(th, d.low + (d.high - d.low) * u)
    # simulate(seed=...) draws exactly these
    real = sim.simulate(9, 2.2, seed=7, **_kwargs(d))
    ref = sim.simulate(9, 2.2, thresholds=th)
    assert real.sigma_c == ref.sigma_c
    np.testing.assert_array_equal(real.avalanche_sizes, ref.avalanche_sizes)
    assert real.disorder == d and real.summary()["distribution"] == d.distribution


@pytest.mark.parametrize("rho", [2.0, 1.0, 5.0, 0.5, 1.5])
def test_thresholds_come_from_the_c_library_on_every_cpu(rho):
    """Many values at once, each as the C library computes it."""
    u = np.random.default_rng(11).random(20000)
    th = Disorder("weibull", rho, 1.0).from_uniform(u)
    want = [_c_power(-math.log1p(-x), 1.0 / rho) for x in u.tolist()]
    np.testing.assert_array_equal(th, np.array(want))


@pytest.mark.parametrize("gamma", [0.0, 0.5, 1.0, 2.0, 2.2, 3.0, 9.0])
def test_the_kernel_comes_from_the_c_library_on_every_cpu(gamma):
    from sim.kernels import distance_grid, kernel_table
    L = 65
    k = kernel_table(L, gamma)
    want = [_c_power(x, -gamma) if x > 0 else 0.0 for x in distance_grid(L).ravel().tolist()]
    np.testing.assert_array_equal(k[:, :L].ravel(), np.array(want))
    np.testing.assert_array_equal(k[:, L:], k[:, :L])


def test_realizations_are_coupled_across_distributions():
    """Realization r of size L uses the same u for every law: the threshold ranks agree, so
    at gamma = 0 the fibers break in the same order whatever the distribution."""
    L, seed = 17, 11
    ranks = [np.argsort(sim.draw_thresholds(L, seed, d), kind="stable") for d in DISORDERS]
    for r in ranks[1:]:
        np.testing.assert_array_equal(r, ranks[0])


@pytest.mark.parametrize("d", DISORDERS, ids=IDS)
@pytest.mark.parametrize("gamma", [0.0, 1.5, 2.2, 9.0])
def test_matches_reference(d, gamma):
    for L in (5, 8, 11):
        for seed in range(2):
            th = sim.draw_thresholds(L, 100 * L + seed, d)
            real = sim.simulate(L, gamma, seed=100 * L + seed, **_kwargs(d))
            ref = reference.simulate(th, L, gamma)
            np.testing.assert_array_equal(real.avalanche_sizes, ref["sizes"][:-1])
            np.testing.assert_array_equal(real.avalanche_lifetimes, ref["lifetimes"][:-1])
            np.testing.assert_allclose(real.avalanche_stress, ref["stress"][:-1], rtol=1e-10)
            assert real.sigma_c == pytest.approx(ref["stress"][-1], rel=1e-10, abs=0)
            np.testing.assert_array_equal(real.broken, ref["broken"])


@pytest.mark.parametrize("method", ["direct", "fast"])
@pytest.mark.parametrize("d", DISORDERS, ids=IDS)
def test_gls_exact_formula(d, method):
    for L in (16, 65):
        th = sim.draw_thresholds(L, L, d)
        real = sim.simulate(L, 0.0, seed=L, method=method, **_kwargs(d))
        assert real.sigma_c == pytest.approx(reference.gls_sigma_c(th), rel=1e-10, abs=0)


@pytest.mark.parametrize("d", DISORDERS, ids=IDS)
def test_gls_limits(d):
    """max_x x (1 - P(x)) in closed form, and the exact finite-N formula approaching it."""
    if d.distribution == "weibull":
        want = d.sigma0 * (d.rho * math.e) ** (-1.0 / d.rho)
        assert d.gls_broken_fraction() == pytest.approx(1 - math.exp(-1 / d.rho), rel=1e-12)
    else:
        # x (high - x) / (high - low) is largest at high/2, or at low when high/2 < low
        want = (d.high ** 2 / (4 * (d.high - d.low)) if d.high / 2 >= d.low else d.low)
        assert d.gls_broken_fraction() == pytest.approx(
            (d.critical_load() - d.low) / (d.high - d.low), rel=1e-12)
    assert d.gls_strength() == pytest.approx(want, rel=1e-12)
    x = np.linspace(*d.support, 200001)
    assert d.gls_strength() == pytest.approx(np.max(x * (1 - d.cdf(x))), rel=1e-6)
    th = sim.draw_thresholds(1000, 1, d)                        # N = 10^6
    assert reference.gls_sigma_c(th) == pytest.approx(want, rel=3e-3)


def test_uniform_gls_is_a_quarter():
    assert Disorder("uniform").gls_strength() == 0.25
    assert Disorder("uniform", low=0.0, high=4.0).gls_strength() == 1.0
    assert Disorder("uniform", low=0.6, high=1.0).gls_strength() == 0.6   # x_c = low


@pytest.mark.parametrize("d", DISORDERS, ids=IDS)
def test_pdf_is_the_derivative_of_the_cdf(d):
    lo, hi = d.support
    x = np.linspace(lo + 1e-3, min(hi - 1e-3, lo + 3 * (d.critical_load() - lo) + 1e-3), 50)
    h = 1e-6
    np.testing.assert_allclose(d.pdf(x), (d.cdf(x + h) - d.cdf(x - h)) / (2 * h),
                               rtol=1e-5, atol=1e-9)
    assert quad(lambda t: float(d.pdf(t)), lo, hi, limit=200)[0] == pytest.approx(1, abs=1e-6)


BURST_LAWS = DISORDERS + [Disorder("weibull", 0.5, 1.0)]
BURST_IDS = IDS + ["weibull0.5"]


def _burst_by_quad(d, s):
    """D(s)/N straight from its definition in x, by adaptive quadrature (independent of the
    library's change of variables)."""
    def a(x):
        return x * float(d.pdf(x)) / (1 - float(d.cdf(x)))

    def integrand(x):
        ax = a(x)
        return float(d.pdf(x)) * (1 - ax) * ax ** (s - 1) * math.exp(-s * ax)

    pre = math.exp((s - 1) * math.log(s) - math.lgamma(s + 1))
    lo, xc = max(d.support[0], 1e-300), d.critical_load()
    return pre * quad(integrand, lo, xc, limit=500, epsabs=0, epsrel=1e-12,
                      points=[0.9 * xc, 0.99 * xc])[0]


@pytest.mark.parametrize("d", BURST_LAWS, ids=BURST_IDS)
def test_burst_distribution_against_its_definition(d):
    s = [1, 2, 3, 7, 30, 200]
    np.testing.assert_allclose(gls_burst_distribution(d, s), [_burst_by_quad(d, k) for k in s],
                               rtol=1e-6)


def _burst_by_simpson(d, s, n_points=20001):
    """D(s)/N by scipy's Simpson rule over every point of the library's grid, each s on its
    own: what the library computes, without its window or its weights."""
    if d.distribution == "weibull":
        t = np.linspace(0.0, 1.0 / d.rho, n_points)
        grid, weight, a = t, np.exp(-t), d.rho * t
    else:
        grid = np.linspace(d.low, d.critical_load(), n_points)
        weight = d.pdf(grid)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.clip(grid * weight / (1.0 - d.cdf(grid)), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # the exponent summed in the library's order: its terms, about s log s each, cancel,
        # and a change of order moves its last bits by s log s ulp (1e-12 at s = 4321)
        power = np.exp((s - 1) * np.log(s) - gammaln(s + 1) + (s - 1) * np.log(a) - s * a)
        if s == 1:
            power = np.exp(-a)
        return simpson(np.nan_to_num(weight * (1.0 - a) * power), x=grid)


@pytest.mark.parametrize("d", BURST_LAWS, ids=BURST_IDS)
def test_burst_distribution_is_simpson_s_rule_over_the_whole_grid(d):
    """The window near a = 1 and the weights summed once lose nothing: the same values as
    scipy's simpson over all 20001 points, to rounding, from s = 1 to 5e10 (there the peak of
    a^(s-1) e^(-s a), at a = 1 where the term is 0, is narrower than a step of the grid)."""
    s = np.array([1, 2, 3, 7, 30, 151, 1000, 4321, 20000, 40000, 10 ** 6, 5 * 10 ** 10])
    np.testing.assert_allclose(gls_burst_distribution(d, s), [_burst_by_simpson(d, k) for k in s],
                               rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="n_points must be odd"):
        gls_burst_distribution(d, [1], n_points=20000)


@pytest.mark.parametrize("d", BURST_LAWS, ids=BURST_IDS)
def test_burst_distribution_counts_and_tail(d):
    """Summed over s, the Borel law of each burst is 1: the bursts per fiber are the integral
    of p (1 - a) up to x_c; summed with weight s they are the fibers broken, P(x_c); and D(s)
    falls like s^-5/2."""
    s = np.arange(1, 20001)
    D = gls_burst_distribution(d, s)
    lo = max(d.support[0], 1e-300)
    xc = d.critical_load()

    def starts(x):
        a = x * d.pdf(x) / (1 - d.cdf(x))
        return float(d.pdf(x) * (1 - a))

    total = quad(starts, lo, xc, limit=400, points=[xc * 0.999])[0]
    tail = D[-1] * s[-1] / 1.5                      # integral of the s^-5/2 tail past s_max
    assert D.sum() + tail == pytest.approx(total, rel=2e-3)
    broken = np.sum(s * D) + D[-1] * s[-1] ** 2 / 0.5     # and of s x s^-5/2
    assert broken == pytest.approx(d.gls_broken_fraction(), rel=5e-3)
    slope = np.log(D[10000 - 1] / D[2500 - 1]) / np.log(4)
    assert slope == pytest.approx(-2.5, abs=0.02)


def test_burst_distribution_uniform_closed_form():
    """Uniform [0, 1): a = x/(1-x); the bursts per fiber are 1 - ln 2, and D(1)/N by hand."""
    d = Disorder("uniform")
    D1 = gls_burst_distribution(d, [1])[0]
    want = quad(lambda x: (1 - x / (1 - x)) * math.exp(-x / (1 - x)), 0, 0.5)[0]
    assert D1 == pytest.approx(want, rel=1e-8)
    s = np.arange(1, 40001)
    D = gls_burst_distribution(d, s)
    assert D.sum() + D[-1] * s[-1] / 1.5 == pytest.approx(1 - math.log(2), rel=1e-3)


@pytest.mark.parametrize("d", [Disorder("uniform"), Disorder("weibull", 2.0)],
                         ids=["uniform01", "weibull2"])
def test_burst_distribution_matches_simulation(d):
    """gamma = 0 avalanches of 40 realizations at L = 129 against D(s)/N: within their
    Poisson errors for s = 1 .. 8 (the finite-size tail is not tested here)."""
    counts = np.zeros(9)
    n = 0
    for seed in range(40):
        r = sim.simulate(129, 0.0, seed=seed, **_kwargs(d))
        counts += np.bincount(r.avalanche_sizes, minlength=9)[:9]
        n += r.N
    s = np.arange(1, 9)
    want = gls_burst_distribution(d, s) * n
    z = (counts[1:] - want) / np.sqrt(want)
    assert np.all(np.abs(z) < 4), z
    # and another law's is rejected by the same counts
    other = gls_burst_distribution(Disorder("weibull", 5.0), s) * n
    assert np.max(np.abs((counts[1:] - other) / np.sqrt(other))) > 10


def test_weibull_pdf_at_zero():
    assert Disorder("weibull", 0.5).pdf(0.0) == np.inf
    assert Disorder("weibull", 1.0, 2.0).pdf(0.0) == 0.5
    assert Disorder("weibull", 2.0).pdf(0.0) == 0.0
    assert Disorder("weibull", 2.0).pdf(-1.0) == 0.0


def test_fbm_sim_refuses_the_other_distributions_parameters():
    import subprocess
    import sys
    for args, words in ((["--low", "0.5"], "--low is a parameter of the uniform"),
                        (["--distribution", "uniform", "--rho", "3"],
                         "--rho is a parameter of the weibull"),
                        (["--distribution", "uniform", "--low", "2", "--high", "1"],
                         "high must be > low")):
        p = subprocess.run([sys.executable, "-m", "sim", "--L", "9", "--gamma", "1", *args],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and words in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "sim", "--L", "9", "--gamma", "1", "--seed", "3",
                        "--distribution", "uniform", "--high", "2", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    import json
    out = json.loads(p.stdout)
    assert (out["distribution"], out["low"], out["high"]) == ("uniform", 0.0, 2.0)
    assert out["sigma_c"] == sim.simulate(9, 1.0, seed=3, distribution="uniform",
                                          high=2.0).sigma_c


# -- refusals ----------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    (dict(distribution="uniform", low=-0.1), "low must be >= 0"),
    (dict(distribution="uniform", low=1.0, high=1.0), "high must be > low"),
    (dict(distribution="uniform", high=1e300), "high must be <= 1e"),
    (dict(distribution="uniform", high=float("inf")), "high must be a finite number"),
    (dict(distribution="uniform", low=float("nan")), "low must be a finite number"),
    (dict(distribution="gauss"), "distribution must be one of weibull, uniform"),
    (dict(rho=0.001), "use rho >="),
    (dict(sigma0=1e308), "sigma0 must be between"),
])
def test_bad_parameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.simulate(5, 1.0, seed=1, **kwargs)


@pytest.mark.parametrize("model, line_key, match", [
    ("{distribution: uniform, low: 0.5, high: 0.2}", "model.high", "must be > low"),
    ("{distribution: uniform, low: -1}", "model.low", "must be >= 0"),
    ("{distribution: uniform, rho: 2}", "model.rho", "parameter of distribution weibull"),
    ("{distribution: weibull, high: 2}", "model.high", "parameter of distribution uniform"),
    ("{low: 0.1}", "model.low", "parameter of distribution uniform"),
    ("{distribution: normal}", "model.distribution", "expected one of weibull, uniform"),
    ("{distribution: uniform, high: 1e200}", "model.high", "must be <= 1e+100"),
])
def test_spec_refuses_bad_models_naming_key_and_line(model, line_key, match):
    text = (f"name: a\noutput: a.h5\nseed: 1\nmodel: {model}\n"
            "grid: {gamma: [1], L: [5], realizations: 1}\n")
    with pytest.raises(SpecError) as exc:
        parse_spec(text, "s.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"s.yaml:4: {line_key}: ") and match in msg, msg


def test_meaning_of_weibull_is_unchanged_and_uniform_has_its_own():
    w = parse_spec("name: a\noutput: a.h5\nseed: 1\ngrid: {gamma: [1], L: [5], realizations: 1}")
    assert list(w.meaning()) == ["seed", "rho", "sigma0", "distribution", "maps", "stress"]
    u = parse_spec("name: a\noutput: a.h5\nseed: 1\nmodel: {distribution: uniform, high: 2}\n"
                   "grid: {gamma: [1], L: [5], realizations: 1}")
    assert u.meaning() == {"seed": 1, "low": 0.0, "high": 2.0, "distribution": "uniform",
                           "maps": 0, "stress": True}


# -- campaigns ---------------------------------------------------------------------------------

UNIFORM = "{distribution: uniform, low: 0.0, high: 1.0}"


def test_uniform_campaign_runs_matches_fbm_sim_and_refuses_another_model(tmp_path):
    spec = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[9]", realizations=2,
                      model=UNIFORM)
    out = str(tmp_path / "t.h5")
    run_campaign_cli("run", spec, ranks=3, check=0)
    run_campaign_cli("verify", out, check=0)
    with h5py.File(out, "r") as f:
        assert f.attrs["distribution"] == "uniform" and f.attrs["high"] == 1.0
        assert "rho" not in f.attrs
        table = f["tasks"][:]
    from campaign.store import DONE
    for row in table[table["status"] == DONE]:
        real = sim.simulate(int(row["L"]), float(row["gamma"]), seed=int(row["seed"]),
                            distribution="uniform")
        assert row["sigma_c"] == real.sigma_c
    assert "uniform [0, 1)" in run_campaign_cli("plan", spec, check=0).stdout
    for other in ("{distribution: uniform, low: 0.0, high: 2.0}",
                  "{distribution: weibull, rho: 2.0}"):
        spec2 = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[9]", realizations=2,
                           model=other)
        p = run_campaign_cli("run", spec2, check=2)
        assert "made with other settings" in p.stderr
    run_campaign_cli("verify", out, check=0)                  # nothing damaged


def test_realizations_per_L(tmp_path):
    per_L = write_spec(str(tmp_path), name="a", gamma="[0.0, 2.2]", L="[9, 17]",
                       realizations="{9: 4, 17: 2}")
    spec = load_spec(per_L)
    assert spec.realizations == 4 and spec.realizations_by_L == (4, 2)
    grid = spec_grid(spec)
    assert len(grid["id"]) == 2 * 4 + 2 * 2
    assert sorted(set(zip(grid["L"].tolist(), grid["realization"].tolist()))) == [
        (9, 0), (9, 1), (9, 2), (9, 3), (17, 0), (17, 1)]
    assert "4 at L = 9, 2 at L = 17" in run_campaign_cli("plan", per_L, check=0).stdout
    run_campaign_cli("run", per_L, ranks=3, check=0)
    run_campaign_cli("verify", str(tmp_path / "a.h5"), check=0)
    # the tasks they share are the same results as a campaign with one count for all
    full = write_spec(str(tmp_path), name="b", gamma="[0.0, 2.2]", L="[9, 17]", realizations=4)
    run_campaign_cli("run", full, check=0)
    a, b = results_by_task(str(tmp_path / "a.h5")), results_by_task(str(tmp_path / "b.h5"))
    assert len(a) == 12 and len(b) == 16
    for task, (row, arrays) in a.items():
        want_row, want_arrays = b[task]
        assert row == want_row
        for name in arrays:
            np.testing.assert_array_equal(arrays[name], want_arrays[name])
    # growing a count extends the campaign
    path = pathlib.Path(per_L)
    path.write_text(path.read_text().replace("{9: 4, 17: 2}", "{9: 4, 17: 4}"))
    run_campaign_cli("run", per_L, check=0)
    assert len(results_by_task(str(tmp_path / "a.h5"))) == 16


@pytest.mark.parametrize("realizations, match", [
    ("{9: 2}", "no count for L = 17"),
    ("{9: 2, 17: 2, 33: 1}", "L = 33 is not in grid.L"),
    ("{9: 2, 17: 0}", "grid.realizations.17: must be >= 1"),
])
def test_realizations_per_L_refusals(tmp_path, realizations, match):
    path = write_spec(str(tmp_path), L="[9, 17]", realizations=realizations, maps=0)
    with pytest.raises(SpecError, match=match):
        load_spec(path)


def test_the_value_by_value_path_where_numba_uses_svml_gives_the_same_bits(monkeypatch):
    """With Intel's icc_rt, numba would vectorise the loops with SVML: they then run through
    Python's math, the same C library, and must give the same values, shapes and scalars."""
    import numba
    from sim import libm
    u = np.random.default_rng(5).random((30, 7))
    r = np.random.default_rng(6).random(500) * 90.0 + 1.0
    compiled = [libm.weibull_from_uniform(u, 1.3, rho) for rho in (2.0, 0.5, 3.0)]
    compiled += [libm.power(r, -g) for g in (0.0, 0.5, 1.0, 2.0, 2.2, 9.0)]
    monkeypatch.setattr(numba.config, "USING_SVML", True)
    by_value = [libm.weibull_from_uniform(u, 1.3, rho) for rho in (2.0, 0.5, 3.0)]
    by_value += [libm.power(r, -g) for g in (0.0, 0.5, 1.0, 2.0, 2.2, 9.0)]
    for a, b in zip(compiled, by_value):
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    for svml in (True, False):
        monkeypatch.setattr(numba.config, "USING_SVML", svml)
        assert libm.power(4.0, 0.5) == 2.0 and isinstance(libm.power(4.0, 0.5), float)
        for g in (1.0, 2.2):                  # the kernel at distance 0
            assert libm.power(np.zeros(2), -g).tolist() == [math.inf, math.inf]
