"""Averages over realizations: means, standard errors, and bootstrap errors of ratios."""
from __future__ import annotations

import numpy as np
import pandas as pd

DEFAULT_BOOTSTRAP = 1000


def cluster_moments(df, exclude_largest=False):
    """(m0, m1, m2) per realization, optionally without each realization's largest cluster."""
    m0, m1, m2 = (df[k].to_numpy(dtype=np.float64) for k in ("m0", "m1", "m2"))
    if exclude_largest:
        big = df["largest_cluster"].to_numpy(dtype=np.float64)
        has = big > 0
        m0, m1, m2 = m0 - has, m1 - big, m2 - big * big
    return m0, m1, m2


def bootstrap_ratio(num, den, n_boot=DEFAULT_BOOTSTRAP, seed=0):
    """<num>/<den> over realizations and its bootstrap standard error (resampling realizations)."""
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    ratio = num.mean() / den.mean() if den.mean() else np.nan
    n = len(num)
    if n < 2:
        return ratio, np.nan
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    with np.errstate(invalid="ignore", divide="ignore"):
        boots = num[idx].mean(axis=1) / den[idx].mean(axis=1)
    return ratio, float(np.nanstd(boots, ddof=1))


def summary(df, *, exclude_largest=False, n_boot=DEFAULT_BOOTSTRAP, seed=0) -> pd.DataFrame:
    """Per (gamma, L): realizations, mean and standard error of sigma_c, the broken fraction and
    the cluster moments, and <m2>/<m1> (SPEC: the ratio of averaged moments) with its bootstrap
    error. ``exclude_largest`` drops each realization's largest cluster from the moments."""
    rows = []
    for (gamma, L), g in df.groupby(["gamma", "L"], sort=True):
        m0, m1, m2 = cluster_moments(g, exclude_largest)
        n = len(g)
        row = {"gamma": gamma, "L": L, "N": L * L, "n": n}
        for name, values in (("sigma_c", g["sigma_c"].to_numpy()),
                             ("broken_fraction", g["broken_fraction"].to_numpy()),
                             ("m0", m0), ("m1", m1), ("m2", m2),
                             ("n_avalanches", g["n_avalanches"].to_numpy(dtype=float))):
            row[name] = values.mean()
            row[f"{name}_err"] = values.std(ddof=1) / np.sqrt(n) if n > 1 else np.nan
        row["m2_over_m1"], row["m2_over_m1_err"] = bootstrap_ratio(m2, m1, n_boot, seed)
        rows.append(row)
    return pd.DataFrame(rows)
