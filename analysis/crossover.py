"""Beyond the paper: where the m2/m1 peak goes as L grows, whether it sharpens, and how it
depends on the disorder (docs/CROSSOVER.md).

- :func:`peak_shapes`: per L, the position gamma*, height and width of the maximum of
  <m2>/<m1>, with one bootstrap over realizations for all three (the same replicates as
  :func:`analysis.fits.peak_position`, so gamma* and its error are the same numbers).
- :func:`fit_gamma_inf`: gamma*(L) = gamma*_inf + a L^(-1/nu), its bootstrap, and whether the
  data pin nu (if not, gamma*_inf for fixed exponents, whose spread is the honest error).
- :func:`power_of_L`: height and width against L as powers of L (a critical point makes the
  height grow and the width shrink; a crossover leaves both bounded).
- :func:`gls_bursts`: the gamma = 0 avalanche histograms against Hemmer and Hansen's exact
  D(s)/N for the campaign's distribution, with a Poisson chi-square.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .fits import DEFAULT_BOOTSTRAP, _moment_grid, _weighted_line, peak_shape

#: The gamma*(L) fit gives up on nu when its bootstrap error is larger than this fraction.
NU_UNPINNED = 0.5
#: The exponents 1/nu for which gamma*_inf is shown when the data cannot pin nu.
FIXED_INV_NU = (0.5, 1.0, 2.0)
#: Poisson chi-square of the burst distribution: bins with at least this many expected events.
MIN_EXPECTED = 5.0


@dataclass
class PeakShape:
    L: int
    n: int                       # realizations
    gamma_star: float
    gamma_star_err: float
    height: float
    height_err: float
    width: float
    width_err: float
    boot_gamma: np.ndarray       # bootstrap replicates of gamma*


def peak_shapes(df, *, n_boot=DEFAULT_BOOTSTRAP, seed=0, half_width=2, window=None):
    """Per L (three gamma values or more), the peak of <m2>/<m1>: a list of PeakShape. The
    parabola's points: ``half_width`` each side of the maximum, or those within ``window``.

    Draws the bootstrap replicates in the same order as ``peak_position`` does, so that the two
    agree on gamma* and its error."""
    rng = np.random.default_rng(seed)
    out = []
    for L, d in df.groupby("L"):
        gammas, M1, M2 = _moment_grid(d, False)
        if len(gammas) < 3:
            continue
        with np.errstate(invalid="ignore"):
            best = peak_shape(gammas, np.nanmean(M2, 1) / np.nanmean(M1, 1), half_width,
                              window)
        n = M1.shape[1]
        boot = np.empty((n_boot, 3))
        for i in range(n_boot):
            pick = rng.integers(0, n, n)
            with np.errstate(invalid="ignore"):
                boot[i] = peak_shape(gammas, np.nanmean(M2[:, pick], 1)
                                 / np.nanmean(M1[:, pick], 1), half_width, window)
        with np.errstate(invalid="ignore"):
            err = np.nanstd(boot, axis=0, ddof=1)
        out.append(PeakShape(int(L), n, best[0], float(err[0]), best[1], float(err[1]),
                             best[2], float(err[2]), boot[:, 0].copy()))
    return out


@dataclass
class GammaInfFit:
    gamma_inf: float
    gamma_inf_err: float         # bootstrap standard deviation (free nu)
    a: float
    inv_nu: float
    inv_nu_err: float
    chi2: float                  # per degree of freedom (NaN with none)
    pinned: bool                 # whether the data pin nu
    why: str                     # why not, when not
    fixed: dict                  # {1/nu: (gamma_inf, err, chi2/dof)} for FIXED_INV_NU


def _power_fit(L, y, err, p0):
    from scipy.optimize import curve_fit

    def model(L, g_inf, a, inv_nu):
        return g_inf + a * L ** (-inv_nu)

    p, _ = curve_fit(model, L, y, p0=p0, sigma=err, absolute_sigma=True,
                     bounds=([-np.inf, -np.inf, 0.05], [np.inf, np.inf, 5.0]), maxfev=20000)
    chi2 = float(np.sum(((y - model(L, *p)) / err) ** 2))
    return p, chi2


def fit_gamma_inf(shapes) -> GammaInfFit:
    """gamma*(L) = gamma*_inf + a L^(-1/nu), weighted by the bootstrap errors of gamma*(L).

    The error of gamma*_inf is the standard deviation of the fits to the bootstrap replicates
    (the sizes are independent samples, so each replicate takes one of each). With fewer
    than four sizes there is no degree of freedom left and nu is not pinned; nor is it when its
    bootstrap error exceeds NU_UNPINNED of its value or the fit runs into the bounds of 1/nu
    (0.05, 5). gamma*_inf for the fixed exponents FIXED_INV_NU (straight lines in L^(-1/nu))
    is always given: their spread is the systematic error when nu is free."""
    shapes = [s for s in shapes if s.gamma_star_err > 0]
    if len(shapes) < 2:
        raise ValueError("gamma*(L) needs at least two sizes with a bootstrap error")
    L = np.array([s.L for s in shapes], dtype=float)
    y = np.array([s.gamma_star for s in shapes])
    err = np.array([s.gamma_star_err for s in shapes])
    fixed = {}
    for inv_nu in FIXED_INV_NU:
        (a, b), (da, db), red = _weighted_line(L ** (-inv_nu), y, err)
        fixed[inv_nu] = (float(b), float(db), red)
    if len(shapes) < 3:
        b, db, _ = fixed[1.0]
        return GammaInfFit(b, db, math.nan, 1.0, math.nan, math.nan, False,
                           "two sizes: a straight line in 1/L only", fixed)
    p0 = (y[-1], (y[0] - y[-1]) * L[0], 1.0)
    try:
        p, chi2 = _power_fit(L, y, err, p0)
    except (RuntimeError, ValueError) as exc:
        b, db, _ = fixed[1.0]
        return GammaInfFit(b, db, math.nan, math.nan, math.nan, math.nan, False,
                           f"the fit with free nu failed ({exc})", fixed)
    boot = np.column_stack([s.boot_gamma for s in shapes])
    reps = []
    for row in boot:
        try:
            reps.append(_power_fit(L, row, err, p)[0])
        except (RuntimeError, ValueError):
            continue
    reps = np.array(reps)
    g_err = float(np.std(reps[:, 0], ddof=1)) if len(reps) > 2 else math.nan
    nu_err = float(np.std(reps[:, 2], ddof=1)) if len(reps) > 2 else math.nan
    dof = len(shapes) - 3
    why = ""
    if dof == 0:
        why = "three sizes for three parameters: no degree of freedom is left to test the form"
    elif not nu_err <= NU_UNPINNED * p[2]:
        why = (f"1/nu = {p[2]:.2g} +- {nu_err:.2g} over the bootstrap: the sizes do not pin "
               "the exponent")
    elif min(abs(p[2] - 0.05), abs(p[2] - 5.0)) < 1e-3:
        why = f"1/nu ran into the bound of the fit ({p[2]:.3g})"
    return GammaInfFit(float(p[0]), g_err, float(p[1]), float(p[2]), nu_err,
                       chi2 / dof if dof else math.nan, not why, why, fixed)


def power_of_L(L, y, err):
    """y = c L^k by a weighted line in logs: (k, k_err, chi2/dof); NaN with fewer than two
    sizes with finite values."""
    L, y, err = (np.asarray(v, dtype=float) for v in (L, y, err))
    ok = np.isfinite(y) & np.isfinite(err) & (y > 0) & (err > 0)
    if ok.sum() < 2:
        return math.nan, math.nan, math.nan
    (k, _), (dk, _), red = _weighted_line(np.log(L[ok]), np.log(y[ok]), err[ok] / y[ok])
    return float(k), float(dk), red


def sigma_collapse(table, shapes, window=0.3):
    """sigma_c(gamma, L) near gamma* in scaling form L^b F((gamma - gamma_c) L^(1/nu)): the
    curves (L, gamma, sigma_c, err) within ``window`` of each size's gamma* and the collapse."""
    from .fss import collapse, peak_scale
    g_star = {sh.L: sh.gamma_star for sh in shapes}
    curves = []
    for L, g in table.groupby("L"):
        if int(L) not in g_star:
            continue
        g = g[(g["gamma"] - g_star[int(L)]).abs() <= window]
        if len(g) >= 3:
            curves.append((int(L), g["gamma"].to_numpy(), g["sigma_c"].to_numpy(),
                           g["sigma_c_err"].to_numpy()))
    if len(curves) < 2:
        raise ValueError(f"needs three gamma values or more within {window} of gamma* at two "
                         "sizes or more")
    start = [float(np.mean(list(g_star.values()))), 0.5, 0.0]
    return curves, collapse(curves, peak_scale, start, ("gamma_c", "1/nu", "b"),
                            step=[0.05, 0.1, 0.02])


