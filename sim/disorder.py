"""The threshold distributions of SPEC: Weibull (the paper's) and uniform.

A :class:`Disorder` validates its parameters (refusing any that could let a threshold
overflow), draws the N thresholds of a realization from the first N doubles u of
``numpy.random.default_rng(seed)`` by inverse transform (the same u for every distribution, so
realization r of size L is coupled across distributions), and knows its law: P(x), p(x), and
the GLS strength max_x x (1 - P(x)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Thresholds (and Weibull scales) must lie in [0, THRESHOLD_MAX]: loads are sums of up to
#: N thresholds scaled by kernel ratios, and must stay far from double precision's overflow.
THRESHOLD_MAX = 1e100
#: Smallest Weibull scale: below it thresholds approach subnormal numbers and lose precision.
SIGMA0_MIN = 1e-100
#: The largest -log(1 - u) the inverse transform can meet: u <= 1 - 2**-53.
X_MAX = 53 * math.log(2.0)
DISTRIBUTIONS = ("weibull", "uniform")
#: The parameters that mean something for each distribution, in spec order.
PARAMETERS = {"weibull": ("rho", "sigma0"), "uniform": ("low", "high")}


class DisorderError(ValueError):
    """Parameters of a threshold distribution that cannot be run; ``key`` names the one."""

    def __init__(self, key, message):
        super().__init__(message)
        self.key = key


def _number(key, value, *, positive=False):
    if isinstance(value, bool):
        raise DisorderError(key, f"{key} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DisorderError(key, f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (positive and v <= 0.0):
        raise DisorderError(key, f"{key} must be a finite number{' > 0' if positive else ''}, "
                                 f"got {value!r}")
    return v


@dataclass(frozen=True)
class Disorder:
    """A threshold distribution: ``weibull`` (shape ``rho``, scale ``sigma0``; P(x) = 1 -
    exp(-(x/sigma0)^rho)) or ``uniform`` on [``low``, ``high``). The parameters of the other
    distribution are ignored (and kept at their defaults)."""

    distribution: str = "weibull"
    rho: float = 2.0
    sigma0: float = 1.0
    low: float = 0.0
    high: float = 1.0

    def __post_init__(self):
        if self.distribution not in DISTRIBUTIONS:
            raise DisorderError("distribution", f"distribution must be one of "
                                f"{', '.join(DISTRIBUTIONS)}, got {self.distribution!r}")
        if self.distribution == "weibull":
            rho = _number("rho", self.rho, positive=True)
            sigma0 = _number("sigma0", self.sigma0, positive=True)
            if sigma0 < SIGMA0_MIN or sigma0 > THRESHOLD_MAX:
                raise DisorderError("sigma0", f"sigma0 must be between {SIGMA0_MIN:g} and "
                                    f"{THRESHOLD_MAX:g} (thresholds scale with it), got "
                                    f"{self.sigma0!r}")
            log10_max = math.log10(sigma0) + math.log10(X_MAX) / rho
            if log10_max > math.log10(THRESHOLD_MAX):
                rho_min = math.log10(X_MAX) / (math.log10(THRESHOLD_MAX) - math.log10(sigma0))
                raise DisorderError(
                    "rho", f"rho = {self.rho!r} with sigma0 = {sigma0!r} gives thresholds up "
                    f"to about 1e{log10_max:.0f}, more than the {THRESHOLD_MAX:g} the load "
                    f"arithmetic can carry; use rho >= {rho_min:.3g}")
            object.__setattr__(self, "rho", rho)
            object.__setattr__(self, "sigma0", sigma0)
        else:
            low = _number("low", self.low)
            high = _number("high", self.high)
            if low < 0.0:
                raise DisorderError("low", f"low must be >= 0 (thresholds are), got "
                                           f"{self.low!r}")
            if not high > low:
                raise DisorderError("high", f"high must be > low = {low!r}, got {self.high!r}")
            if high > THRESHOLD_MAX:
                raise DisorderError("high", f"high must be <= {THRESHOLD_MAX:g} (the load "
                                            f"arithmetic would overflow), got {self.high!r}")
            object.__setattr__(self, "low", low)
            object.__setattr__(self, "high", high)

    # -- drawing -------------------------------------------------------------------------------
    def from_uniform(self, u):
        """Thresholds from uniform numbers u in [0, 1), by inverse transform (SPEC)."""
        if self.distribution == "weibull":
            # By the C library on every CPU (numpy's log1p and power depend on it: sim.libm),
            # imported here: a spec is checked against this module without numba.
            from .libm import weibull_from_uniform
            return weibull_from_uniform(u, self.sigma0, self.rho)
        return self.low + (self.high - self.low) * u

    def thresholds(self, L, seed):
        """float64[L*L]: the thresholds of realization ``seed``, site order i = y*L + x."""
        return self.from_uniform(np.random.default_rng(seed).random(L * L))

    # -- the law -------------------------------------------------------------------------------
    def cdf(self, x):
        """P(x), the fraction of thresholds below x."""
        x = np.asarray(x, dtype=float)
        if self.distribution == "weibull":
            return -np.expm1(-(np.maximum(x, 0.0) / self.sigma0) ** self.rho)
        return np.clip((x - self.low) / (self.high - self.low), 0.0, 1.0)

    def pdf(self, x):
        """p(x) = P'(x) (for Weibull at x = 0: infinite for rho < 1, 1/sigma0 for rho = 1)."""
        x = np.asarray(x, dtype=float)
        if self.distribution == "weibull":
            z = np.maximum(x, 0.0) / self.sigma0
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                p = self.rho / self.sigma0 * z ** (self.rho - 1) * np.exp(-z ** self.rho)
            return np.where(x >= 0, p, 0.0)
        inside = (x >= self.low) & (x < self.high)
        return np.where(inside, 1.0 / (self.high - self.low), 0.0)

    @property
    def support(self):
        """(lowest, highest) threshold; for Weibull, the highest u = 1 - 2^-53 can give."""
        if self.distribution == "weibull":
            return 0.0, self.sigma0 * X_MAX ** (1.0 / self.rho)
        return self.low, self.high

    def critical_load(self):
        """x_c: the threshold at which the GLS load per fiber x (1 - P(x)) is largest."""
        if self.distribution == "weibull":
            return self.sigma0 * self.rho ** (-1.0 / self.rho)
        return max(self.low, self.high / 2.0)

    def gls_strength(self):
        """sigma_c of global load sharing for N -> infinity, max_x x (1 - P(x)) (SPEC):
        (rho e)^(-1/rho) sigma0 for Weibull, high/4 for uniform [0, high)."""
        x = self.critical_load()
        return float(x * (1.0 - self.cdf(x)))

    def gls_broken_fraction(self):
        """P(x_c): the fraction of fibers broken just before a GLS bundle fails (N -> infinity)."""
        return float(self.cdf(self.critical_load()))

    # -- naming --------------------------------------------------------------------------------
    def params(self) -> dict:
        """The parameters that mean something for this distribution, as a dict."""
        return {"distribution": self.distribution,
                **{k: getattr(self, k) for k in PARAMETERS[self.distribution]}}

    def describe(self) -> str:
        if self.distribution == "weibull":
            return f"Weibull rho = {self.rho:g}, sigma0 = {self.sigma0:g}"
        return f"uniform [{self.low:g}, {self.high:g})"


