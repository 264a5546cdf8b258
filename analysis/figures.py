"""The paper's figures (Figs. 1-6 and 8) and the FSS collapses, each with a CSV of its numbers.

Every ``fig_*`` function takes a :class:`Data` and an output stem, writes ``stem.FORMAT`` and
``stem.csv``, and raises :class:`MissingData` (saying what is missing) when the campaign cannot
support the figure.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from sim import label_clusters  # noqa: E402

from .fits import _weighted_line, fit_sigma_lnN, peak_position  # noqa: E402
from .fss import avalanche_scale, collapse, log_binned, peak_scale  # noqa: E402
from .load import campaign_disorder, load_histograms, load_maps, load_realizations  # noqa: E402
from .stats import summary  # noqa: E402


# The gamma values the paper shows curves for; each figure takes the campaign's nearest ones.
_SHOWN_GAMMAS = [0.0, 1.0, 2.0, 2.2, 3.0, 5.0, 9.0]


class MissingData(ValueError):
    """The campaign has too little data for a figure; the message says what is missing."""


@dataclass
class Data:
    """Everything the figures read from one campaign file, loaded once."""

    path: str
    df: pd.DataFrame
    table: pd.DataFrame
    disorder: object            # sim.Disorder of the campaign
    n_boot: int = 1000
    _hists: dict = field(default_factory=dict)
    _peaks: list = None

    @classmethod
    def load(cls, path, n_boot=1000):
        df = load_realizations(path)
        return cls(path=path, df=df, table=summary(df, n_boot=n_boot),
                   disorder=campaign_disorder(path), n_boot=n_boot)

    def hist(self, kind):
        if kind not in self._hists:
            self._hists[kind] = load_histograms(self.path, kind, self.df)
        return self._hists[kind]

    def peaks(self):
        if self._peaks is None:
            self._peaks = peak_position(self.df, n_boot=self.n_boot)
        return self._peaks

    @property
    def Ls(self):
        return sorted(self.df["L"].unique())

    @property
    def gammas(self):
        return sorted(self.df["gamma"].unique())

    def n_realizations(self, gamma, L):
        return int(((self.df["gamma"] == gamma) & (self.df["L"] == L)).sum())

    def nearest_gammas(self, wanted):
        """The campaign's gamma closest to each wanted value (each at most once)."""
        out = []
        for w in wanted:
            g = min(self.gammas, key=lambda x: abs(x - w))
            if g not in out:
                out.append(g)
        return out


def _save(fig, stem, fmt, frame):
    fig.tight_layout()
    fig.savefig(f"{stem}.{fmt}", dpi=110)
    plt.close(fig)
    frame.to_csv(f"{stem}.csv", index=False)


def _sizes_colors(Ls):
    cmap = plt.get_cmap("viridis")
    return {L: cmap(i / max(1, len(Ls) - 1) * 0.85) for i, L in enumerate(Ls)}


def fig1_strength(data, stem, fmt):
    """Fig. 1: sigma_c vs gamma for every L, with the GLS value (rho e)^(-1/rho) (Weibull)."""
    t = data.table
    if t["gamma"].nunique() < 2:
        raise MissingData("Fig. 1 needs at least two gamma values")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    colors = _sizes_colors(data.Ls)
    for L, g in t.groupby("L"):
        ax.errorbar(g["gamma"], g["sigma_c"], yerr=g["sigma_c_err"], marker="o", ms=3,
                    capsize=2, color=colors[L], label=f"L = {L}")
    gls = data.disorder.gls_strength()
    form = (r"$(\rho e)^{-1/\rho}$" if data.disorder.distribution == "weibull"
            else r"$\max_x x(1-P(x))$")
    ax.axhline(gls, color="k", ls="--", lw=1, label=f"GLS {form} = {gls:.4f}")
    ax.set_xlabel(r"$\gamma$")
    ax.set_ylabel(r"$\sigma_c$")
    ax.legend(fontsize=8)
    _save(fig, stem, fmt, t[["gamma", "L", "N", "n", "sigma_c", "sigma_c_err"]])


