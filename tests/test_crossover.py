"""The crossover analysis beyond the paper (analysis/crossover.py) on answers known exactly:
a planted parabola per L whose vertex, height and width follow chosen laws in L; gamma*(L)
points on an exact power law; Hemmer-Hansen counts drawn from the law itself; and the
`crossover` command over several files, one per distribution."""
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import analysis
import sim
from analysis.crossover import (FIXED_INV_NU, PeakShape, fit_gamma_inf, gls_bursts,
                                peak_shapes, power_of_L)
from analysis.load import load_realizations

GAMMAS = np.round(np.arange(1.6, 2.81, 0.05), 10)


def _vertex(L):
    return 2.3 - 6.0 / L                    # gamma*_inf = 2.3, 1/nu = 1


def _planted(Ls, realizations=6, height_power=0.5, width_power=-0.5):
    """m2 = m1 (h - c (gamma - g*)^2) exactly (two m1 values and a skew that cancels in the
    ratio of averages): height h = 5 L^height_power, half width w = L^width_power / 2."""
    rows = []
    for L in Ls:
        h = 5.0 * L ** height_power
        w = 0.5 * L ** width_power
        c = h / (2 * w * w)
        for g in GAMMAS:
            ratio = h - c * (g - _vertex(L)) ** 2
            for r in range(realizations):
                m1 = 1000 if r % 2 == 0 else 10
                e = 50.0 * (g - 1.6) * (1 if r % 2 == 0 else -1)
                rows.append({"gamma": g, "L": L, "realization": r, "m0": 1, "m1": m1,
                             "m2": m1 * ratio + e, "largest_cluster": m1, "sigma_c": 0.3,
                             "broken_fraction": 0.5, "n_avalanches": 1, "N": L * L})
    return pd.DataFrame(rows)


def test_peak_shape_recovers_vertex_height_and_width():
    Ls = (65, 129, 257, 513)
    shapes = peak_shapes(_planted(Ls), n_boot=50)
    for sh in shapes:
        assert sh.gamma_star == pytest.approx(_vertex(sh.L), abs=1e-9)
        assert sh.height == pytest.approx(5.0 * sh.L ** 0.5, rel=1e-9)
        assert sh.width == pytest.approx(0.5 * sh.L ** -0.5, rel=1e-9)
    k, dk, _ = power_of_L([s.L for s in shapes], [s.height for s in shapes],
                          [0.01 * s.height for s in shapes])
    assert k == pytest.approx(0.5, abs=1e-9)
    k, dk, _ = power_of_L([s.L for s in shapes], [s.width for s in shapes],
                          [0.01 * s.width for s in shapes])
    assert k == pytest.approx(-0.5, abs=1e-9)


def test_peak_shapes_agree_with_peak_position():
    df = _planted((65, 129), realizations=8)
    rng = np.random.default_rng(3)
    df["m2"] = df["m2"] * (1 + 0.05 * rng.standard_normal(len(df)))     # some scatter
    shapes = peak_shapes(df, n_boot=200, seed=4)
    fits = analysis.peak_position(df, n_boot=200, seed=4)
    for sh, f in zip(shapes, fits):
        assert sh.L == f.L and sh.gamma_star == f.gamma_star
        assert sh.gamma_star_err == pytest.approx(f.err, rel=1e-12)


def _shapes(Ls, values, errs, seed=0, n_boot=400):
    rng = np.random.default_rng(seed)
    return [PeakShape(L, 10, v, e, 1.0, 0.1, 0.1, 0.01, v + e * rng.standard_normal(n_boot))
            for L, v, e in zip(Ls, values, errs)]


def test_gamma_inf_from_exact_power_law():
    Ls = np.array([65, 129, 257, 513, 1025])
    g = 2.3 - 6.0 * Ls ** -0.8
    fit = fit_gamma_inf(_shapes(Ls, g, np.full(5, 1e-4)))
    assert fit.pinned, fit.why
    assert fit.gamma_inf == pytest.approx(2.3, abs=1e-6)
    assert fit.inv_nu == pytest.approx(0.8, abs=1e-4)
    assert 0 < fit.gamma_inf_err < 0.01
    assert set(fit.fixed) == set(FIXED_INV_NU)


def test_gamma_inf_says_when_nu_is_not_pinned():
    Ls = np.array([129, 257, 513, 1025])
    rng = np.random.default_rng(1)
    g = 2.23 + 0.01 * rng.standard_normal(4)          # flat within errors of 0.01
    fit = fit_gamma_inf(_shapes(Ls, g, np.full(4, 0.01)))
    assert not fit.pinned and "do not pin" in fit.why
    b, db, _ = fit.fixed[1.0]
    assert b == pytest.approx(2.23, abs=0.03) and 0.005 < db < 0.05
    three = fit_gamma_inf(_shapes(Ls[:3], g[:3], np.full(3, 0.01)))
    assert not three.pinned and "no degree of freedom" in three.why


def _gls_frame(d, L, n, counts_of):
    rows = [{"gamma": 0.0, "L": L, "realization": r, "N": L * L} for r in range(n)]
    s = np.arange(1, 200)
    return pd.DataFrame(rows), {(0.0, L): (s, counts_of(s))}


@pytest.mark.parametrize("d", [sim.Disorder("weibull", 2.0), sim.Disorder("uniform")],
                         ids=["weibull2", "uniform"])