def gls_burst_distribution(disorder, sizes, n_points=20001):
    """Hemmer and Hansen's burst size distribution of global load sharing for N -> infinity:
    D(s)/N, the expected number of avalanches of size s per fiber, for each s in ``sizes``.

    D(s)/N = s^(s-1)/s! * integral_{x_0}^{x_c} p(x) (1 - a(x)) a(x)^(s-1) e^(-s a(x)) dx,
    a(x) = x p(x) / (1 - P(x)), the mean number of failures one failure triggers at threshold x
    (P. C. Hemmer and A. Hansen, J. Appl. Mech. 59, 909 (1992); Pradhan, Hansen, Chakrabarti,
    Rev. Mod. Phys. 82, 499 (2010)): a burst is the total progeny of a Poisson branching
    process (a Borel law), and 1 - a the fraction of failures that start one. By Simpson's rule
    on n_points, for Weibull thresholds in t = (x/sigma0)^rho, where p dx = e^-t dt and
    a = rho t (smooth for every rho, although p(0) is infinite for rho < 1), for uniform ones
    in x on [low, x_c]. The integrand is formed in logs so that large s does not overflow, and
    for each s summed only where a point's term is within e^-60 of the largest (a narrow
    window near a = 1 for large s: the rest, most of the points, adds less than 1e-21 of the
    sum): the same values as scipy's ``simpson`` over every point, to within 1e-15.
    """
    from scipy.special import gammaln

    s = np.atleast_1d(np.asarray(sizes, dtype=float))
    if np.any(s < 1) or np.any(s != np.round(s)):
        raise ValueError("burst sizes must be integers >= 1")
    if n_points < 3 or n_points % 2 == 0:
        raise ValueError(f"n_points must be odd and at least 3 (Simpson's rule), not {n_points}")
    if disorder.distribution == "weibull":
        t = np.linspace(0.0, 1.0 / disorder.rho, n_points)
        grid, weight, a = t, np.exp(-t), disorder.rho * t
    else:
        x = np.linspace(disorder.low, disorder.critical_load(), n_points)
        grid, weight = x, disorder.pdf(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.clip(x * weight / (1.0 - disorder.cdf(x)), 0.0, 1.0)
    out = np.zeros(len(s))
    if grid[-1] <= grid[0]:                 # x_c = low: the first failure breaks the bundle
        return out
    with np.errstate(invalid="ignore"):
        c = _simpson_weights(grid) * weight * (1.0 - a)
    ok = np.isfinite(c) & np.isfinite(a)    # (the end where 1 - P(x) = 0 gives none)
    c, a = c[ok], a[ok]
    with np.errstate(divide="ignore"):
        log_a, log_c = np.log(a), np.log(c)     # (log 0 = -inf: a point that adds nothing)
    log_pre = (s - 1) * np.log(s) - gammaln(s + 1)
    for k, sk in enumerate(s):
        if sk == 1:
            out[k] = c @ np.exp(-a)
            continue
        arg = log_pre[k] + (sk - 1) * log_a - sk * a
        whole = arg + log_c                      # the log of each point's term
        keep = np.flatnonzero(whole > whole.max() - 60.0)
        out[k] = c[keep] @ np.exp(arg[keep])
    return out


def _simpson_weights(x):
    """c with sum(c * y) = Simpson's rule for y on the points x (an odd number of them): each
    pair of intervals' three weights, formed as scipy.integrate.simpson forms them."""
    h = np.diff(x)
    h0, h1 = h[0::2], h[1::2]
    hsum, q = h0 + h1, h0 / h1
    c = np.zeros(len(x))
    c[0:-1:2] += hsum / 6.0 * (2.0 - 1.0 / q)
    c[1::2] += hsum / 6.0 * (hsum * hsum / (h0 * h1))
    c[2::2] += hsum / 6.0 * (2.0 - q)
    return c
