"""What the simulator accepts and which algorithm it runs, without numba or numpy.

Cheap to import: a campaign spec is checked against these, and a batch script's `status
--counts` reads one, before (or without) any kernel being loaded.
"""
from __future__ import annotations

import math

# Smallest kernel value we let the table hold: below it r**-gamma is subnormal or zero, and
# a fiber could find an intact sum of exactly 0.
_K_MIN = 1e-290

#: Largest L: the kernel table of L = 16385 alone is 4 GiB.
MAX_L = 16_385

METHODS = ("auto", "direct", "fast")

# simulate(method="auto") runs the fast method from this size up (bench/bench_fast.py).
AUTO_MIN_L = 65


def max_gamma(L):
    """The largest gamma the kernel table can hold at size L without r**-gamma underflowing
    double precision at the largest distance sqrt(2) * (L // 2)."""
    return -math.log(_K_MIN) / math.log(math.sqrt(2.0) * (L // 2))


def resolve_method(L, gamma, method="auto"):
    """The algorithm :func:`sim.simulate` runs for ``method`` at (L, gamma): "direct" or
    "fast".

    "auto" picks the faster one as measured in ``bench/bench_fast.py``: the fast method from
    L = ``AUTO_MIN_L`` up, the direct one below (where its O(N^2) is still cheap).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if method == "auto":
        return "fast" if L >= AUTO_MIN_L else "direct"
    return method
