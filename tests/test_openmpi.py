"""Campaigns under Open MPI: its mpirun, with mpi4py and h5py built against Open MPI and its
parallel HDF5 (.venv-openmpi/, which scripts/setup.sh makes beside .venv/). Every file equals
the one a single MPICH-built process writes; a rank killed with kill -9 is resumed from; and
mpirun's own signals do what docs/CLUSTER.md says.

Open MPI's mpirun differs from MPICH's hydra in two ways these tests hold it to: it stops a
run gracefully only on SIGUSR1, which it passes on to the ranks (exit 3), while SIGTERM and
Ctrl-C's SIGINT, passed on as SIGTERM, are followed about two seconds later by a kill of every
rank (what was confirmed is kept; the next run redoes the rest); and an mpi4py built with
MPICH that it starts sees a world of one process, which fbm-campaign refuses, naming the two
libraries.
"""
import os
import signal
import subprocess
import time

import h5py
import pytest

from campaign.manifest import read_events
from conftest import (assert_files_equal, open_mpi_launcher, rank_pids, run_campaign_cli,
                      wait_for_done, write_spec)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OMPI_PY = os.path.join(ROOT, ".venv-openmpi", "bin", "python")
MPICH_PY = os.path.join(ROOT, ".venv", "bin", "python")
MPIRUN = open_mpi_launcher()

pytestmark = pytest.mark.skipif(
    not (os.path.exists(OMPI_PY) and MPIRUN),
    reason="no Open MPI environment (.venv-openmpi/ and mpirun.openmpi: scripts/setup.sh)")

STORES = ["funnel", "parallel"]
SLOW = {"FBMSWEEP_INJECT": "sleep0.15:*"}      # 18 tasks of 0.15 s on two workers: ~1.5 s


def mpirun(*args, python=OMPI_PY, ranks=3):
    """argv of `fbm-campaign ARGS` under Open MPI's mpirun with ``ranks`` ranks."""
    return [*MPIRUN, "-n", str(ranks), python, "-m", "campaign", *args]


def run(*args, env=None, timeout=300, **kw):
    return subprocess.run(mpirun(*args, **kw), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))


