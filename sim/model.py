"""The public face of the simulator: input validation, thresholds and the result dataclass."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .clusters import label_clusters
from .disorder import THRESHOLD_MAX, Disorder
from . import fast
from .kernels import kernel_table, run_direct
from .limits import MAX_L, max_gamma, resolve_method


@dataclass(frozen=True, eq=False)
class Realization:
    """One realization of the variable-range fiber bundle, driven to global failure.

    Sites are numbered ``i = y*L + x``; maps are indexed ``[y, x]``. Stresses are the external
    load per fiber, sigma = F/N, in the units of the thresholds (sigma0 = 1 and high = 1 by
    default).

    Attributes
    ----------
    L, gamma, rho, sigma0 : the parameters; N = L*L fibers (rho and sigma0 mean something
        for Weibull thresholds only).
    seed : the seed the thresholds were drawn with (None for explicit thresholds).
    sigma_c : float
        Ultimate strength: F/N at the start of the catastrophic avalanche.
    avalanche_sizes, avalanche_lifetimes : int64 arrays
        Size s (fibers broken between two drives) and lifetime T (parallel steps) of every
        avalanche in chronological order, the catastrophic avalanche excluded.
    avalanche_stress : float64 array
        The external stress F/N at the drive that triggered each of those avalanches.
    final_avalanche_size : int
        Size of the catastrophic avalanche (every fiber still intact when it starts).
    broken : bool array (L, L)
        The broken fibers at the start of the catastrophic avalanche ("just before failure").
    cluster_sizes : int64 array
        Sizes of the clusters of ``broken`` (4-neighbour, periodic), descending.
    m0, m1, m2 : the moments sum_s s^k n(s) of the cluster size distribution, the largest
        cluster included: m0 = number of clusters, m1 = broken fibers, m2/m1 = average size.
    wall_time : float
        Seconds spent in :func:`simulate` (thresholds, kernel table and clusters included).
    method : str
        The algorithm that produced it: "direct" or "fast" (see :func:`simulate`).
    distribution, low, high : the threshold distribution, "weibull" or "uniform" on
        [low, high) (low and high mean something for uniform thresholds only).
    """

    L: int
    gamma: float
    rho: float
    sigma0: float
    seed: object
    sigma_c: float
    avalanche_sizes: np.ndarray
    avalanche_lifetimes: np.ndarray
    avalanche_stress: np.ndarray
    final_avalanche_size: int
    broken: np.ndarray
    cluster_sizes: np.ndarray
    m0: int
    m1: int
    m2: int
    wall_time: float = field(default=0.0)
    method: str = "direct"
    distribution: str = "weibull"
    low: float = 0.0
    high: float = 1.0

    @property
    def disorder(self) -> Disorder:
        """The threshold distribution the thresholds were drawn from (:class:`Disorder`)."""
        return Disorder(self.distribution, self.rho, self.sigma0, self.low, self.high)

    @property
    def N(self) -> int:
        """Number of fibers, L*L."""
        return self.L * self.L

    @property
    def broken_fraction(self) -> float:
        """Fraction of fibers broken just before global failure, m1/N."""
        return self.m1 / self.N

    @property
    def n_avalanches(self) -> int:
        """Number of avalanches before the catastrophic one."""
        return len(self.avalanche_sizes)

    def summary(self) -> dict:
        """The scalars of this realization as a plain dict (JSON-ready)."""
        sizes = self.avalanche_sizes
        return {
            "L": self.L, "N": self.N, "gamma": self.gamma, **self.disorder.params(),
            "seed": self.seed, "sigma_c": self.sigma_c,
            "broken_fraction": self.broken_fraction, "n_avalanches": self.n_avalanches,
            "largest_avalanche": int(sizes.max()) if len(sizes) else 0,
            "final_avalanche_size": self.final_avalanche_size,
            "m0": self.m0, "m1": self.m1, "m2": self.m2,
            "m2_over_m1": self.m2 / self.m1 if self.m1 else math.nan,
            "largest_cluster": int(self.cluster_sizes[0]) if len(self.cluster_sizes) else 0,
            "wall_time": self.wall_time, "method": self.method,
        }


def _check_L(L):
    if isinstance(L, bool) or not isinstance(L, (int, np.integer)):
        raise ValueError(f"L must be an integer, got {L!r}")
    if L < 2:
        raise ValueError(f"L must be at least 2, got {L}")
    if L > MAX_L:
        raise ValueError(f"L must be at most {MAX_L} (its kernel table alone would take "
                         f"{2 * L * L * 8 / 2**30:.0f} GiB), got {L}")
    return int(L)


def check_weibull(rho, sigma0):
    """(rho, sigma0) as floats, or ValueError when the thresholds they give could overflow.

    The largest threshold the inverse transform can draw is sigma0 * (53 ln 2)^(1/rho)
    (u = 1 - 2^-53); it must not exceed THRESHOLD_MAX, and sigma0 must be at least SIGMA0_MIN
    (:class:`sim.disorder.Disorder`).
    """
    d = Disorder("weibull", rho, sigma0)
    return d.rho, d.sigma0


def weibull_thresholds(L, rho, seed, sigma0=1.0):
    """Draw N = L*L Weibull thresholds, P(sigma) = 1 - exp(-(sigma/sigma0)^rho).

    By inverse transform, ``sigma0 * (-log1p(-u))**(1/rho)`` with u the first N doubles of
    ``numpy.random.default_rng(seed)``: the same seed (an int or a ``SeedSequence``) gives the
    same thresholds bit for bit. Returns float64[N] in site order ``i = y*L + x``.
    Parameters whose thresholds could overflow raise ValueError (:func:`check_weibull`).
    """
    return Disorder("weibull", rho, sigma0).thresholds(_check_L(L), seed)


def draw_thresholds(L, seed, disorder=Disorder()):
    """The N = L*L thresholds of realization ``seed`` drawn from ``disorder`` (SPEC: the same
    uniform numbers u for every distribution, so realizations are coupled across them)."""
    return disorder.thresholds(_check_L(L), seed)


@lru_cache(maxsize=16)
def _cached_table(L, gamma):
    return kernel_table(L, gamma)


def _check_gamma(L, gamma):
    g = float(gamma)
    if not math.isfinite(g) or g < 0.0:
        raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
    if g > max_gamma(L):
        raise ValueError(
            f"gamma = {g} is too large for L = {L}: r**-gamma at the largest distance "
            f"underflows double precision (need gamma <= {max_gamma(L):.1f})")
    return g


def _check_thresholds(L, thresholds):
    th = np.asarray(thresholds, dtype=np.float64)
    N = L * L
    if th.shape not in ((N,), (L, L)):
        raise ValueError(
            f"thresholds must hold N = L*L = {N} values (shape ({N},) or ({L}, {L})), "
            f"got shape {th.shape}")
    th = np.ascontiguousarray(th.reshape(N))
    if not np.all(np.isfinite(th)):
        bad = int(np.flatnonzero(~np.isfinite(th))[0])
        raise ValueError(f"thresholds must be finite; site {bad} is {th[bad]}")
    if np.any(th < 0.0):
        bad = int(np.flatnonzero(th < 0.0)[0])
        raise ValueError(f"thresholds must be >= 0; site {bad} is {th[bad]}")
    if np.any(th > THRESHOLD_MAX):
        bad = int(np.flatnonzero(th > THRESHOLD_MAX)[0])
        raise ValueError(f"thresholds must be <= {THRESHOLD_MAX:g} (the load arithmetic "
                         f"would overflow); site {bad} is {th[bad]}")
    return th


@lru_cache(maxsize=4)
def _cached_fast(L, gamma):
    R, B, pmax = fast.default_params(L, gamma)
    return (R, B, pmax) + fast.fast_tables(L, gamma, R, B)


def simulate(L, gamma, *, rho=2.0, sigma0=1.0, seed=None, thresholds=None, check=False,
             method="auto", distribution="weibull", low=0.0, high=1.0):
    """Load one bundle quasi-statically to global failure (SPEC, exactly).

    Parameters
    ----------
    L : int >= 2
        Linear size; N = L*L fibers on a periodic square lattice.
    gamma : float >= 0
        Exponent of the load transfer K(r) = r^-gamma (0: global load sharing).
    rho, sigma0 : float > 0
        Weibull shape and scale of the thresholds (used when ``thresholds`` is None).
    seed : int, numpy.random.SeedSequence or None
        Seed of the threshold draw (:func:`draw_thresholds`); the same seed gives the same
        realization, and the same uniform numbers for every distribution.
    thresholds : array of N floats, optional
        Explicit thresholds sigma_th,i >= 0 in site order ``i = y*L + x``; overrides the draw.
    check : bool
        Verify load conservation after every parallel step it runs (slower; the steps of the
        catastrophic avalanche after its outcome is certain are not run); raises RuntimeError if
        the total load of the intact fibers drifts from F by more than 1e-10 relative. With
        the fast method, also check every deferred fiber exactly against its bound (much
        slower: for tests).
    method : "auto", "direct" or "fast"
        The direct method does O(N) work per failing fiber, exactly as SPEC reads; the fast
        one (:mod:`sim.fast`) defers the far field and applies it by FFT. Both give the same
        realization up to the order of floating-point additions (an avalanche could differ
        only where two margins agree to ~1e-15). "auto" (see :func:`resolve_method`) picks
        the faster; the result says which ran. Either stops once the catastrophic
        avalanche is certain to break every fiber left (:func:`sim.kernels.
        certain_catastrophe`): nothing after its start is reported, so every value here
        is, bit for bit, that of the run to the last fiber.
    distribution : "weibull" or "uniform"
        The threshold distribution (SPEC): Weibull (rho, sigma0), or uniform on [low, high)
        with 0 <= low < high. Parameters that could overflow raise ValueError.

    Returns
    -------
    Realization
    """
    t0 = time.perf_counter()
    L = _check_L(L)
    gamma = _check_gamma(L, gamma)
    disorder = Disorder(distribution, rho, sigma0, low, high)
    if thresholds is None:
        # Checked like explicit ones: no threshold set reaches a kernel unchecked.
        th = _check_thresholds(L, disorder.thresholds(L, seed))
    elif seed is not None:
        raise ValueError("give either seed or thresholds, not both")
    else:
        th = _check_thresholds(L, thresholds)
    method = resolve_method(L, gamma, method)
    if method == "direct":
        sizes, lifetimes, stress, order, start, load_err = run_direct(
            _cached_table(L, gamma), th, L, bool(check), False, True)
    else:
        R, B, pmax, kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = _cached_fast(L, gamma)
        sizes, lifetimes, stress, order, start, load_err, counters = fast.run_fast(
            th, L, _cached_table(L, gamma), kfar, kf_hat, kmin, ndy, ndx, nw, R, B, T, pmax,
            far_scale, bool(check), stop_when_certain=True)
        if check and counters[3]:
            raise RuntimeError(f"fast method: {counters[3]} deferred fibers broke their bound")
        if check and counters[4] > fast.Z_REL_TARGET:
            raise RuntimeError(f"fast method: an intact sum was off by {counters[4]:.3g} "
                               "relative")
    if check and load_err > 1e-10:
        raise RuntimeError(f"load conservation violated: relative drift {load_err:.3g}")
    n_before = int(start[-1])
    broken = np.zeros(L * L, dtype=np.bool_)
    broken[order[:n_before]] = True
    broken = broken.reshape(L, L)
    _, csizes = label_clusters(broken)
    csizes = np.sort(csizes)[::-1].copy()
    return Realization(
        L=L, gamma=gamma, rho=disorder.rho, sigma0=disorder.sigma0, seed=seed,
        sigma_c=float(stress[-1]),
        avalanche_sizes=sizes[:-1], avalanche_lifetimes=lifetimes[:-1],
        avalanche_stress=stress[:-1], final_avalanche_size=int(sizes[-1]),
        broken=broken, cluster_sizes=csizes,
        m0=len(csizes), m1=int(csizes.sum()), m2=int((csizes * csizes).sum()),
        wall_time=time.perf_counter() - t0, method=method,
        distribution=disorder.distribution, low=disorder.low, high=disorder.high)
