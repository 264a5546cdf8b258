"""Finite-size-scaling collapses by minimising the Houdayer-Hartmann quality S.

Houdayer & Hartmann, Phys. Rev. B 70, 014418 (2004). Curves y_L(x) of several sizes L are
scaled, (x, y, dy) -> (X, Y, dY), by a transformation with a few parameters; S is the mean of
(Y_ij - M_ij)^2 / (dY_ij^2 + dM_ij^2) over every scaled point that the other sizes enclose,
where M is the master curve at X_ij estimated by a weighted straight line through the two
enclosing points of every other size. S ~ 1 for a collapse within the errors. The parameters
minimise S (Nelder-Mead); the error of each is the half-width of the interval in which S stays
below S_min + 1 along that parameter, the others held at their optimum (HH's convention).

(``fssa`` on PyPI does this too, but is broken with NumPy 2.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


@dataclass
class Collapse:
    """The best collapse: parameters, their errors, S at the minimum, points that overlapped."""

    params: np.ndarray
    errors: np.ndarray
    quality: float
    n_overlap: int
    names: tuple

    def as_dict(self):
        out = {n: float(p) for n, p in zip(self.names, self.params)}
        out.update({f"{n}_err": float(e) for n, e in zip(self.names, self.errors)})
        out.update(quality=self.quality, n_overlap=self.n_overlap)
        return out


def quality(curves, scale, params, min_overlap=5):
    """Houdayer-Hartmann S of the curves scaled with ``params``; (S, number of terms).

    ``curves`` is a list of (L, x, y, dy) with x ascending; ``scale(L, x, y, dy, params)``
    returns (X, Y, dY). S is +inf when fewer than ``min_overlap`` points overlap.
    """
    scaled = []
    for L, x, y, dy in curves:
        X, Y, dY = scale(L, np.asarray(x, float), np.asarray(y, float),
                         np.asarray(dy, float), params)
        order = np.argsort(X)
        scaled.append((X[order], Y[order], dY[order]))
    total, n = 0.0, 0
    for i, (Xi, Yi, dYi) in enumerate(scaled):
        K = np.zeros_like(Xi)
        Kx = np.zeros_like(Xi)
        Ky = np.zeros_like(Xi)
        Kxx = np.zeros_like(Xi)
        Kxy = np.zeros_like(Xi)
        covered = np.zeros(len(Xi), dtype=bool)
        for k, (Xk, Yk, dYk) in enumerate(scaled):
            if k == i or len(Xk) < 2:
                continue
            j = np.searchsorted(Xk, Xi, side="right") - 1
            inside = (j >= 0) & (j < len(Xk) - 1)
            j = np.clip(j, 0, len(Xk) - 2)
            for jj in (j, j + 1):
                w = np.where(inside, 1.0 / dYk[jj] ** 2, 0.0)
                K += w
                Kx += w * Xk[jj]
                Ky += w * Yk[jj]
                Kxx += w * Xk[jj] ** 2
                Kxy += w * Xk[jj] * Yk[jj]
            covered |= inside
        delta = K * Kxx - Kx ** 2
        ok = covered & (delta > 0)
        if not ok.any():
            continue
        x = Xi[ok]
        d = delta[ok]
        M = (Kxx[ok] * Ky[ok] - Kx[ok] * Kxy[ok]) / d + x * (K[ok] * Kxy[ok] - Kx[ok] * Ky[ok]) / d
        dM2 = (Kxx[ok] - 2 * x * Kx[ok] + x * x * K[ok]) / d
        total += float(np.sum((Yi[ok] - M) ** 2 / (dYi[ok] ** 2 + dM2)))
        n += int(ok.sum())
    if n < min_overlap:
        return np.inf, n
    return total / n, n


def collapse(curves, scale, start, names, *, step=None, min_overlap=5) -> Collapse:
    """Find the parameters of the best collapse, starting from ``start``."""
    start = np.asarray(start, dtype=float)
    step = np.full(len(start), 0.1) if step is None else np.asarray(step, float)

    def S(p):
        return quality(curves, scale, p, min_overlap)[0]

    simplex = np.vstack([start] + [start + np.eye(len(start))[k] * step[k]
                                   for k in range(len(start))])
    res = minimize(S, start, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-7,
                            "maxiter": 4000})
    best = res.x
    s_min, n = quality(curves, scale, best, min_overlap)
    errors = np.array([_half_width(S, best, k, s_min, step[k]) for k in range(len(best))])
    return Collapse(params=best, errors=errors, quality=float(s_min), n_overlap=n,
                    names=tuple(names))


def _half_width(S, best, k, s_min, step):
    """Half the width of {p_k : S <= S_min + 1} around the optimum (others fixed); NaN when
    S stays below S_min + 1 over a hundred steps (the parameter is not constrained)."""
    def above(delta):
        p = best.copy()
        p[k] += delta
        return not S(p) <= s_min + 1.0        # +inf (no overlap left) counts as above

    edges = []
    for sign in (-1.0, 1.0):
        lo, hi = 0.0, step * 0.01
        while not above(sign * hi):
            lo, hi = hi, 2 * hi
            if hi > 100 * step:
                return np.nan
        for _ in range(60):                     # bisection: S may jump to +inf
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if above(sign * mid) else (mid, hi)
        edges.append(0.5 * (lo + hi))
    return 0.5 * (edges[0] + edges[1])


# --- the two collapses of the paper ---------------------------------------------------------

def log_binned(values, counts, n_realizations, bins_per_decade=8):
    """Density D(s) per realization on logarithmic bins: (s centres, D, dD from Poisson)."""
    values = np.asarray(values, float)
    counts = np.asarray(counts, float)
    top = np.log10(values.max() + 1) if len(values) else 0
    edges = np.unique(np.floor(np.logspace(0, top, int(bins_per_decade * top) + 2)))
    n, _ = np.histogram(values, bins=edges, weights=counts)
    width = np.diff(edges)
    centre = np.sqrt(edges[:-1] * np.maximum(edges[1:] - 1, edges[:-1]))
    keep = n > 0
    D = n / width / n_realizations
    dD = np.sqrt(n) / width / n_realizations
    return centre[keep], D[keep], dD[keep]


def avalanche_scale(L, s, D, dD, params):
    """D(s; L) = L^-beta f(s / L^Dexp): in logs, X = ln s - Dexp ln L, Y = ln D + beta ln L."""
    beta, dexp = params
    return (np.log(s) - dexp * np.log(L), np.log(D) + beta * np.log(L), dD / D)


def peak_scale(L, gamma, r, dr, params):
    """m2/m1 near its peak: r(gamma, L) = L^a g((gamma - gamma_c) L^(1/nu))."""
    gamma_c, inv_nu, a = params
    f = L ** (-a)
    return ((gamma - gamma_c) * L ** inv_nu, r * f, dr * f)