def test_gls_bursts_chi2_accepts_the_law_and_rejects_another(d):
    L, n = 257, 40
    fibers = L * L * n
    rng = np.random.default_rng(2)
    df, hists = _gls_frame(d, L, n, lambda s: rng.poisson(
        sim.gls_burst_distribution(d, s) * fibers))
    frame, fits = gls_bursts(hists, df, d)
    x2, dof, p, (s0, s1) = fits[L]
    assert s0 == 1 and s1 >= 20 and dof == s1
    assert p > 1e-3, (x2, dof)
    assert frame["expected"].iloc[0] == pytest.approx(
        sim.gls_burst_distribution(d, [1])[0] * fibers)
    other = sim.Disorder("weibull", 5.0)                     # the wrong law is rejected
    _, bad = gls_bursts(hists, df, other)
    assert bad[L][2] < 1e-10


def test_crossover_cli_over_files_of_two_distributions(tmp_path):
    """Two tiny real campaigns, Weibull and uniform, through `fbm-analysis crossover A B
    --out DIR`: per-file sections, the table per distribution, figures with CSVs."""
    from conftest import run_campaign_cli, write_spec
    paths = []
    for name, model in (("w", "{distribution: weibull, rho: 2.0}"),
                        ("u", "{distribution: uniform, low: 0.0, high: 1.0}")):
        spec = write_spec(str(tmp_path), name=name, gamma="[0.0, 1.0, 1.5, 2.0, 2.5, 3.0]",
                          L="[9, 17]", realizations="{9: 6, 17: 4}", maps=0, model=model)
        run_campaign_cli("run", spec, check=0)
        paths.append(str(tmp_path / f"{name}.h5"))
    p = subprocess.run([sys.executable, "-m", "analysis", "--bootstrap", "50", "crossover",
                        *paths, "--out", str(tmp_path / "figs")], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "beyond the paper (Weibull rho = 2, sigma0 = 1):" in out
    assert "beyond the paper (uniform [0, 1)):" in out
    assert "vs max x (1 - P(x)) = 0.25000" in out and "vs (rho e)^(-1/rho) = 0.42888" in out
    assert re.search(r"GLS bursts, gamma = 0, L = 17, against Hemmer-Hansen for uniform "
                     r"\[0, 1\): chi2/dof = [\d.]+", out)
    table = out[out.index("gamma* per threshold distribution"):]
    assert "Weibull rho = 2, sigma0 = 1" in table and "uniform [0, 1)" in table
    for stem in ("crossover_gamma_star", "crossover_peak_shape", "crossover_gls_bursts"):
        assert (tmp_path / "figs" / f"{stem}.png").stat().st_size > 1000
        csv = pd.read_csv(tmp_path / "figs" / f"{stem}.csv")
        assert len(csv) > 0
    stars = pd.read_csv(tmp_path / "figs" / "crossover_gamma_star.csv")
    assert sorted(stars["distribution"].unique()) == ["Weibull rho = 2, sigma0 = 1",
                                                      "uniform [0, 1)"]
    assert "parabola through 5 points" in out
    # --peak-window sets the parabola's points for every gamma* of the command: within 0.5 of
    # the maximum on this grid of step 0.5 is one point each side, not two
    p = subprocess.run([sys.executable, "-m", "analysis", "--bootstrap", "50", "crossover",
                        paths[0], "--peak-window", "0.5", "--out", str(tmp_path / "figs3")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "parabola through the points within 0.5 of the maximum" in p.stdout
    assert "parabola through 5" not in p.stdout
    three = pd.read_csv(tmp_path / "figs3" / "crossover_gamma_star.csv")
    want = peak_shapes(load_realizations(paths[0]), n_boot=50, half_width=1)
    assert three["gamma_star"].tolist() == pytest.approx([s.gamma_star for s in want])
    five = stars[stars["file"] == "w.h5"]["gamma_star"].to_numpy()
    assert not np.allclose(five, three["gamma_star"].to_numpy())


def test_a_peak_window_in_gamma_picks_the_points_within_it():
    """window = W takes the grid points within W of the grid maximum, whatever the spacing:
    on a grid of step 0.1 around the top, W = 0.2 is the default two points each side, and
    on a grid of step 0.05, W = 0.2 is four each side."""
    from analysis.fits import peak_shape
    coarse = np.round(np.arange(1.5, 3.01, 0.1), 10)
    fine = np.round(np.arange(1.5, 3.01, 0.05), 10)
    skew = lambda g: 20 - 30 * (g - 2.2) ** 2 + 25 * (g - 2.2) ** 3      # noqa: E731
    assert peak_shape(coarse, skew(coarse), window=0.2) == peak_shape(coarse, skew(coarse))
    assert (peak_shape(fine, skew(fine), window=0.2)
            == peak_shape(fine, skew(fine), half_width=4))
    assert peak_shape(fine, skew(fine), window=0.2) != peak_shape(fine, skew(fine))


@pytest.mark.parametrize("bad", ["0", "-0.1", "inf", "wide"])
def test_peak_window_must_be_a_positive_width(bad, tmp_path):
    p = subprocess.run([sys.executable, "-m", "analysis", "crossover", "missing.h5",
                        "--peak-window", bad], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert f"--peak-window: needs a positive number (a width in gamma), not '{bad}'" in p.stderr


def test_sizes_without_an_error_are_left_out_of_the_fit():
    """A size with one realization (a campaign still running) has no bootstrap error: the fit
    goes on without it, and with fewer than two sizes left says so."""
    Ls = np.array([129, 257, 513])
    shapes = _shapes(Ls, 2.3 - 6.0 / Ls, np.array([1e-3, 1e-3, 0.0]))
    fit = fit_gamma_inf(shapes)
    assert not fit.pinned and "two sizes" in fit.why
    assert fit.gamma_inf == pytest.approx(2.3, abs=1e-6)           # the 1/L line of the two
    with pytest.raises(ValueError, match="at least two sizes"):
        fit_gamma_inf(shapes[1:])
