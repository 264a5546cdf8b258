"""Estimators on synthetic data with known answers, and the loaders on a real campaign file."""
import math

import numpy as np
import pandas as pd
import pytest
from scipy.special import zeta

import analysis
from analysis.fss import avalanche_scale, collapse, log_binned, peak_scale, quality


def sample_discrete_powerlaw(tau, s_min, n, rng, s_max=10**6):
    s = np.arange(s_min, s_max, dtype=float)
    cdf = 1.0 - zeta(tau, s + 1) / zeta(tau, s_min)
    u = rng.random(n)
    return (s_min + np.searchsorted(cdf, u)).astype(np.int64)


def as_histogram(samples):
    return np.unique(samples, return_counts=True)


@pytest.mark.parametrize("tau", [1.5, 2.5, 3.2])
def test_tau_mle_recovers_known_exponent(tau):
    rng = np.random.default_rng(int(tau * 10))
    v, c = as_histogram(sample_discrete_powerlaw(tau, 1, 20000, rng))
    fit = analysis.fit_powerlaw(v, c, s_min=1, n_boot=50, seed=1)
    assert fit.s_min == 1 and fit.n_tail == 20000
    assert abs(fit.tau - tau) < 3 * fit.tau_err
    assert 0.002 < fit.tau_err < 0.05
    assert fit.ks < 0.02


def test_tau_mle_is_not_the_biased_continuous_approximation():
    # At s_min = 1 the continuous formula 1 + n / sum ln(s / (s_min - 1/2)) is off by ~0.1;
    # the exact discrete likelihood is not.
    rng = np.random.default_rng(7)
    s = sample_discrete_powerlaw(2.5, 1, 50000, rng)
    approx = 1 + len(s) / np.sum(np.log(s / 0.5))
    v, c = as_histogram(s)
    exact = analysis.tau_mle(v, c, 1)
    assert abs(exact - 2.5) < 0.02 and abs(approx - 2.5) > 0.05


def test_csn_lower_cutoff_skips_a_contaminated_head():
    rng = np.random.default_rng(3)
    tail = sample_discrete_powerlaw(2.5, 6, 20000, rng)
    head = rng.integers(1, 6, 20000)            # a flat head below s = 6
    v, c = as_histogram(np.concatenate([head, tail]))
    fit = analysis.fit_powerlaw(v, c, n_boot=20, seed=2)
    assert fit.s_min == 6
    assert abs(fit.tau - 2.5) < 3 * fit.tau_err + 0.01


def test_fit_powerlaw_refuses_too_little_data():
    with pytest.raises(ValueError, match="too few events"):
        analysis.fit_powerlaw([1, 2], [3, 4])


def test_sigma_lnN_fit_recovers_line():
    rng = np.random.default_rng(0)
    rows = []
    for gamma, (s_inf, alpha) in {0.0: (0.43, 0.0), 9.0: (0.05, 2.0)}.items():
        for L in (33, 65, 129, 257):
            N = L * L
            err = 0.002
            rows.append({"gamma": gamma, "L": L, "N": N,
                         "sigma_c": s_inf + alpha / math.log(N) + rng.normal(0, err),
                         "sigma_c_err": err})
    fit = analysis.fit_sigma_lnN(pd.DataFrame(rows)).set_index("gamma")
    for gamma, (s_inf, alpha) in {0.0: (0.43, 0.0), 9.0: (0.05, 2.0)}.items():
        assert abs(fit.loc[gamma, "alpha"] - alpha) < 4 * fit.loc[gamma, "alpha_err"]
        assert abs(fit.loc[gamma, "sigma_inf"] - s_inf) < 4 * fit.loc[gamma, "sigma_inf_err"]
    # The LLS form through zero recovers alpha when sigma_inf = 0.
    rows = [{"gamma": 9.0, "L": L, "N": L * L, "sigma_c": 2.0 / math.log(L * L),
             "sigma_c_err": 0.001} for L in (33, 65, 129)]
    lls = analysis.fit_sigma_lnN(pd.DataFrame(rows)).iloc[0]
    assert lls["alpha_lls"] == pytest.approx(2.0, rel=1e-9) and lls["alpha_lls_err"] > 0
    assert analysis.gls_strength(2.0) == pytest.approx(0.42888, abs=1e-5)


