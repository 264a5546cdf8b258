"""Simulator of the variable-range fiber bundle model (Hidalgo, Moreno, Kun, Herrmann 2002).

Knows nothing of MPI, HDF5 or YAML: it turns (L, gamma, thresholds) into a
:class:`Realization`.
"""
from ._cache import keep_cache_in_step

keep_cache_in_step()          # before any kernel is compiled or loaded (sim/_cache.py)

from .clusters import label_clusters  # noqa: E402
from .disorder import (DISTRIBUTIONS, Disorder, DisorderError,  # noqa: E402
                       gls_burst_distribution)
from .model import (MAX_L, METHODS, Realization, check_weibull, draw_thresholds,  # noqa: E402
                    max_gamma, resolve_method, simulate, weibull_thresholds)

__all__ = ["DISTRIBUTIONS", "Disorder", "DisorderError", "MAX_L", "METHODS", "Realization",
           "check_weibull", "draw_thresholds", "gls_burst_distribution", "label_clusters",
           "max_gamma", "resolve_method", "simulate", "weibull_thresholds"]
__version__ = "0.1.0"
