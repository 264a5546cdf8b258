"""Simulator of the variable-range fiber bundle model (Hidalgo, Moreno, Kun, Herrmann 2002).

Knows nothing of MPI, HDF5 or YAML: it turns (L, gamma, thresholds) into a
:class:`Realization`.

The names below, and the submodules, are loaded on first use (PEP 562): ``import sim``
alone costs nothing, and a campaign spec is checked against :mod:`sim.disorder` and
:mod:`sim.limits` without numba (``fbm-campaign status --counts``, which a batch script asks
between a time limit and the kill). Every module that defines a kernel keeps numba's cache in
step with the sources before its first one (:mod:`sim._cache`).
"""
import importlib

_WHERE = {"DISTRIBUTIONS": "disorder", "Disorder": "disorder", "DisorderError": "disorder",
          "gls_burst_distribution": "disorder", "label_clusters": "clusters",
          "MAX_L": "limits", "METHODS": "limits", "max_gamma": "limits",
          "resolve_method": "limits", "Realization": "model", "check_weibull": "model",
          "draw_thresholds": "model", "simulate": "model", "weibull_thresholds": "model"}
_SUBMODULES = ("clusters", "disorder", "fast", "kernels", "libm", "limits", "model")

__all__ = sorted(_WHERE)
__version__ = "0.1.0"


def __getattr__(name):
    if name in _SUBMODULES:             # sim.disorder.PARAMETERS without `import sim.disorder`
        return importlib.import_module(f".{name}", __name__)
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))