def synthetic_moments(gamma_star, Ls, gammas, n_real, rng, width=0.5, noise=0.05):
    rows = []
    for L in Ls:
        for r in range(n_real):
            for g in gammas:
                m1 = 1000.0
                ratio = 10 + 20 * np.exp(-((g - gamma_star) / width) ** 2)
                m2 = m1 * ratio * (1 + rng.normal(0, noise))
                rows.append({"gamma": g, "L": L, "realization": r, "m0": 10, "m1": m1,
                             "m2": m2, "largest_cluster": 5})
    return pd.DataFrame(rows)


def test_peak_position_recovers_gamma_star():
    rng = np.random.default_rng(4)
    gammas = np.round(np.arange(1.6, 2.81, 0.1), 10)
    df = synthetic_moments(2.23, [33, 65], gammas, 30, rng)
    fits = analysis.peak_position(df, n_boot=200, seed=1)
    assert [f.L for f in fits] == [33, 65, "pooled"]
    for f in fits:
        assert f.low <= 2.23 <= f.high
        assert abs(f.gamma_star - 2.23) < 0.05 and 0 < f.err < 0.05


def test_summary_takes_ratio_of_averaged_moments():
    df = pd.DataFrame({"gamma": [1.0, 1.0], "L": [5, 5], "sigma_c": [0.4, 0.5],
                       "broken_fraction": [0.3, 0.5], "m0": [2, 4], "m1": [4, 10],
                       "m2": [10, 60], "largest_cluster": [3, 6], "n_avalanches": [3, 5]})
    s = analysis.summary(df, n_boot=200).iloc[0]
    assert s["n"] == 2 and s["sigma_c"] == pytest.approx(0.45)
    assert s["sigma_c_err"] == pytest.approx(np.std([0.4, 0.5], ddof=1) / np.sqrt(2))
    assert s["m2_over_m1"] == pytest.approx(35 / 7)      # <m2>/<m1>, not <m2/m1> = 4.25
    assert s["m2_over_m1_err"] > 0
    x = analysis.summary(df, exclude_largest=True, n_boot=10).iloc[0]
    assert x["m1"] == pytest.approx((1 + 4) / 2) and x["m2"] == pytest.approx((1 + 24) / 2)
    assert x["m0"] == pytest.approx(2.0)


def test_avalanche_collapse_recovers_exponents():
    # D(s; L) = s^-tau exp(-s / L^Dexp): a collapse with beta = tau * Dexp.
    tau, dexp = 2.5, 1.3
    curves = []
    rng = np.random.default_rng(5)
    for L in (33, 65, 129, 257):
        s = np.unique(np.floor(np.logspace(0, np.log10(20 * L ** dexp), 80)))
        D = s ** -tau * np.exp(-s / L ** dexp)
        dD = 0.02 * D
        curves.append((L, s, D * (1 + rng.normal(0, 0.02, len(s))), dD))
    c = collapse(curves, avalanche_scale, [3.0, 1.0], ("beta", "D"), step=[0.2, 0.1])
    assert c.params[1] == pytest.approx(dexp, abs=3 * c.errors[1] + 0.01)
    assert c.params[0] == pytest.approx(tau * dexp, abs=3 * c.errors[0] + 0.02)
    assert 0.3 < c.quality < 3 and c.n_overlap > 50
    assert np.all(c.errors > 0)
    # A wrong exponent collapses much worse.
    assert quality(curves, avalanche_scale, [tau * dexp, 0.8])[0] > 20 * c.quality


def test_peak_collapse_recovers_parameters():
    gamma_c, inv_nu, a = 2.2, 0.5, 0.3
    curves = []
    for L in (33, 65, 129):
        g = np.linspace(1.6, 2.8, 25)
        r = L ** a * np.exp(-((g - gamma_c) * L ** inv_nu) ** 2 / 4)
        curves.append((L, g, r, 0.01 * r + 1e-3))
    c = collapse(curves, peak_scale, [2.1, 0.6, 0.2], ("gamma_c", "1/nu", "a"),
                 step=[0.05, 0.1, 0.1])
    assert c.params == pytest.approx([gamma_c, inv_nu, a], abs=0.02)


def test_log_binned_density_integrates_to_events_per_realization():
    v = np.arange(1, 1001)
    c = np.full(1000, 3)
    s, D, dD = log_binned(v, c, n_realizations=3)
    edges = np.unique(np.floor(np.logspace(0, np.log10(1001), int(8 * np.log10(1001)) + 2)))
    assert np.sum(D * np.diff(edges)[: len(D)]) == pytest.approx(1000, rel=1e-9)
    assert np.all(dD > 0) and np.all(np.diff(s) > 0)
