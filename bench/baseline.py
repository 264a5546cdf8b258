"""The straightforward numba implementation the direct method is measured against.

Everything on the fly: the minimum-image distance, r**-gamma for every pair, the intact sum
recomputed for every failing fiber, the drive added to every fiber. Same model (SPEC) and
the same avalanche sequence; only the speed differs.
"""
import math

import numpy as np
from numba import njit


@njit(cache=True)
def _kernel(i, j, L, gamma):
    dx = abs(i % L - j % L)
    dy = abs(i // L - j // L)
    dx = min(dx, L - dx)
    dy = min(dy, L - dy)
    return math.sqrt(dx * dx + dy * dy) ** -gamma


@njit(cache=True)
def run_naive(thresholds, L, gamma):
    """Return (sizes, stress) of every avalanche, the catastrophic one last."""
    N = L * L
    sigma = np.zeros(N)
    intact = np.ones(N, dtype=np.bool_)
    failing = np.zeros(N, dtype=np.bool_)
    sizes = []
    stress = []
    n_intact = N
    while n_intact > 0:
        delta = np.inf
        for i in range(N):
            if intact[i] and thresholds[i] - sigma[i] < delta:
                delta = thresholds[i] - sigma[i]
                weakest = i
        F = 0.0
        for i in range(N):
            if intact[i]:
                sigma[i] += delta
                F += sigma[i]
        stress.append(F / N)
        for i in range(N):
            failing[i] = intact[i] and sigma[i] >= thresholds[i]
        failing[weakest] = True
        size = 0
        while True:
            cols = np.flatnonzero(failing)
            if len(cols) == 0:
                break
            size += len(cols)
            for j in cols:
                intact[j] = False
            n_intact -= len(cols)
            if n_intact == 0:
                break
            add = np.zeros(N)
            for j in cols:
                z = 0.0
                for k in range(N):
                    if intact[k]:
                        z += _kernel(k, j, L, gamma)
                for i in range(N):
                    if intact[i]:
                        add[i] += sigma[j] * _kernel(i, j, L, gamma) / z
            for i in range(N):
                failing[i] = False
                if intact[i]:
                    sigma[i] += add[i]
                    failing[i] = sigma[i] >= thresholds[i]
        sizes.append(size)
    return np.array(sizes), np.array(stress)
