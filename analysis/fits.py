"""Estimators with uncertainties: the avalanche exponent tau, sigma_c(N), the m2/m1 peak."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import zeta

from .stats import DEFAULT_BOOTSTRAP, cluster_moments

# --- tau: discrete power law, maximum likelihood, Clauset-Shalizi-Newman lower cutoff ------

_TAU_BOUNDS = (1.0001, 8.0)


@dataclass
class PowerLawFit:
    """P(s) = s^-tau / zeta(tau, s_min) for s >= s_min."""

    tau: float
    tau_err: float      # bootstrap standard error (events resampled, s_min re-chosen)
    s_min: int
    n_tail: int         # events with s >= s_min
    ks: float           # Kolmogorov-Smirnov distance of the fit on the tail


def _tail(values, counts, s_min):
    keep = values >= s_min
    return values[keep].astype(float), counts[keep].astype(float)


def tau_mle(values, counts, s_min):
    """The exact discrete maximum-likelihood tau above s_min (Hurwitz zeta normalisation)."""
    v, c = _tail(np.asarray(values), np.asarray(counts), s_min)
    n = c.sum()
    sum_log = float(np.sum(c * np.log(v)))

    def nll(tau):
        return tau * sum_log + n * math.log(zeta(tau, s_min))

    return float(minimize_scalar(nll, bounds=_TAU_BOUNDS, method="bounded",
                                 options={"xatol": 1e-7}).x)


def ks_distance(values, counts, s_min, tau):
    """Largest gap between the empirical and the fitted CDF on s >= s_min."""
    v, c = _tail(np.asarray(values), np.asarray(counts), s_min)
    emp = np.cumsum(c) / c.sum()
    model = 1.0 - zeta(tau, v + 1.0) / zeta(tau, s_min)
    return float(np.max(np.abs(emp - model)))


def _choose_s_min(values, counts, min_tail, max_candidates=40):
    """CSN: the s_min (among observed values) minimising the KS distance of the tail fit."""
    candidates = []
    tail = np.cumsum(counts[::-1])[::-1]          # events >= each value
    for v, t in zip(values, tail):
        if t >= min_tail:
            candidates.append(int(v))
    candidates = candidates[:max_candidates] or [int(values[0])]
    best = None
    for s_min in candidates:
        if np.count_nonzero(values >= s_min) < 2:
            continue
        tau = tau_mle(values, counts, s_min)
        d = ks_distance(values, counts, s_min, tau)
        if best is None or d < best[2]:
            best = (s_min, tau, d)
    if best is None:
        s_min = candidates[0]
        tau = tau_mle(values, counts, s_min)
        best = (s_min, tau, ks_distance(values, counts, s_min, tau))
    return best


def fit_powerlaw(values, counts, *, s_min=None, min_tail=50, n_boot=100, seed=0):
    """tau of a discrete power law fitted to a histogram (values, counts).

    With ``s_min`` None it is chosen by the Clauset-Shalizi-Newman method (SIAM Rev. 51, 661,
    2009): the smallest KS distance, among lower cutoffs leaving >= ``min_tail`` events. The
    error is the standard deviation over ``n_boot`` bootstrap resamplings of the events, each
    refitted with its own s_min.
    """
    values = np.asarray(values, dtype=np.int64)
    counts = np.asarray(counts, dtype=np.int64)
    keep = counts > 0
    values, counts = values[keep], counts[keep]
    if counts.sum() < min_tail or len(values) < 3:
        raise ValueError(f"too few events for a power-law fit ({counts.sum()} events, "
                         f"{len(values)} distinct sizes)")
    choose = s_min is None
    if choose:
        s_min, tau, ks = _choose_s_min(values, counts, min_tail)
    else:
        tau = tau_mle(values, counts, s_min)
        ks = ks_distance(values, counts, s_min, tau)
    rng = np.random.default_rng(seed)
    p = counts / counts.sum()
    boots = []
    for _ in range(n_boot):
        c = rng.multinomial(counts.sum(), p)
        k = c > 0
        if choose:
            boots.append(_choose_s_min(values[k], c[k], min_tail)[1])
        else:
            boots.append(tau_mle(values[k], c[k], s_min))
    err = float(np.std(boots, ddof=1)) if n_boot > 1 else math.nan
    n_tail = int(counts[values >= s_min].sum())
    return PowerLawFit(tau=tau, tau_err=err, s_min=int(s_min), n_tail=n_tail, ks=ks)


# --- sigma_c(N) = sigma_inf + alpha / ln N -------------------------------------------------

def _weighted_line(x, y, err, through_zero=False):
    """Weighted least squares y = a x (+ b): ((a, b), (da, db), chi2 per degree of freedom).

    Errors are scaled by sqrt(chi2/dof) when that exceeds 1, so a line that does not describe
    the data gets error bars that say so.
    """
    w = 1.0 / err**2
    if through_zero:
        a = np.sum(w * x * y) / np.sum(w * x * x)
        coef, var = np.array([a, 0.0]), np.array([1.0 / np.sum(w * x * x), 0.0])
    else:
        A = np.vstack([x, np.ones_like(x)]).T
        cov = np.linalg.inv(A.T @ (A * w[:, None]))
        coef = cov @ (A.T @ (w * y))
        var = np.diag(cov)
    dof = len(x) - (1 if through_zero else 2)
    chi2 = float(np.sum(w * (y - coef[0] * x - coef[1]) ** 2))
    red = chi2 / dof if dof > 0 else math.nan
    scale = max(1.0, red) if dof > 0 else 1.0
    return coef, np.sqrt(var * scale), red


def fit_sigma_lnN(summary_df, *, x_of_N=lambda N: 1.0 / np.log(N)):
    """Per gamma: the weighted straight line sigma_c = sigma_inf + alpha x(N) over the sizes,
    x = 1/ln N by default (the paper's Fig. 2); ``x_of_N=lambda N: N**(-2/3)`` gives the GLS
    finite-size form.

    ``summary_df`` is :func:`analysis.summary`'s table; the weights are the standard errors of
    the mean sigma_c, scaled up by sqrt(chi2/dof) where the line fits worse than they allow.
    Returns a DataFrame with gamma, n_sizes, alpha, alpha_err, sigma_inf, sigma_inf_err, chi2
    (per degree of freedom), and alpha_lls, alpha_lls_err, chi2_lls of the paper's LLS form
    sigma_c = alpha x(N) through zero.
    """
    import pandas as pd
    rows = []
    for gamma, g in summary_df.groupby("gamma"):
        g = g[g["sigma_c_err"] > 0]
        if len(g) < 2:
            continue
        x = x_of_N(g["N"].to_numpy(float))
        y = g["sigma_c"].to_numpy()
        err = g["sigma_c_err"].to_numpy()
        (a, b), (da, db), red = _weighted_line(x, y, err)
        (a0, _), (da0, _), red0 = _weighted_line(x, y, err, through_zero=True)
        rows.append({"gamma": gamma, "n_sizes": len(g), "alpha": a, "alpha_err": da,
                     "sigma_inf": b, "sigma_inf_err": db, "chi2": red, "alpha_lls": a0,
                     "alpha_lls_err": da0, "chi2_lls": red0})
    return pd.DataFrame(rows)


def gls_strength(rho):
    """Thermodynamic-limit GLS strength (rho e)^(-1/rho) (SPEC): 0.42888 for rho = 2."""
    return (rho * math.e) ** (-1.0 / rho)


def gls_law(disorder):
    """The GLS limits (N -> infinity) of a threshold distribution, named for tables:
    ((formula, sigma_c), (formula, broken fraction)). Weibull keeps the paper's closed forms."""
    if disorder.distribution == "weibull":
        rho = disorder.rho
        return (("(ρe)^(−1/ρ)", gls_strength(rho) * disorder.sigma0),
                ("1 − e^(−1/ρ)", 1 - math.exp(-1 / rho)))
    return (("max x (1 − P(x))", disorder.gls_strength()),
            ("P(x_c)", disorder.gls_broken_fraction()))


# --- the position gamma* of the maximum of m2/m1 ----------------------------------------------

@dataclass
class PeakFit:
    L: object            # the size, or "pooled"
    gamma_star: float
    err: float           # bootstrap standard deviation
    low: float           # 95 % bootstrap interval
    high: float
    n_boot: int


def _peak(gammas, ratio, half_width=2, window=None):
    """Vertex of a parabola through the grid maximum and up to ``half_width`` points each side
    (or the points within ``window`` of it in gamma, where given).

    Falls back to the grid maximum when the parabola opens upwards or its vertex leaves the
    fitted points.
    """
    return peak_shape(gammas, ratio, half_width, window)[0]


def peak_shape(gammas, ratio, half_width=2, window=None):
    """(vertex, height, half width) of the parabola through the grid maximum of ``ratio`` and
    ``half_width`` points each side, or, where ``window`` is given, the grid points within
    ``window`` of the maximum in gamma: the vertex (the grid maximum where the parabola opens
    upwards or its vertex leaves the fitted points), the height at the vertex, and the half
    width at half height of the parabola, sqrt(h / (2|a|)) (NaN where the parabola fails)."""
    k = int(np.nanargmax(ratio))
    if window is None:
        lo, hi = max(0, k - half_width), min(len(gammas), k + half_width + 1)
    else:                           # gammas are sorted: the points near gamma_k are a slice
        tol = window * (1 + 1e-9)
        lo = int(np.searchsorted(gammas, gammas[k] - tol, "left"))
        hi = int(np.searchsorted(gammas, gammas[k] + tol, "right"))
    g, r = gammas[lo:hi], ratio[lo:hi]
    fallback = (float(gammas[k]), float(ratio[k]), math.nan)
    if len(g) < 3 or k in (0, len(gammas) - 1):
        return fallback
    a, b, c = np.polyfit(g, r, 2)
    if a >= 0:
        return fallback
    vertex = -b / (2 * a)
    if not g[0] <= vertex <= g[-1]:
        return fallback
    height = c - b * b / (4 * a)
    return float(vertex), float(height), float(math.sqrt(height / (-2 * a)))


def _moment_grid(df_L, exclude_largest):
    """gammas, and m1, m2 as [gamma, realization] arrays (NaN where missing)."""
    gammas = np.sort(df_L["gamma"].unique())
    reals = np.sort(df_L["realization"].unique())
    gi = np.searchsorted(gammas, df_L["gamma"].to_numpy())
    ri = np.searchsorted(reals, df_L["realization"].to_numpy())
    _, m1, m2 = cluster_moments(df_L, exclude_largest)
    M1 = np.full((len(gammas), len(reals)), np.nan)
    M2 = np.full_like(M1, np.nan)
    M1[gi, ri] = m1
    M2[gi, ri] = m2
    return gammas, M1, M2


def peak_position(df, *, exclude_largest=False, n_boot=DEFAULT_BOOTSTRAP, seed=0,
                  half_width=2, window=None):
    """gamma* of the maximum of <m2>/<m1> per L, and pooled over L.

    Per L, a parabola through the largest grid point and its neighbours (``half_width`` each
    side, or those within ``window`` in gamma: see :func:`peak_shape`); the bootstrap resamples
    realizations, the same ones for every gamma (the thresholds are common across gamma), and
    gives a standard deviation and a 95 % interval. Pooled: the inverse-variance mean of the
    per-L values, bootstrapped with them. Returns a list of PeakFit, the pooled one last.
    """
    rng = np.random.default_rng(seed)
    fits, boots = [], []
    for L, d in df.groupby("L"):
        gammas, M1, M2 = _moment_grid(d, exclude_largest)
        if len(gammas) < 3:
            continue
        with np.errstate(invalid="ignore"):
            best = _peak(gammas, np.nanmean(M2, 1) / np.nanmean(M1, 1), half_width, window)
        n = M1.shape[1]
        b = np.empty(n_boot)
        for i in range(n_boot):
            pick = rng.integers(0, n, n)
            with np.errstate(invalid="ignore"):
                b[i] = _peak(gammas, np.nanmean(M2[:, pick], 1) / np.nanmean(M1[:, pick], 1),
                             half_width, window)
        fits.append(PeakFit(int(L), best, float(np.std(b, ddof=1)),
                            *np.percentile(b, [2.5, 97.5]), n_boot))
        boots.append(b)
    if not fits:
        raise ValueError("need at least three gamma values at some L to locate the m2/m1 peak")
    w = np.array([1.0 / max(f.err, 1e-6) ** 2 for f in fits])
    pooled = float(np.sum(w * [f.gamma_star for f in fits]) / w.sum())
    pb = np.sum(w[:, None] * np.array(boots), axis=0) / w.sum()
    fits.append(PeakFit("pooled", pooled, float(np.std(pb, ddof=1)),
                        *np.percentile(pb, [2.5, 97.5]), n_boot))
    return fits
