"""What the launcher meant: the MPI world a run was started for, checked against the one it got.

A launcher that starts K copies of a program but does not connect them into one MPI world (the
classic case: Slurm's ``srun`` without ``--mpi=pmi2`` for Debian's MPICH, whose default
``MpiDefault=none`` gives every task a world of its own) leaves K campaigns of one process each:
one takes the manifest lock and computes alone, the others fail on the lock, and a batch script
that requeues on "incomplete" loops for ever. So before anything is read, locked or written,
``run`` compares the world it got with what its environment says was asked for:

- hydra (MPICH's ``mpiexec``) and every PMI-1/PMI-2 launcher, ``srun --mpi=pmi2`` included,
  set ``PMI_SIZE``;
- Open MPI's ``mpirun`` sets ``OMPI_COMM_WORLD_SIZE``;
- ``srun`` sets ``SLURM_STEP_NUM_TASKS`` for the tasks of a step, whatever its MPI plugin.

The first of these that is set wins (under ``mpirun`` inside a Slurm job the step has one task
per node, while ``PMI_SIZE`` counts the ranks). ``SLURM_NTASKS`` alone is not a request: the
batch shell of a 3-task job carries it too, and a one-process ``run`` there is legitimate.

The other classic case is a launcher of one MPI library starting a program built with the other
(Open MPI's ``mpirun`` and an mpi4py built with MPICH, where installing Open MPI has made its
``mpirun`` the system's): the message then names the two.
"""
from __future__ import annotations

import os

# (variable giving the size, variable giving this process's rank, who sets them)
_LAUNCHERS = (
    ("PMI_SIZE", "PMI_RANK", "a PMI launcher (mpiexec, srun --mpi=pmi2)"),
    ("OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK", "Open MPI's mpirun"),
    ("SLURM_STEP_NUM_TASKS", "SLURM_PROCID", "srun"),
)


def requested_world(environ=None):
    """(size, rank, launcher) the environment asks for, or None when no launcher asked."""
    environ = os.environ if environ is None else environ
    for size_var, rank_var, who in _LAUNCHERS:
        try:
            size = int(environ[size_var])
        except (KeyError, ValueError):
            continue
        try:
            rank = int(environ.get(rank_var, "0"))
        except ValueError:
            rank = 0
        return size, rank, f"{who} ({size_var}={size})"
    return None


def library_name(version):
    """The first line of an MPI library's version string (``MPI.Get_library_version()``),
    without the NUL that Open MPI's ends in (HDF5's strings refuse one)."""
    lines = version.split("\0")[0].strip().splitlines()
    return lines[0].strip() if lines else ""


def world_mismatch(world_size, environ=None, library=""):
    """(message, is the first task) when the launcher asked for several tasks but this
    process's MPI world has one; None when the world is what was asked for. ``library``:
    the MPI library mpi4py was built with (:func:`library_name`), to name a launcher of the
    other one."""
    asked = requested_world(environ)
    if asked is None or world_size != 1 or asked[0] <= 1:
        return None
    size, rank, who = asked
    built = f" ({' '.join(library.split())})" if library else ""
    start = f"started as one of {size} tasks by {who}, but MPI sees a world of 1 process{built}: "
    if who.startswith("Open MPI") and library and not library.startswith("Open MPI"):
        return (start + "this mpi4py is not built with Open MPI, so Open MPI's mpirun cannot "
                "join its tasks. Launch with the mpiexec of the MPI it was built with (for "
                "Debian's MPICH `mpiexec.mpich`), or use an mpi4py built with Open MPI; "
                "nothing was written", rank == 0)
    return (start + "the launcher did not join the tasks into one MPI world, so each would "
            "run the campaign alone. Under Slurm use `srun --mpi=pmi2` (MPICH) or `srun "
            "--mpi=pmix` (Open MPI), or launch with the `mpiexec -n K` of the MPI that "
            "mpi4py was built with; nothing was written", rank == 0)
