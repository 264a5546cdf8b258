"""An independent plain-numpy implementation of SPEC, for small L only.

Written straight from ../shared/SPEC.md, sharing no code with ``sim``: a dense N x N kernel
matrix, loads kept as loads (not margins), the drive added to every fiber, the total load F
summed afresh at every drive, clusters found by breadth-first search.
"""
from collections import deque

import numpy as np


def kernel_matrix(L, gamma):
    """K[i, j] = r_ij**-gamma (minimum image), 0 on the diagonal."""
    idx = np.arange(L * L)
    y, x = idx // L, idx % L
    dx = np.abs(x[:, None] - x[None, :])
    dy = np.abs(y[:, None] - y[None, :])
    dx = np.minimum(dx, L - dx)
    dy = np.minimum(dy, L - dy)
    r = np.sqrt(dx**2 + dy**2)
    K = np.zeros_like(r)
    K[r > 0] = r[r > 0] ** (-gamma)
    return K


def simulate(thresholds, L, gamma):
    """Return a dict: sizes, lifetimes, stress (all avalanches, catastrophic last), broken."""
    th = np.asarray(thresholds, dtype=float)
    N = L * L
    K = kernel_matrix(L, gamma)
    sigma = np.zeros(N)
    intact = np.ones(N, dtype=bool)
    sizes, lifetimes, stress, broken_at_start = [], [], [], []
    while intact.any():
        margins = np.where(intact, th - sigma, np.inf)
        weakest = int(np.argmin(margins))
        sigma[intact] += margins[weakest]
        stress.append(sigma[intact].sum() / N)
        broken_at_start.append(~intact)
        failing = intact & (sigma >= th)
        failing[weakest] = True
        size = steps = 0
        while failing.any():
            steps += 1
            size += int(failing.sum())
            intact &= ~failing
            if not intact.any():
                break
            cols = np.flatnonzero(failing)
            Kif = K[np.ix_(intact, cols)]              # intact receivers x failing senders
            share = sigma[cols] / Kif.sum(axis=0)      # sigma_j / sum_{k in I} K(r_kj)
            sigma[intact] += Kif @ share
            sigma[cols] = 0.0
            failing = intact & (sigma >= th)
        sizes.append(size)
        lifetimes.append(steps)
    return {
        "sizes": np.array(sizes), "lifetimes": np.array(lifetimes),
        "stress": np.array(stress), "broken": broken_at_start[-1].reshape(L, L),
    }


def bfs_clusters(broken):
    """Sizes of the 4-neighbour periodic clusters of a boolean map, by breadth-first search."""
    L0, L1 = broken.shape
    seen = np.zeros_like(broken, dtype=bool)
    sizes = []
    for y0 in range(L0):
        for x0 in range(L1):
            if not broken[y0, x0] or seen[y0, x0]:
                continue
            seen[y0, x0] = True
            queue, n = deque([(y0, x0)]), 0
            while queue:
                y, x = queue.popleft()
                n += 1
                for yy, xx in ((y, (x + 1) % L1), (y, (x - 1) % L1),
                               ((y + 1) % L0, x), ((y - 1) % L0, x)):
                    if broken[yy, xx] and not seen[yy, xx]:
                        seen[yy, xx] = True
                        queue.append((yy, xx))
            sizes.append(n)
    return sorted(sizes, reverse=True)


def gls_sigma_c(thresholds):
    """Exact finite-N GLS strength: max_k t_(k) (N - k) / N over ascending thresholds."""
    t = np.sort(np.asarray(thresholds, dtype=float))
    N = len(t)
    return float(np.max(t * (N - np.arange(N)) / N))
