"""Campaigns: YAML spec -> tasks -> MPI manager and workers -> one HDF5 file, resumable.

Knows specs, tasks, scheduling and storage, and calls :mod:`sim` for every realization.

The names below are loaded on first use (PEP 562), so that importing the package costs
nothing: ``python -m campaign run`` imports it before its first line, which must catch the
stop signals before numpy, h5py, numba and MPI are loaded (:mod:`campaign.signals`; they take
seconds on a busy node, and Slurm's warning can come that early).
"""
import importlib

_WHERE = {"CampaignError": "errors", "RunOptions": "run", "make_plan": "run",
          "run_campaign": "run", "Spec": "spec", "SpecError": "spec", "load_spec": "spec",
          "parse_spec": "spec", "Task": "tasks", "task_seed": "tasks"}

__all__ = sorted(_WHERE)


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
