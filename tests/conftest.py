"""Shared helpers: real `mpiexec` launches of fbm-campaign, and small campaign specs."""
import functools
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

VENV_BIN = os.path.dirname(sys.executable)


@pytest.fixture(autouse=True, scope="session")
def children_get_the_environment_pytest_started_with():
    """Every child process gets os.environ, not the C library's environment. A test that
    runs a campaign in pytest's own process starts MPI there, and Open MPI's singleton start
    adds some 25 OMPI_ and PMIX_ variables to the C environment (not to os.environ); every
    mpirun started after it with them inherited exits 1 without a word."""
    init = subprocess.Popen.__init__

    def popen(self, *args, **kwargs):
        if kwargs.get("env") is None and len(args) <= 10:    # args[10] would be env
            kwargs["env"] = dict(os.environ)
        init(self, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(subprocess.Popen, "__init__", popen)
        yield


@functools.lru_cache(maxsize=None)
def _mpi_library():
    from campaign.cluster import library_name
    p = subprocess.run([sys.executable, "-c",
                        "from mpi4py import MPI; print(MPI.Get_library_version())"],
                       capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        return None, p.stderr.strip()[-300:]
    return library_name(p.stdout), ""


def mpi_library():
    """The first line of the MPI library version mpi4py was built with, asked (once) of a
    child process so that pytest's own never starts MPI."""
    name, error = _mpi_library()
    if name is None:
        pytest.skip(f"mpi4py does not start: {error}")
    return name


def open_mpi_launcher():
    """argv of Open MPI's mpirun with the flags it needs for more ranks than cores and, as
    root, to run at all; None without Open MPI."""
    cand = shutil.which("mpirun.openmpi")
    return cand and [cand, "--oversubscribe"] + ["--allow-run-as-root"] * (os.geteuid() == 0)


def mpiexec_command():
    """argv of the mpiexec that matches the MPI mpi4py was built with: Open MPI's
    (open_mpi_launcher) or MPICH's hydra."""
    if mpi_library().startswith("Open MPI"):
        launcher = open_mpi_launcher()
        if launcher:
            return launcher
    else:
        for cand in (os.path.join(VENV_BIN, "mpiexec"), shutil.which("mpiexec.mpich"),
                     shutil.which("mpiexec")):
            if cand and os.path.exists(cand):
                return [cand]
    pytest.skip(f"no mpiexec for {mpi_library()} on this machine")


def launcher_stop_signal():
    """The signal that stops a run gracefully when sent to mpiexec itself: hydra passes
    SIGTERM on to the ranks, Open MPI's mpirun SIGUSR1 alone (it answers SIGTERM by killing
    the ranks two seconds later)."""
    return signal.SIGUSR1 if mpi_library().startswith("Open MPI") else signal.SIGTERM


def campaign_cmd(*args, ranks=None):
    """argv for `fbm-campaign ARGS`, under `mpiexec -n ranks` when ranks is given."""
    cmd = [sys.executable, "-m", "campaign", *args]
    if ranks is not None:
        cmd = [*mpiexec_command(), "-n", str(ranks), *cmd]
    return cmd


def wait_for_done(manifest, n, proc, timeout=120):
    """Wait until the manifest confirms n tasks; fail if the run ``proc`` ends first."""
    from campaign.manifest import read_events
    t0 = time.time()
    while time.time() - t0 < timeout:
        done = sum(e["event"] == "done" for e in read_events(manifest))
        if done >= n:
            return done
        if proc.poll() is not None:
            pytest.fail(f"campaign ended (exit {proc.returncode}) before {n} tasks were done")
        time.sleep(0.02)
    pytest.fail("timed out waiting for tasks")


def rank_pids(spec):
    """pid of every rank of a running campaign, by rank (from their MPI environment: hydra
    sets PMI_RANK, Open MPI OMPI_COMM_WORLD_RANK)."""
    ranks = {}
    for pid in subprocess.run(["pgrep", "-f", spec], capture_output=True,
                              text=True).stdout.split():
        try:
            with open(f"/proc/{pid}/environ", "rb") as fh:
                env = fh.read().split(b"\0")
        except OSError:
            continue
        for kv in env:
            if kv.startswith((b"PMI_RANK=", b"OMPI_COMM_WORLD_RANK=")):
                ranks[int(kv.split(b"=")[1])] = int(pid)
    return ranks


def run_campaign_cli(*args, ranks=None, timeout=300, check=None):
    p = subprocess.run(campaign_cmd(*args, ranks=ranks), capture_output=True, text=True,
                       timeout=timeout)
    if check is not None:
        assert p.returncode == check, (p.returncode, p.stdout, p.stderr)
    return p


def write_spec(folder, name="t", *, gamma="[0.0, 2.2, 9.0]", L="[9, 17]", realizations=3,
               seed=2002, maps=1, extra="", model="{rho: 2.0, sigma0: 1.0, distribution: weibull}"):
    path = os.path.join(folder, f"{name}.yaml")
    with open(path, "w") as fh:
        fh.write(textwrap.dedent(f"""\
            name: {name}
            output: {name}.h5
            seed: {seed}
            model: {model}
            grid:
              gamma: {gamma}
              L: {L}
              realizations: {realizations}
            record: {{maps: {maps}}}
            """) + extra)
    return path


def results_by_task(path):
    """{task id: (row, {dataset: array})} of every finished task, without the fields that say
    where it ran or where its rows sit (volatile fields, lrow, map_row)."""
    from campaign.store import DONE, TASK_DTYPE, VOLATILE_FIELDS, read_result
    skip = set(VOLATILE_FIELDS) | {"lrow", "map_row"}
    keep = [n for n in TASK_DTYPE.names if n not in skip]
    out = {}
    with h5py.File(path, "r") as f:
        table = f["tasks"][:]
        for i, row in enumerate(table):
            if row["status"] == DONE:
                _, arrays = read_result(f, i, row)
                out[row["id"].decode()] = (tuple(row[keep].tolist()), arrays)
    return out


def assert_same_results(a, b):
    assert a.keys() == b.keys()
    for k in a:
        row_a, arr_a = a[k]
        row_b, arr_b = b[k]
        assert row_a == row_b, k
        assert arr_a.keys() == arr_b.keys()
        for name in arr_a:
            np.testing.assert_array_equal(arr_a[name], arr_b[name], err_msg=f"{k} {name}")


def assert_files_equal(path_a, path_b):
    """Two campaign files hold equal datasets, element for element, apart from the timing,
    host and rank fields of the task table."""
    from campaign.store import VOLATILE_FIELDS
    with h5py.File(path_a, "r") as fa, h5py.File(path_b, "r") as fb:
        names_a, names_b = [], []
        fa.visit(names_a.append)
        fb.visit(names_b.append)
        assert sorted(names_a) == sorted(names_b)
        for name in names_a:
            if not isinstance(fa[name], h5py.Dataset):
                continue
            a, b = fa[name][()], fb[name][()]
            if name == "tasks":
                for field in a.dtype.names:
                    if field not in VOLATILE_FIELDS or field == "checksum":
                        np.testing.assert_array_equal(a[field], b[field], err_msg=field)
            else:
                np.testing.assert_array_equal(a, b, err_msg=name)
