"""The transcendental functions of the simulator's inputs, by the C library, on every CPU.

The thresholds (``log1p`` and a power) and the kernel table (a power) decide every bit of a
result. numpy 2 runs its ``log1p`` and ``power`` through Intel's SVML on CPUs with AVX-512, and
the C library's elsewhere; the two differ in the last bit for some inputs (the C library's
``log1p`` missed the correctly rounded value for 77 of the 1089 thresholds of one realization at
L = 33, by one unit in the last place), so the same seed gave different thresholds, and then a
different sigma_c, on different machines. These loops call the C library's ``log1p`` and ``pow``
(numba's ``math`` functions) whatever the CPU, and take the exact shortcuts numpy's power takes
for a scalar exponent (e = 0.5: the square root; 2: x * x; -1: 1 / x; the C library's ``pow``
is not correctly rounded there): so they give, bit for bit, what numpy gives where it uses the
C library. glibc's ``log1p`` is one routine on every x86-64
CPU; its ``pow`` has a path for CPUs with FMA (every x86-64 CPU since 2013) and one without,
which may round a few values in a million differently.
"""
import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _scalar_power(x, e):
    """x ** e as numpy's power with a scalar exponent computes it (its exact shortcuts).
    x > 0 where e = -1 (numba raises on a division by zero)."""
    if e == 0.5:
        return math.sqrt(x)
    if e == 2.0:
        return x * x
    if e == -1.0:
        return 1.0 / x
    return math.pow(x, e)


@njit(cache=True, nogil=True)
def _weibull(u, sigma0, e, out):
    for i in range(u.size):
        out[i] = sigma0 * _scalar_power(-math.log1p(-u[i]), e)


@njit(cache=True, nogil=True)
def _pow(x, e, out):
    for i in range(x.size):
        out[i] = _scalar_power(x[i], e)


def weibull_from_uniform(u, sigma0, rho):
    """``sigma0 * (-log1p(-u)) ** (1 / rho)``, float64 like u, by the C library."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    out = np.empty_like(u)
    _weibull(u.reshape(-1), float(sigma0), 1.0 / float(rho), out.reshape(-1))
    return out


def power(x, e):
    """``np.power(x, e)`` for float64 x and a scalar e, by the C library's ``pow`` (x > 0
    where e = -1)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    _pow(x.reshape(-1), float(e), out.reshape(-1))
    return out