def fig2_strength_vs_lnN(data, stem, fmt):
    """Fig. 2: sigma_c vs 1/ln N with the fits sigma_inf + alpha / ln N."""
    if len(data.Ls) < 2:
        raise MissingData(f"Fig. 2 needs at least two sizes L; the campaign has L = {data.Ls}")
    t = data.table
    fits = fit_sigma_lnN(t).set_index("gamma")
    shown = data.nearest_gammas(_SHOWN_GAMMAS)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    cmap = plt.get_cmap("plasma")
    xs = np.linspace(0, 1.0 / math.log(min(data.Ls) ** 2) * 1.05, 50)
    for k, gamma in enumerate(shown):
        g = t[t["gamma"] == gamma]
        c = cmap(k / max(1, len(shown) - 1) * 0.9)
        ax.errorbar(1.0 / np.log(g["N"]), g["sigma_c"], yerr=g["sigma_c_err"], fmt="o", ms=3,
                    capsize=2, color=c, label=f"$\\gamma$ = {gamma:g}")
        if gamma in fits.index:
            f = fits.loc[gamma]
            ax.plot(xs, f["sigma_inf"] + f["alpha"] * xs, color=c, lw=0.8)
    ax.set_xlabel(r"$1/\ln N$")
    ax.set_ylabel(r"$\sigma_c$")
    ax.set_xlim(0, None)
    ax.legend(fontsize=7, ncol=2)
    frame = t[["gamma", "L", "N", "sigma_c", "sigma_c_err"]].assign(
        inv_lnN=1.0 / np.log(t["N"])).merge(fits.reset_index(), on="gamma", how="left")
    _save(fig, stem, fmt, frame)


def _distribution_frame(data, kind, gammas, L):
    rows = []
    for gamma in gammas:
        key = (gamma, L)
        if key not in data.hist(kind):
            continue
        v, c = data.hist(kind)[key]
        if c.sum() == 0:
            continue
        s, D, dD = log_binned(v, c, data.n_realizations(gamma, L))
        rows.append(pd.DataFrame({"gamma": gamma, "L": L, "s": s, "D": D, "D_err": dD}))
    if not rows:
        raise MissingData(f"no {kind.replace('_', ' ')} histogram at L = {L}")
    return pd.concat(rows, ignore_index=True)


