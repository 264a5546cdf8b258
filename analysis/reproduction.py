"""The reproduction table of docs/REPRODUCTION.md: the paper's numbers against ours."""
from __future__ import annotations


import numpy as np

from .fits import fit_powerlaw, fit_sigma_lnN, gls_law, peak_position
from .load import campaign_disorder, load_histograms, load_realizations
from .stats import summary


# The exact GLS burst distribution approaches s^-5/2 only for large s; below about s = 10 its
# local slope is steeper, so the tail fit starts there (the CSN choice is reported beside it).
TAIL_S_MIN = 10


def _pm(value, err, digits=4):
    if err is None or not np.isfinite(err):
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} ± {err:.{digits}f}"


def reproduction_table(path, n_boot=1000) -> str:
    """A Markdown table, paper against this campaign, every number with its uncertainty."""
    df = load_realizations(path)
    (s_form, s_gls), (b_form, b_gls) = gls_law(campaign_disorder(path))
    t = summary(df, n_boot=n_boot)
    Ls = sorted(df["L"].unique())
    rows = [("quantity", "paper / theory", "this campaign")]

    gls = t[t["gamma"] == t["gamma"].min()]
    g0 = float(gls["gamma"].iloc[0])
    for _, r in gls.iterrows():
        rows.append((f"σ_c, γ = {g0:g}, L = {int(r.L)}",
                     f"{s_form} = {s_gls:.5f} (N → ∞)",
                     _pm(r.sigma_c, r.sigma_c_err)))
    fits = fit_sigma_lnN(t)
    gls_fit = fit_sigma_lnN(t, x_of_N=lambda N: N ** (-2.0 / 3.0))
    for form, table in (("α/ln N", fits), ("a N^(−2/3)", gls_fit)):
        f0 = table[table["gamma"] == g0] if len(table) else table
        if len(f0):
            f0 = f0.iloc[0]
            rows.append((f"σ_∞ from σ_c = σ_∞ + {form}, γ = {g0:g}", f"{s_gls:.5f}",
                         f"{_pm(f0.sigma_inf, f0.sigma_inf_err)} (χ²/dof {f0.chi2:.2g})"))
            if table is fits:
                rows.append((f"α (L-dependence of σ_c), γ = {g0:g}", "0 (size-independent)",
                             _pm(f0.alpha, f0.alpha_err)))
    for _, r in gls.iterrows():
        rows.append((f"broken fraction at failure, γ = {g0:g}, L = {int(r.L)}",
                     f"{b_form} = {b_gls:.4f} (N → ∞)",
                     _pm(r.broken_fraction, r.broken_fraction_err)))

    peaks = peak_position(df, n_boot=n_boot)
    g_star = peaks[-1].gamma_star
    L = max(Ls)
    hists = load_histograms(path, "avalanche_size", df)
    for gamma in sorted(df["gamma"].unique()):
        if (gamma, L) not in hists or gamma > g_star + 1e-9:
            continue
        v, c = hists[(gamma, L)]
        try:
            csn = fit_powerlaw(v, c, n_boot=min(n_boot, 100))
            tail = fit_powerlaw(v, c, s_min=TAIL_S_MIN, n_boot=min(n_boot, 100))
        except ValueError:
            continue
        rows.append((f"τ, γ = {gamma:g} (< γ*), L = {L}", "5/2",
                     f"{_pm(tail.tau, tail.tau_err, 3)} (s ≥ {TAIL_S_MIN}); "
                     f"{_pm(csn.tau, csn.tau_err, 3)} (s ≥ {csn.s_min}, CSN)"))
    if len(fits):
        big = fits[fits["gamma"] >= 3.0]
        for _, r in big.iterrows():
            rows.append((f"α, γ = {r.gamma:g}: σ_c = α/ln N; σ_c = σ_∞ + α/ln N",
                         "σ_c ≈ α/ln N (LLS; no value given)",
                         f"α = {_pm(r.alpha_lls, r.alpha_lls_err, 3)} (χ²/dof "
                         f"{r.chi2_lls:.2g}); α = {_pm(r.alpha, r.alpha_err, 3)}, σ_∞ = "
                         f"{_pm(r.sigma_inf, r.sigma_inf_err, 3)} (χ²/dof {r.chi2:.2g})"))
    for p in peaks:
        name = f"L = {p.L}" if p.L != "pooled" else "pooled over L"
        rows.append((f"γ* of the m2/m1 maximum, {name}", "2.2 ± 0.1",
                     f"{p.gamma_star:.3f} ± {p.err:.3f} (95 %: {p.low:.2f} … {p.high:.2f})"))
    widths = [max(len(r[k]) for r in rows) for k in range(3)]
    out = ["| " + " | ".join(r[k].ljust(widths[k]) for k in range(3)) + " |" for r in rows]
    out.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(out)
