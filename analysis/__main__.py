"""fbm-analysis: the paper's numbers and figures from a campaign file.

Thin functions over the library; every error is one line and a non-zero exit code.
"""
import argparse
import math
import os
import sys


def _peak_window(text):
    """--peak-window: a positive, finite width in gamma."""
    try:
        w = float(text)
    except ValueError:
        w = math.nan
    if not 0 < w < math.inf:
        raise argparse.ArgumentTypeError(f"needs a positive number (a width in gamma), not "
                                         f"{text!r}")
    return w


def _parabola(window):
    """How the report names the parabola's points."""
    return "5 points" if window is None else f"the points within {window:g} of the maximum"


def _parser():
    p = argparse.ArgumentParser(
        prog="fbm-analysis",
        description="Analyse an fbmsweep campaign file: per-(gamma, L) summary, the crossover "
                    "(gamma* of the m2/m1 peak, alpha, tau), and the paper's figures.")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap resamples for error bars (default 1000)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    s = sub.add_parser("summary", help="per (gamma, L): sigma_c, broken fraction, moments")
    s.add_argument("file")
    s.add_argument("--csv", metavar="OUT", help="also write the table as CSV")
    s.add_argument("--exclude-largest", action="store_true",
                   help="moments without each realization's largest cluster")
    s = sub.add_parser("crossover",
                       help="gamma* per L and pooled, its L -> infinity limit, the peak's height "
                            "and width against L, alpha(gamma), tau, GLS bursts; several files "
                            "(one per threshold distribution) give gamma* per distribution")
    s.add_argument("file", nargs="+")
    s.add_argument("--out", metavar="DIR", help="also write the crossover figures with CSVs")
    s.add_argument("--format", choices=("png", "pdf"), default="png")
    s.add_argument("--peak-window", type=_peak_window, default=None, metavar="W",
                   help="fit the parabola through the m2/m1 maximum to the grid points within "
                        "W of it in gamma (default: two points each side, which on the "
                        "reproduction's grid of step 0.1 is W = 0.2). docs/CROSSOVER.md uses "
                        "0.2; keep W inside the peak's half width")
    s = sub.add_parser("reproduce", help="Markdown table: the paper's numbers against ours")
    s.add_argument("file")
    s = sub.add_parser("figures", help="Figs. 1-6, 8 and the FSS collapses, with CSVs")
    s.add_argument("file")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--format", choices=("png", "pdf"), default="png")
    return p


def main_summary(args):
    import pandas as pd

    from .load import load_realizations
    from .stats import summary
    t = summary(load_realizations(args.file), exclude_largest=args.exclude_largest,
                n_boot=args.bootstrap)
    cols = ["gamma", "L", "n", "sigma_c", "sigma_c_err", "broken_fraction",
            "broken_fraction_err", "m0", "m1", "m2_over_m1", "m2_over_m1_err"]
    with pd.option_context("display.max_rows", None, "display.width", 160):
        print(t[cols].to_string(index=False, float_format=lambda x: f"{x:.5g}"))
    if args.csv:
        t.to_csv(args.csv, index=False)
        print(f"written {args.csv}")
    return 0