def _loglog_panel(ax, frame, label):
    cmap = plt.get_cmap("plasma")
    gammas = sorted(frame["gamma"].unique())
    for k, (gamma, g) in enumerate(frame.groupby("gamma")):
        ax.errorbar(g["s"], g["D"], yerr=g["D_err"], fmt="o-", ms=2.5, lw=0.7, capsize=0,
                    color=cmap(k / max(1, len(gammas) - 1) * 0.9),
                    label=f"$\\gamma$ = {gamma:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylabel(label)
    ax.legend(fontsize=7)


def _distribution_figure(data, stem, fmt, kind, xlabel, ylabel, guide=False):
    """A size distribution at the largest L for several gamma, log-log (Figs. 3 and 5)."""
    L = max(data.Ls)
    frame = _distribution_frame(data, kind, data.nearest_gammas(_SHOWN_GAMMAS), L)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    _loglog_panel(ax, frame, ylabel)
    if guide:
        s = np.logspace(0, math.log10(frame["s"].max()), 20)
        top = frame[frame["s"] == frame["s"].min()]["D"].max()
        ax.plot(s, top * 3 * s ** -2.5, "k--", lw=1, label=r"$s^{-5/2}$")
        ax.legend(fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_title(f"L = {L}", fontsize=9)
    _save(fig, stem, fmt, frame)


def fig3_avalanches(data, stem, fmt):
    """Fig. 3: avalanche size distribution D(s) at the largest L, with an s^-5/2 guide."""
    _distribution_figure(data, stem, fmt, "avalanche_size", r"avalanche size $s$",
                         r"$D(s)$ per realization", guide=True)


def fig4_maps(data, stem, fmt):
    """Fig. 4: clusters of broken fibers just before failure for gamma = 0, 2.2, 3, 9."""
    L = max(data.Ls)
    shown = data.nearest_gammas([0.0, 2.2, 3.0, 9.0])
    maps = [(g, load_maps(data.path, g, L, data.df)) for g in shown]
    maps = [(g, m[0]) for g, m in maps if m]
    if not maps:
        raise MissingData(f"Fig. 4 needs broken-fiber maps at L = {L} (record: {{maps: 1}} "
                          "or more in the spec)")
    fig, axes = plt.subplots(1, len(maps), figsize=(2.6 * len(maps), 2.9))
    axes = np.atleast_1d(axes)
    rows = []
    rng = np.random.default_rng(0)
    for ax, (gamma, broken) in zip(axes, maps):
        labels, sizes = label_clusters(broken)
        colours = rng.random((len(sizes) + 1, 3)) * 0.8
        colours[0] = 1.0                                       # intact: white
        ax.imshow(colours[labels + 1], interpolation="nearest")
        ax.set_title(f"$\\gamma$ = {gamma:g}, {broken.mean():.3f} broken", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        rows.append({"gamma": gamma, "L": L, "broken_fraction": broken.mean(),
                     "clusters": len(sizes), "largest": int(sizes.max()) if len(sizes) else 0})
    _save(fig, stem, fmt, pd.DataFrame(rows))


def fig5_clusters(data, stem, fmt):
    """Fig. 5: cluster size distributions n(s_c) just before failure, several gamma."""
    _distribution_figure(data, stem, fmt, "cluster_size", r"cluster size $s_c$",
                         r"$n(s_c)$ per realization")


def fig6_moments(data, stem, fmt):
    """Fig. 6: m0, m1, m2 and m2/m1 vs gamma; gamma* with its 95 % interval on m2/m1."""
    t = data.table
    if t["gamma"].nunique() < 3:
        raise MissingData("Fig. 6 needs at least three gamma values")
    peaks = data.peaks()
    fig, axes = plt.subplots(2, 2, figsize=(8, 6))
    colors = _sizes_colors(data.Ls)
    for ax, (col, label) in zip(axes.flat, (("m0", "$m_0$ (clusters)"),
                                            ("m1", "$m_1 = N_c$ (broken)"),
                                            ("m2", "$m_2$"),
                                            ("m2_over_m1", r"$m_2/m_1 = \langle s_c\rangle$"))):
        for L, g in t.groupby("L"):
            norm = 1.0 if col == "m2_over_m1" else float(L * L)
            ax.errorbar(g["gamma"], g[col] / norm, yerr=g[f"{col}_err"] / norm, marker="o",
                        ms=2.5, capsize=2, color=colors[L], label=f"L = {L}")
        ax.set_xlabel(r"$\gamma$")
        ax.set_ylabel(label if col == "m2_over_m1" else label + " / N")
    ax = axes.flat[3]
    pooled = peaks[-1]
    ax.axvspan(pooled.low, pooled.high, color="k", alpha=0.12,
               label=f"$\\gamma^*$ = {pooled.gamma_star:.2f} [{pooled.low:.2f}, {pooled.high:.2f}]")
    ax.axvline(pooled.gamma_star, color="k", lw=0.8)
    ax.legend(fontsize=7)
    frame = t[["gamma", "L", "n", "m0", "m0_err", "m1", "m1_err", "m2", "m2_err",
               "m2_over_m1", "m2_over_m1_err"]]
    _save(fig, stem, fmt, frame)


def fig8_fss(data, stem, fmt):
    """Fig. 8: avalanche cutoff against L for GLS and LLS; m2/m1 vs gamma for every L."""
    if len(data.Ls) < 2:
        raise MissingData(f"Fig. 8 needs at least two sizes L; the campaign has L = {data.Ls}")
    g_gls, g_lls = min(data.gammas), max(data.gammas)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    frames = []
    colors = _sizes_colors(data.Ls)
    for ax, gamma in zip(axes[:2], (g_gls, g_lls)):
        for L in data.Ls:
            f = _distribution_frame(data, "avalanche_size", [gamma], L)
            ax.errorbar(f["s"], f["D"], yerr=f["D_err"], fmt="o-", ms=2.5, lw=0.7,
                        color=colors[L], label=f"L = {L}")
            frames.append(f)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("$s$")
        ax.set_ylabel("$D(s)$ per realization")
        ax.set_title(f"$\\gamma$ = {gamma:g}", fontsize=9)
        ax.legend(fontsize=7)
    ax = axes[2]
    for L, g in data.table.groupby("L"):
        ax.errorbar(g["gamma"], g["m2_over_m1"], yerr=g["m2_over_m1_err"], marker="o", ms=2.5,
                    capsize=2, color=colors[L], label=f"L = {L}")
    for p in data.peaks()[:-1]:
        ax.axvline(p.gamma_star, color=colors[p.L], lw=0.8, ls=":")
    ax.set_xlabel(r"$\gamma$")
    ax.set_ylabel(r"$m_2/m_1$")
    ax.legend(fontsize=7)
    _save(fig, stem, fmt, pd.concat(frames, ignore_index=True))


def avalanche_collapses(data):
    """Per gamma: the collapse D(s; L) = L^-beta f(s / L^D) over the campaign's sizes."""
    if len(data.Ls) < 2:
        raise MissingData(f"an FSS collapse needs at least two sizes L; the campaign has "
                          f"L = {data.Ls}")
    rows, curves_by_gamma = [], {}
    for gamma in data.gammas:
        curves = []
        for L in data.Ls:
            key = (gamma, L)
            if key in data.hist("avalanche_size") and data.hist("avalanche_size")[key][1].sum():
                v, c = data.hist("avalanche_size")[key]
                s, D, dD = log_binned(v, c, data.n_realizations(gamma, L))
                curves.append((L, s, D, dD))
        if len(curves) < 2:
            continue
        res = collapse(curves, avalanche_scale, [2.5, 1.0], ("beta", "D"), step=[0.2, 0.1])
        rows.append({"gamma": gamma, **res.as_dict()})
        curves_by_gamma[gamma] = (curves, res)
    if not rows:
        raise MissingData("no gamma has avalanche histograms at two sizes")
    return pd.DataFrame(rows), curves_by_gamma


def fig_fss_avalanches(data, stem, fmt):
    """Collapses of the avalanche size distributions for three gamma values, and the table."""
    table, curves = avalanche_collapses(data)
    shown = [g for g in data.nearest_gammas([0.0, 2.2, 9.0]) if g in curves]
    fig, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 3.6), squeeze=False)
    colors = _sizes_colors(data.Ls)
    for ax, gamma in zip(axes[0], shown):
        cs, res = curves[gamma]
        for L, s, D, dD in cs:
            X, Y, _ = avalanche_scale(L, s, D, dD, res.params)
            ax.plot(np.exp(X), np.exp(Y), "o-", ms=2.5, lw=0.7, color=colors[L],
                    label=f"L = {L}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"$s / L^{D}$")
        ax.set_ylabel(r"$L^{\beta} D(s; L)$")
        ax.set_title(f"$\\gamma$ = {gamma:g}: $\\beta$ = {res.params[0]:.2f}"
                     f"$\\pm${res.errors[0]:.2f}, D = {res.params[1]:.2f}$\\pm${res.errors[1]:.2f}"
                     f", S = {res.quality:.2g}", fontsize=8)
        ax.legend(fontsize=7)
    _save(fig, stem, fmt, table)


def peak_collapse(data, window=0.6):
    """The collapse of m2/m1 within ``window`` of gamma*: L^a g((gamma - gamma_c) L^(1/nu))."""
    if len(data.Ls) < 2:
        raise MissingData("the m2/m1 collapse needs at least two sizes L")
    g_star = data.peaks()[-1].gamma_star
    t = data.table
    near = t[(t["gamma"] - g_star).abs() <= window]
    curves = [(L, g["gamma"].to_numpy(), g["m2_over_m1"].to_numpy(),
               g["m2_over_m1_err"].to_numpy()) for L, g in near.groupby("L") if len(g) >= 3]
    if len(curves) < 2:
        raise MissingData(f"the m2/m1 collapse needs three or more gamma values within "
                          f"{window} of gamma* = {g_star:.2f} at two sizes or more")
    res = collapse(curves, peak_scale, [g_star, 0.1, 0.5], ("gamma_c", "1/nu", "a"),
                   step=[0.05, 0.1, 0.1])
    return curves, res


def fig_fss_peak(data, stem, fmt):
    curves, res = peak_collapse(data)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    colors = _sizes_colors(data.Ls)
    rows = []
    for L, g, r, dr in curves:
        X, Y, dY = peak_scale(L, g, r, dr, res.params)
        ax.errorbar(X, Y, yerr=dY, fmt="o-", ms=3, capsize=2, color=colors[L], label=f"L = {L}")
        rows.append(pd.DataFrame({"L": L, "gamma": g, "m2_over_m1": r, "x": X, "y": Y}))
    p, e = res.params, res.errors
    ax.set_xlabel(r"$(\gamma - \gamma_c) L^{1/\nu}$")
    ax.set_ylabel(r"$L^{-a}\, m_2/m_1$")
    ax.set_title(f"$\\gamma_c$ = {p[0]:.3f}$\\pm${e[0]:.3f}, 1/$\\nu$ = {p[1]:.2f}$\\pm${e[1]:.2f}"
                 f", a = {p[2]:.2f}$\\pm${e[2]:.2f}, S = {res.quality:.2g}", fontsize=8)
    ax.legend(fontsize=7)
    _save(fig, stem, fmt, pd.concat(rows, ignore_index=True).assign(**res.as_dict()))


FIGURES = {
    "fig1_sigma_c": fig1_strength,
    "fig2_sigma_c_vs_lnN": fig2_strength_vs_lnN,
    "fig3_avalanches": fig3_avalanches,
    "fig4_cluster_maps": fig4_maps,
    "fig5_cluster_sizes": fig5_clusters,
    "fig6_moments": fig6_moments,
    "fig8_fss": fig8_fss,
    "fss_avalanche_collapse": fig_fss_avalanches,
    "fss_m2m1_collapse": fig_fss_peak,
}


# --- beyond the paper: fbm-analysis crossover --out (docs/CROSSOVER.md) -----------------------

def crossover_figures(paths, out, fmt="png", n_boot=1000, window=None):
    """The crossover figures of one or more campaign files (one per threshold distribution):
    gamma*(L) with its L -> infinity fits, the peak's height and width against L, sigma_c near
    gamma* in scaling form, and the GLS bursts against Hemmer and Hansen. Returns the stems
    written (each with a CSV). gamma* is the vertex of the parabola through the maximum and two
    grid points each side, or those within ``window`` of it."""
    from .crossover import fit_gamma_inf, gls_bursts, peak_shapes, sigma_collapse

    runs = []
    for path in paths:
        df = load_realizations(path)
        shapes = peak_shapes(df, n_boot=n_boot, window=window)
        if shapes:
            runs.append((path, df, campaign_disorder(path), shapes))
    if not runs:
        raise MissingData("no file has three gamma values or more at any L")
    written = []

    fig, ax = plt.subplots(figsize=(5.5, 4))
    rows = []
    for path, df, d, shapes in runs:
        L = np.array([s.L for s in shapes], dtype=float)
        g = np.array([s.gamma_star for s in shapes])
        e = np.array([s.gamma_star_err for s in shapes])
        line = ax.errorbar(1 / L, g, yerr=e, fmt="o", ms=4, capsize=2, label=d.describe())
        ok = e > 0
        if ok.sum() >= 2:           # the line gamma* = gamma*_inf + a/L (1/nu = 1)
            b, db, _ = fit_gamma_inf(shapes).fixed[1.0]
            x = np.linspace(0, 1 / L.min(), 50)
            (a, _), _, _ = _weighted_line(1 / L[ok], g[ok], e[ok])
            ax.plot(x, b + a * x, "--", lw=1, color=line[0].get_color())
            ax.errorbar([0], [b], yerr=[db], fmt="s", ms=4, capsize=2,
                        color=line[0].get_color(), mfc="none")
        for s in shapes:
            rows.append({"file": os.path.basename(path), "distribution": d.describe(),
                         "L": s.L, "realizations": s.n, "gamma_star": s.gamma_star,
                         "gamma_star_err": s.gamma_star_err, "height": s.height,
                         "height_err": s.height_err, "half_width": s.width,
                         "half_width_err": s.width_err})
    ax.set_xlabel("1/L")
    ax.set_ylabel(r"$\gamma^*$ (maximum of $\langle m_2\rangle/\langle m_1\rangle$)")
    ax.set_xlim(left=-0.001)
    ax.legend(fontsize=7)
    stem = os.path.join(out, "crossover_gamma_star")
    _save(fig, stem, fmt, pd.DataFrame(rows))
    written.append(stem)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.8))
    for path, df, d, shapes in runs:
        L = [s.L for s in shapes]
        a1.errorbar(L, [s.height for s in shapes], yerr=[s.height_err for s in shapes],
                    fmt="o-", ms=4, capsize=2, label=d.describe())
        a2.errorbar(L, [s.width for s in shapes], yerr=[s.width_err for s in shapes],
                    fmt="o-", ms=4, capsize=2, label=d.describe())
    for ax, name in ((a1, r"peak height of $\langle m_2\rangle/\langle m_1\rangle$"),
                     (a2, "peak half width in $\\gamma$")):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("L")
        ax.set_ylabel(name)
    a1.legend(fontsize=7)
    stem = os.path.join(out, "crossover_peak_shape")
    _save(fig, stem, fmt, pd.DataFrame(rows))
    written.append(stem)

    path, df, d, shapes = runs[0]
    try:
        curves, res = sigma_collapse(summary(df, n_boot=n_boot), shapes)
    except ValueError:
        curves = None
    if curves:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        colors = _sizes_colors([c[0] for c in curves])
        crows = []
        for L, g, r, dr in curves:
            X, Y, dY = peak_scale(L, g, r, dr, res.params)
            ax.errorbar(X, Y, yerr=dY, fmt="o-", ms=3, capsize=2, color=colors[L],
                        label=f"L = {L}")
            crows.append(pd.DataFrame({"L": L, "gamma": g, "sigma_c": r, "x": X, "y": Y}))
        p, e = res.params, res.errors
        ax.set_xlabel(r"$(\gamma - \gamma_c) L^{1/\nu}$")
        ax.set_ylabel(r"$L^{-b}\,\sigma_c$")
        ax.set_title(f"{d.describe()}: $\\gamma_c$ = {p[0]:.3f}$\\pm${e[0]:.3f}, 1/$\\nu$ = "
                     f"{p[1]:.2f}$\\pm${e[1]:.2f}, b = {p[2]:.3f}$\\pm${e[2]:.3f}", fontsize=8)
        ax.legend(fontsize=7)
        stem = os.path.join(out, "crossover_sigma_collapse")
        _save(fig, stem, fmt, pd.concat(crows, ignore_index=True).assign(**res.as_dict()))
        written.append(stem)

    frames = []
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for path, df, d, shapes in runs:
        frame, fits = gls_bursts(load_histograms(path, "avalanche_size", df), df, d)
        if not len(frame):
            continue
        L = int(frame["L"].max())
        f = frame[frame["L"] == L]
        fibers = float(df[(df["gamma"] == 0.0) & (df["L"] == L)]["N"].sum())
        s, D, dD = log_binned(f["s"].to_numpy(), f["observed"].to_numpy(), 1)
        line = ax.errorbar(s, D / fibers, yerr=dD / fibers, fmt="o", ms=3, capsize=2,
                           label=f"{d.describe()}, L = {L}")
        x2, dof, pval, _ = fits[L]
        ax.plot(f["s"], f["expected"] / fibers, "-", lw=1, color=line[0].get_color(),
                label=f"Hemmer-Hansen, $\\chi^2$/dof = {x2 / dof:.2g}")
        frames.append(frame.assign(distribution=d.describe(), file=os.path.basename(path)))
    if frames:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("avalanche size s")
        ax.set_ylabel(r"$D(s)/N$ at $\gamma = 0$")
        ax.legend(fontsize=6)
        stem = os.path.join(out, "crossover_gls_bursts")
        _save(fig, stem, fmt, pd.concat(frames, ignore_index=True))
        written.append(stem)
    else:
        plt.close(fig)
    return written
