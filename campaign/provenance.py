"""Provenance of a campaign run: versions of everything that computed it, and the git commit."""
from __future__ import annotations

import os
import platform
import subprocess
import time

import ducc0
import h5py
import numba
import numpy as np
import scipy

import sim

from .cluster import library_name


def git_commit() -> str:
    """The commit of the fbmsweep checkout in use, with '-dirty' for uncommitted changes."""
    here = os.path.dirname(os.path.abspath(sim.__file__))
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown (not a git checkout)"
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown (git not available)"


def versions() -> dict:
    """Versions of fbmsweep and every library that touches the results."""
    out = {
        "fbmsweep_version": sim.__version__,
        "git_commit": git_commit(),
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "numba_version": numba.__version__,
        "scipy_version": scipy.__version__,      # the fast method's Kfar spectrum
        "ducc0_version": ducc0.__version__,      # and its flushes' FFTs
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "h5py_mpi": bool(h5py.get_config().mpi),
    }
    try:
        import mpi4py
        from mpi4py import MPI
        out["mpi4py_version"] = mpi4py.__version__
        out["mpi_library"] = library_name(MPI.Get_library_version())
    except ImportError:
        out["mpi4py_version"] = "not installed"
        out["mpi_library"] = "none"
    return out


def now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
