"""Clusters of broken fibers: 4-neighbour connectivity on the periodic L x L lattice."""
import numpy as np
from numba import njit

from ._cache import before_kernels

before_kernels()  # above the first decorator (sim/_cache.py)


@njit(cache=True, nogil=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True, nogil=True)
def _label(broken):
    """Union-find over the broken sites; returns labels (-1 where intact) and cluster sizes.

    Labels are numbered 0, 1, ... in the order of each cluster's first site (site order).
    """
    L0, L1 = broken.shape
    N = L0 * L1
    flat = broken.ravel()
    parent = np.arange(N)
    for y in range(L0):
        for x in range(L1):
            i = y * L1 + x
            if not flat[i]:
                continue
            # Right and down neighbours, wrapped: together they cover every bond once.
            for j in (y * L1 + (x + 1) % L1, ((y + 1) % L0) * L1 + x):
                if flat[j]:
                    ri = _find(parent, i)
                    rj = _find(parent, j)
                    if ri != rj:
                        if ri < rj:
                            parent[rj] = ri
                        else:
                            parent[ri] = rj
    labels = np.full(N, -1, dtype=np.int64)
    root_label = np.full(N, -1, dtype=np.int64)
    sizes = np.zeros(N, dtype=np.int64)
    n = 0
    for i in range(N):
        if flat[i]:
            r = _find(parent, i)
            if root_label[r] < 0:
                root_label[r] = n
                n += 1
            labels[i] = root_label[r]
            sizes[labels[i]] += 1
    return labels.reshape((L0, L1)), sizes[:n].copy()


def label_clusters(broken):
    """Label the clusters of broken sites of a 2-D boolean map, periodic in both directions.

    Parameters
    ----------
    broken : bool array, shape (L, L), indexed [y, x]

    Returns
    -------
    labels : int64 array, shape (L, L)
        Cluster number of each broken site, -1 on intact sites; clusters are numbered in the
        order of their first site in site order ``i = y*L + x``.
    sizes : int64 array
        ``sizes[c]`` is the number of sites of cluster c.
    """
    broken = np.ascontiguousarray(broken, dtype=np.bool_)
    if broken.ndim != 2:
        raise ValueError(f"broken must be a 2-D map, got shape {broken.shape}")
    return _label(broken)