def gls_bursts(hists, df, disorder, gamma=0.0):
    """Per L with gamma = ``gamma`` (GLS at 0): the avalanche histogram against the exact
    D(s)/N of global load sharing for ``disorder`` (N -> infinity; Hemmer and Hansen).

    Returns a DataFrame of L, s, observed count, expected count, and a dict {L: (chi2, dof,
    p-value, s range)} of the Poisson chi-square over every s from 1 up to the last with
    MIN_EXPECTED expected events (the finite-size tail beyond is not the N -> infinity law)."""
    from scipy.stats import chi2 as chi2_law

    from sim.disorder import gls_burst_distribution

    rows, fits = [], {}
    for (g, L), (values, counts) in sorted(hists.items()):
        if g != gamma:
            continue
        sel = df[(df["gamma"] == g) & (df["L"] == L)]
        fibers = float(sel["N"].sum())
        s_max = int(values.max()) if len(values) else 0
        s = np.arange(1, s_max + 1)
        expected = gls_burst_distribution(disorder, s) * fibers
        observed = np.zeros(s_max)
        observed[values.astype(np.int64) - 1] = counts
        keep = np.flatnonzero(expected >= MIN_EXPECTED)
        top = int(keep[-1]) + 1 if len(keep) else 0
        o, e = observed[:top], expected[:top]
        x2 = float(np.sum((o - e) ** 2 / e)) if top else math.nan
        fits[int(L)] = (x2, top, float(chi2_law.sf(x2, top)) if top else math.nan, (1, top))
        rows.append(pd.DataFrame({"L": int(L), "s": s, "observed": observed,
                                  "expected": expected, "realizations": len(sel)}))
    frame = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()
    return frame, fits