@pytest.fixture(scope="module", autouse=True)
def warm_numba_cache():
    # Compile (or load) the kernels once in this environment, not in three ranks at once.
    subprocess.run([OMPI_PY, "-c", "import sim; sim.simulate(5, 1.0, seed=0)"], check=True,
                   capture_output=True, timeout=600)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small spec run in one process of the environment pytest runs in (under `make
    test`, .venv/ with MPICH)."""
    folder = tmp_path_factory.mktemp("reference")
    run_campaign_cli("run", write_spec(str(folder)), check=0)
    return str(folder / "t.h5")


@pytest.mark.parametrize("store", STORES)
def test_open_mpi_writes_the_same_file(tmp_path, store, reference):
    spec = write_spec(str(tmp_path))
    p = run("run", spec, "--store", store)
    assert p.returncode == 0, p.stderr
    assert "campaign complete: 18 tasks" in p.stderr
    out = str(tmp_path / "t.h5")
    assert_files_equal(out, reference)
    with h5py.File(out, "r") as f:
        assert f.attrs["mpi_library"].startswith("Open MPI v")       # no NUL, one line
        assert f.attrs["last_run_store"] == store and f.attrs["last_run_ranks"] == 3
        assert set(f["tasks"]["rank"][:].tolist()) == {1, 2}
    run_campaign_cli("verify", out, check=0)


def _start(spec, *args, slow=SLOW):
    return subprocess.Popen(mpirun("run", spec, *args), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env=dict(os.environ, **slow))


def _end(proc, spec):
    try:
        return proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        subprocess.run(["pkill", "-9", "-f", spec])


def _resume_and_compare(spec, out, reference, n_done):
    starts_before = sum(e.get("phase") == "start" for e in read_events(out + ".manifest"))
    p = run_campaign_cli("verify", out)                     # readable as it was left
    assert p.returncode in (0, 1) and "finished task(s) verified" in p.stdout, p.stderr
    p = run("run", spec)
    assert p.returncode == 0, p.stderr
    starts = [e for e in read_events(out + ".manifest") if e.get("phase") == "start"]
    assert len(starts) == starts_before + 1
    assert starts[-1]["todo"] <= 18 - n_done               # only what was not confirmed
    assert_files_equal(out, reference)
    run_campaign_cli("verify", out, check=0)


@pytest.mark.parametrize("store", STORES)
def test_kill_9_of_a_worker_and_resume(tmp_path, store, reference):
    spec = write_spec(str(tmp_path))
    out = str(tmp_path / "t.h5")
    proc = _start(spec, "--store", store)
    wait_for_done(out + ".manifest", 3, proc)
    os.kill(rank_pids(spec)[2], signal.SIGKILL)
    _end(proc, spec)
    assert proc.returncode != 0                 # mpirun ends the job when a rank dies
    n_done = sum(e["event"] == "done" for e in read_events(out + ".manifest"))
    assert 3 <= n_done < 18, "the kill came too late to test anything"
    _resume_and_compare(spec, out, reference, n_done)


def test_sigusr1_to_mpirun_stops_gracefully(tmp_path, reference):
    """mpirun forwards SIGUSR1 to every rank: the run drains and closes, exit 3."""
    spec = write_spec(str(tmp_path))
    out = str(tmp_path / "t.h5")
    proc = _start(spec)
    wait_for_done(out + ".manifest", 3, proc)
    proc.send_signal(signal.SIGUSR1)
    err = _end(proc, spec)
    assert proc.returncode == 3, err
    assert "signal SIGUSR1" in err and "run the same command again to resume" in err
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert ends[-1]["exit_code"] == 3
    assert "no task would be redone" in run_campaign_cli("verify", out, check=0).stdout
    n_done = sum(e["event"] == "done" for e in read_events(out + ".manifest"))
    _resume_and_compare(spec, out, reference, n_done)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sigterm_or_ctrl_c_to_mpirun_kills_the_ranks_and_the_run_resumes(tmp_path, reference,
                                                                         sig):
    """mpirun passes SIGTERM (and Ctrl-C's SIGINT) on to the ranks, then kills them about two
    seconds later, drained or not: with tasks of 3 s in flight the run cannot end itself, so
    mpirun exits 1 and the manifest has no end for the run. What was confirmed stays, and the
    next run finishes the rest."""
    spec = write_spec(str(tmp_path))
    out = str(tmp_path / "t.h5")
    proc = _start(spec, "--bundle-seconds", "0", slow={"FBMSWEEP_INJECT": "sleep3:*"})
    wait_for_done(out + ".manifest", 2, proc)
    t0 = time.time()
    proc.send_signal(sig)
    err = _end(proc, spec)
    took = time.time() - t0
    # (the manager's "stopping: signal SIGTERM" reached mpirun's output with tasks of 0.5 s
    # and not with these: no assertion on it)
    assert proc.returncode == 1 and 1.0 < took < 30, (proc.returncode, took, err)
    events = read_events(out + ".manifest")
    last_start = max(i for i, e in enumerate(events) if e.get("phase") == "start")
    assert not any(e.get("phase") == "end" for e in events[last_start:])
    n_done = sum(e["event"] == "done" for e in events)
    assert n_done < 18
    _resume_and_compare(spec, out, reference, n_done)


@pytest.mark.skipif(not os.path.exists(MPICH_PY), reason="no .venv/ built with MPICH")
def test_an_mpich_build_under_open_mpi_is_refused(tmp_path):
    """The MPICH environment's python under Open MPI's mpirun: every rank a world of one."""
    spec = write_spec(str(tmp_path))
    p = run("run", spec, python=MPICH_PY)
    assert p.returncode == 2, p.stderr
    errors = [line for line in p.stderr.splitlines() if line.startswith("fbm-campaign: error")]
    assert len(errors) == 1, p.stderr                      # rank 0 of each world alone says it
    assert "by Open MPI's mpirun (OMPI_COMM_WORLD_SIZE=3)" in errors[0]
    assert "(MPICH Version: " in errors[0] and "mpiexec.mpich" in errors[0]
    assert os.listdir(tmp_path) == ["t.yaml"]              # nothing was written