def crossover_report(path, n_boot=1000, window=None):
    """The text of `fbm-analysis crossover`: gamma*, alpha(gamma), tau around gamma*; gamma* from
    the parabola through the maximum and two grid points each side, or those within
    ``window`` of it."""
    from .fits import fit_powerlaw, fit_sigma_lnN, peak_position
    from .load import campaign_disorder, load_histograms, load_realizations
    from .stats import summary
    df = load_realizations(path)
    disorder = campaign_disorder(path)
    lines = []
    peaks = peak_position(df, n_boot=n_boot, window=window)
    lines.append(f"position gamma* of the maximum of <m2>/<m1> (parabola through "
                 f"{_parabola(window)}; bootstrap over realizations):")
    for p in peaks:
        name = f"L = {p.L}" if p.L != "pooled" else "pooled"
        lines.append(f"  {name:>10}: gamma* = {p.gamma_star:.3f} +- {p.err:.3f}   "
                     f"95% [{p.low:.3f}, {p.high:.3f}]")
    t = summary(df, n_boot=n_boot)
    fits = fit_sigma_lnN(t)
    if len(fits):
        lines.append("sigma_c(N) = sigma_inf + alpha / ln N, per gamma:")
        for _, r in fits.iterrows():
            lines.append(f"  gamma = {r.gamma:5.3g}: alpha = {r.alpha:8.4f} +- {r.alpha_err:.4f}"
                         f",  sigma_inf = {r.sigma_inf:.4f} +- {r.sigma_inf_err:.4f}"
                         f"  ({int(r.n_sizes)} sizes)")
        gls = fits[fits["gamma"] == 0.0]
        form = ("(rho e)^(-1/rho)" if disorder.distribution == "weibull"
                else "max x (1 - P(x))")
        if len(gls):
            lines.append(f"  GLS check: sigma_inf(gamma=0) = {gls.sigma_inf.iloc[0]:.4f} +- "
                         f"{gls.sigma_inf_err.iloc[0]:.4f} vs {form} = "
                         f"{disorder.gls_strength():.5f}")
    else:
        lines.append("sigma_c(N): needs at least two sizes L")
    L = int(df["L"].max())
    hists = load_histograms(path, "avalanche_size", df)
    g_star = peaks[-1].gamma_star
    lines.append(f"avalanche exponent tau at L = {L} (discrete MLE, s_min by KS; "
                 f"gamma* = {g_star:.2f}):")
    for (gamma, LL), (v, c) in sorted(hists.items()):
        if LL != L:
            continue
        side = "below" if gamma < g_star else "above"
        try:
            fit = fit_powerlaw(v, c, n_boot=min(n_boot, 50))
            lines.append(f"  gamma = {gamma:5.3g} ({side} gamma*): tau = {fit.tau:.3f} +- "
                         f"{fit.tau_err:.3f}  (s_min = {fit.s_min}, {fit.n_tail} avalanches, "
                         f"KS = {fit.ks:.3f})")
        except ValueError as exc:
            lines.append(f"  gamma = {gamma:5.3g}: {exc}")
    return "\n".join(lines)


def beyond_report(path, n_boot=1000, window=None):
    """The part of `fbm-analysis crossover` beyond the paper: the peak's shape against L, the
    limit gamma*_inf, sigma_c near gamma* in scaling form, and the GLS bursts."""
    from .crossover import fit_gamma_inf, gls_bursts, peak_shapes, power_of_L, sigma_collapse
    from .load import campaign_disorder, load_histograms, load_realizations
    from .stats import summary
    df = load_realizations(path)
    disorder = campaign_disorder(path)
    lines = [f"beyond the paper ({disorder.describe()}):"]
    shapes = peak_shapes(df, n_boot=n_boot, window=window)
    if not shapes:
        return "\n".join(lines + ["  the peak needs three gamma values or more at some L"])
    lines.append("  peak of <m2>/<m1> per L (bootstrap over realizations; half width at half "
                 f"height of the parabola through {_parabola(window)}):")
    lines.append(f"  {'L':>6} {'n':>5}  {'gamma*':>16}  {'height':>18}  {'half width':>16}")
    for sh in shapes:
        lines.append(f"  {sh.L:>6} {sh.n:>5}  {sh.gamma_star:7.3f} +- {sh.gamma_star_err:5.3f}"
                     f"  {sh.height:8.4g} +- {sh.height_err:6.2g}  {sh.width:6.3f} +- "
                     f"{sh.width_err:5.3f}")
    try:
        fit = fit_gamma_inf(shapes)
    except ValueError as exc:
        fit = None
        lines.append(f"  gamma*(L) for L -> infinity: {exc}")
    if fit is not None:
        if fit.pinned:
            lines.append(f"  gamma*(L) = gamma*_inf + a L^(-1/nu): gamma*_inf = "
                         f"{fit.gamma_inf:.3f} +- {fit.gamma_inf_err:.3f}, 1/nu = "
                         f"{fit.inv_nu:.2f} +- {fit.inv_nu_err:.2f} (chi2/dof {fit.chi2:.2g})")
        else:
            lines.append(f"  gamma*(L) = gamma*_inf + a L^(-1/nu): the data cannot pin nu "
                         f"({fit.why})")
        fixed = ", ".join(f"1/nu = {k:g}: {b:.3f} +- {db:.3f} (chi2/dof {red:.2g})"
                          for k, (b, db, red) in fit.fixed.items())
        lines.append(f"    gamma*_inf with 1/nu fixed: {fixed}")
    if len(shapes) >= 2:
        L = [sh.L for sh in shapes]
        k, dk, red = power_of_L(L, [sh.height for sh in shapes],
                                [sh.height_err for sh in shapes])
        lines.append(f"  peak height ~ L^k: k = {k:.3f} +- {dk:.3f} (chi2/dof {red:.2g}; k > 0 "
                     "at a critical point, 0 at a crossover)")
        k, dk, red = power_of_L(L, [sh.width for sh in shapes], [sh.width_err for sh in shapes])
        lines.append(f"  peak half width ~ L^k: k = {k:.3f} +- {dk:.3f} (chi2/dof {red:.2g}; "
                     "-1/nu < 0 at a critical point)")
    t = summary(df, n_boot=n_boot)
    try:
        curves, res = sigma_collapse(t, shapes)
        p, e = res.params, res.errors
        lines.append(f"  sigma_c = L^b F((gamma - gamma_c) L^(1/nu)) within 0.3 of gamma*: "
                     f"gamma_c = {p[0]:.3f} +- {e[0]:.3f}, 1/nu = {p[1]:.2f} +- {e[1]:.2f}, "
                     f"b = {p[2]:.3f} +- {e[2]:.3f} (S = {res.quality:.2g}, {len(curves)} sizes)")
    except ValueError as exc:
        lines.append(f"  sigma_c scaling form: {exc}")
    hists = load_histograms(path, "avalanche_size", df)
    _, fits = gls_bursts(hists, df, disorder)
    for L, (x2, dof, pval, (s0, s1)) in sorted(fits.items()):
        lines.append(f"  GLS bursts, gamma = 0, L = {L}, against Hemmer-Hansen for "
                     f"{disorder.describe()}: chi2/dof = {x2 / dof:.3g} ({dof} sizes s = "
                     f"{s0} .. {s1}, p = {pval:.3g})")
    return "\n".join(lines)


