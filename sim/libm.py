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
which may round a few values in a million differently. Where numba itself would vectorise
these loops with SVML (Intel's ``icc_rt`` installed: ``numba.config.USING_SVML``), they run
value by value instead (Python's ``math.log1p`` and the compiled scalar power, the same C
library), only slower.
"""
import math

import numba
import numpy as np
from numba import njit

from ._cache import before_kernels

before_kernels()  # above the first decorator (sim/_cache.py)


@njit(cache=True, nogil=True, error_model="numpy")
def _scalar_power(x, e):
    """x ** e as numpy 2's power with a scalar exponent computes it (its exact shortcuts)."""
    if e == 0.5:
        return math.sqrt(x)
    if e == 2.0:
        return x * x
    if e == -1.0:
        return 1.0 / x
    return math.pow(x, e)


@njit(cache=True, nogil=True, error_model="numpy")
def _weibull(u, sigma0, e, out):
    for i in range(u.size):
        out[i] = sigma0 * _scalar_power(-math.log1p(-u[i]), e)


@njit(cache=True, nogil=True, error_model="numpy")
def _pow(x, e, out):
    for i in range(x.size):
        out[i] = _scalar_power(x[i], e)


def _elementwise(x, compiled, python):
    """``compiled(flat x, out)``, or where numba uses SVML, ``python`` value by value (the
    compiled _scalar_power called once a value: no loop to vectorise, so the C library's
    ``pow``); the shape of x kept (a 0-d x gives a float)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty(x.shape)
    if numba.config.USING_SVML:
        out.reshape(-1)[:] = [python(v) for v in x.reshape(-1).tolist()]
    else:
        compiled(np.ascontiguousarray(x).reshape(-1), out.reshape(-1))
    return out if out.ndim else out[()]


def weibull_from_uniform(u, sigma0, rho):
    """``sigma0 * (-log1p(-u)) ** (1 / rho)``, float64 like u, by the C library."""
    sigma0, e = float(sigma0), 1.0 / float(rho)
    return _elementwise(u, lambda x, out: _weibull(x, sigma0, e, out),
                        lambda v: sigma0 * _scalar_power(-math.log1p(-v), e))


def power(x, e):
    """``np.power(x, e)`` for float64 x and a scalar e, by the C library's ``pow``."""
    e = float(e)
    return _elementwise(x, lambda v, out: _pow(v, e, out), lambda v: _scalar_power(v, e))