def disorder_table(paths, n_boot=1000, window=None):
    """gamma* per threshold distribution: one line per campaign file."""
    from .crossover import fit_gamma_inf, peak_shapes
    from .fits import peak_position
    from .load import campaign_disorder, load_realizations
    lines = ["gamma* per threshold distribution (bootstrap errors):",
             f"  {'distribution':<32} {'largest L':>9}  {'gamma*(largest L)':>17}  "
             f"{'pooled gamma*':>15}  {'gamma*_inf (1/nu = 1)':>21}"]
    for path in paths:
        df = load_realizations(path)
        d = campaign_disorder(path)
        peaks = peak_position(df, n_boot=n_boot, window=window)
        shapes = peak_shapes(df, n_boot=n_boot, window=window)
        inf = "-"
        try:
            b, db, _ = fit_gamma_inf(shapes).fixed[1.0]
            inf = f"{b:.3f} +- {db:.3f}"
        except ValueError:          # fewer than two sizes with an error
            pass
        big = peaks[-2]
        lines.append(f"  {d.describe():<32} {big.L:>9}  {big.gamma_star:8.3f} +- {big.err:.3f}"
                     f"  {peaks[-1].gamma_star:6.3f} +- {peaks[-1].err:.3f}  {inf:>21}")
    return "\n".join(lines)


def main_crossover(args):
    w = args.peak_window
    for k, path in enumerate(args.file):
        if len(args.file) > 1:
            print(("\n" if k else "") + f"== {path}")
        print(crossover_report(path, args.bootstrap, w))
        print(beyond_report(path, args.bootstrap, w))
    if len(args.file) > 1:
        print()
        print(disorder_table(args.file, args.bootstrap, w))
    if args.out:
        from .figures import crossover_figures
        os.makedirs(args.out, exist_ok=True)
        for stem in crossover_figures(args.file, args.out, args.format, args.bootstrap,
                                      w):
            print(f"written {stem}.{args.format} and {stem}.csv")
    return 0


def main_reproduce(args):
    from .reproduction import reproduction_table
    print(reproduction_table(args.file, args.bootstrap))
    return 0


def main_figures(args):
    from .figures import FIGURES, Data, MissingData
    data = Data.load(args.file, n_boot=args.bootstrap)
    os.makedirs(args.out, exist_ok=True)
    made = 0
    for name, make in FIGURES.items():
        stem = os.path.join(args.out, name)
        try:
            make(data, stem, args.format)
        except MissingData as exc:
            print(f"skipped {name}: {exc}", file=sys.stderr)
            continue
        made += 1
        print(f"written {stem}.{args.format} and {stem}.csv")
    if not made:
        print("fbm-analysis: error: the campaign has too little data for any figure",
              file=sys.stderr)
        return 1
    return 0


def main(argv=None):
    """Entry point of ``fbm-analysis`` and ``python -m analysis``; returns the exit code."""
    args = _parser().parse_args(argv)
    from .load import CampaignFileError
    handler = {"summary": main_summary, "crossover": main_crossover,
               "reproduce": main_reproduce, "figures": main_figures}[args.command]
    try:
        code = handler(args)
        sys.stdout.flush()
        return code
    except CampaignFileError as exc:
        print(f"fbm-analysis: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:          # `fbm-analysis ... | head -1`: leave quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
