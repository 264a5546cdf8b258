"""jobs/slurm.sbatch against a real single-node Slurm (tests/slurm_cluster.py), as a user runs it.

Every job goes through ``sbatch jobs/slurm.sbatch SPEC`` with the script's defaults, changing
only what a 1-minute allocation needs: ranks, time, and the warning's lead (FBMSWEEP_LEAD and
--signal, which must agree); two more run the signalled case under Open MPI, as
docs/CLUSTER.md tells its users to (the environment .venv-openmpi/, ``srun --mpi=pmix`` or
Open MPI's ``mpirun``). The seven jobs are submitted together and run side by side on the
one node, so the whole module takes about as long as its longest job (a few minutes); each
test then waits for its own job. Time limits are whole minutes and checked every ~30 s, so a
1-minute job is warned 10-28 s after its start and killed 83-88 s after it: every assertion
holds across that spread.
"""
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile

import h5py
import pytest

from campaign.manifest import read_events
from conftest import assert_files_equal, run_campaign_cli, write_spec
from slurm_cluster import SlurmCluster, missing_programs

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SBATCH = os.path.join(REPO, "jobs", "slurm.sbatch")
VENV = os.path.dirname(os.path.dirname(sys.executable))
OPENMPI_VENV = os.path.join(REPO, ".venv-openmpi")


def _slurm_has_pmix():
    """Whether Slurm has its PMIx plugin (srun --mpi=pmix), through which Open MPI's ranks
    join; Debian's has it once libpmix2 is installed (it comes with Open MPI)."""
    plugins = f"/usr/lib/{platform.machine()}-linux-gnu/slurm-wlm"
    return os.path.isdir(plugins) and any(n.startswith("mpi_pmix") for n in os.listdir(plugins))


OPENMPI_BUILT = os.path.exists(os.path.join(OPENMPI_VENV, "bin", "python"))
OPENMPI = OPENMPI_BUILT and _slurm_has_pmix()
# Open MPI's own launcher (Debian names it mpirun.openmpi; `mpirun` is MPICH's here, as
# scripts/setup.sh leaves the alternatives). As root it must be told that is intended.
OPENMPI_MPIRUN = shutil.which("mpirun.openmpi") if OPENMPI_BUILT else None
ROOT_OK = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}

# The long campaigns of cases 2 and 3: small tasks made to take 0.25 s each by sleeping first
# (FBMSWEEP_INJECT), so that their length is set by the clock, not by how busy the two cores
# are. Case 2, two workers: 800 tasks, 100 s, more than the 30-90 s before the first warning in
# a 2-minute allocation (the warning may come up to 60 s early, sbatch(1): with --time=1 and a
# lead of 30 s it came 2 s after a requeued job started, before any task could finish).
# Case 3, one worker: 400 tasks, 100 s, more than the 83-88 s before the kill; slowed in the
# first allocation only (_slow_first_allocation), as the 185 to 250 tasks left would take the
# second 46 to 62 s of its 60: once its end of the campaign, the status table and all, ran
# past the limit, and Slurm called the job TIMEOUT.
SLOW = {"FBMSWEEP_INJECT": "sleep0.25:*"}
LONG = {"signal": dict(gamma="[0.0, 1.0, 2.2, 9.0]", L="[9, 17]", realizations=100),
        "nosignal": dict(gamma="[0.0, 1.0, 2.2, 9.0]", L="[9, 17]", realizations=50)}


def _skip_reason():
    if missing_programs():
        return f"Slurm is not installed ({', '.join(missing_programs())} missing; " \
               "scripts/setup.sh installs it)"
    if os.geteuid() != 0:
        return "a private Slurm cluster needs root (munged runs as the munge user)"
    return None


# `make test` runs this module alone, after the others (the marker "alone"): its 1-minute
# allocations leave about 10 s from a job's start to Slurm's warning, which a rank must
# outlive its start-up by, and beside another pytest worker's load some did not.
pytestmark = [pytest.mark.skipif(_skip_reason() is not None, reason=_skip_reason() or ""),
              pytest.mark.alone]


@pytest.fixture(scope="module")
def cluster():
    # Not under pytest's tmp_path: munged (the munge user) must reach its socket's folder.
    folder = tempfile.mkdtemp(prefix="fbm-slurm-")
    c = SlurmCluster(folder)
    try:
        c.start()
        yield c
    finally:
        c.stop()
        shutil.rmtree(folder, ignore_errors=True)


def _slow_first_allocation(folder):
    """A venv folder for FBMSWEEP_VENV whose bin/python is ours, with FBMSWEEP_INJECT (SLOW)
    kept only in a job's first allocation (SLURM_RESTART_COUNT unset or 0)."""
    os.makedirs(os.path.join(folder, "bin"))
    python = os.path.join(folder, "bin", "python")
    with open(python, "w") as fh:
        fh.write("#!/bin/sh\n"
                 '[ "${SLURM_RESTART_COUNT:-0}" = 0 ] || unset FBMSWEEP_INJECT\n'
                 f'exec {shlex.quote(os.path.join(VENV, "bin", "python"))} "$@"\n')
    os.chmod(python, 0o755)
    return folder


def _sbatch(cluster, folder, spec, *options, script=SBATCH, env=None):
    """Submit the batch script from ``folder`` (the submit directory); returns the job id."""
    environ = dict(cluster.env, **{"FBMSWEEP_VENV": VENV, **(env or {})})
    p = subprocess.run(["sbatch", "--parsable", *options, script, spec], cwd=folder,
                       env=environ, capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip().split(";")[0]


@pytest.fixture(scope="module")
def jobs(cluster, tmp_path_factory):
    """Submit all seven cases at once; one-process references of the long campaigns."""
    # The references first: they also compile the kernels every job runs into numba's cache
    # (shared by both environments), which the jobs would otherwise do in each of their ranks
    # inside 1-minute allocations, were this module to run first.
    references = {}
    for name in LONG:        # one process, no sleeping: what the Slurm runs must equal
        folder = str(tmp_path_factory.mktemp(f"reference-{name}"))
        run_campaign_cli("run", write_spec(folder, name="long", **LONG[name]), check=0)
        references[name] = os.path.join(folder, "long.h5")
    out = {}
    case = {}
    for name in ("small", "signal", "nosignal", "toolong", "singleton", "openmpi",
                 "openmpi-mpirun"):
        case[name] = str(tmp_path_factory.mktemp(name))

    spec = write_spec(case["small"], name="small")
    out["small"] = (_sbatch(cluster, case["small"], spec, "--ntasks=3", "--time=10"), spec)

    spec = write_spec(case["signal"], name="long", **LONG["signal"])
    out["signal"] = (_sbatch(cluster, case["signal"], spec, "--ntasks=3", "--time=2",
                             "--signal=USR1@30", env={"FBMSWEEP_LEAD": "30", **SLOW}), spec)

    # Signal disabled as a user would do it: the --signal line deleted, the lead set to 0.
    script = os.path.join(case["nosignal"], "nosignal.sbatch")
    with open(SBATCH) as src, open(script, "w") as dst:
        dst.writelines(line for line in src if not line.startswith("#SBATCH --signal"))
    spec = write_spec(case["nosignal"], name="long", **LONG["nosignal"])
    out["nosignal"] = (_sbatch(cluster, case["nosignal"], spec, "--ntasks=2", "--time=1",
                               script=script,
                               env={"FBMSWEEP_LEAD": "0", **SLOW, "FBMSWEEP_VENV":
                                    _slow_first_allocation(os.path.join(case["nosignal"],
                                                                        "venv"))}), spec)

    # L = 513 by the direct method: about 50 s a task, more than the 30 s a 1-minute
    # allocation leaves after the lead.
    spec = write_spec(case["toolong"], name="toolong", gamma="[2.2]", L="[513]",
                      realizations=1, maps=0, extra="method: direct\n")
    out["toolong"] = (_sbatch(cluster, case["toolong"], spec, "--ntasks=2", "--time=1",
                              "--signal=USR1@30", env={"FBMSWEEP_LEAD": "30"}), spec)

    # The signalled case again under Open MPI: Slurm's warning must reach its ranks too.
    if OPENMPI:
        spec = write_spec(case["openmpi"], name="long", **LONG["signal"])
        out["openmpi"] = (_sbatch(cluster, case["openmpi"], spec, "--ntasks=3", "--time=2",
                                  "--signal=USR1@30",
                                  env={"FBMSWEEP_LEAD": "30", "FBMSWEEP_VENV": OPENMPI_VENV,
                                       "FBMSWEEP_LAUNCH": "srun --mpi=pmix --wait=60",
                                       **SLOW}), spec)

    # And under Open MPI's mpirun, which starts the ranks on this node itself, outside every
    # job step: Slurm's warning does not reach them, and the run ends by its --time-limit.
    if OPENMPI_MPIRUN:
        spec = write_spec(case["openmpi-mpirun"], name="long", **LONG["signal"])
        out["openmpi-mpirun"] = (
            _sbatch(cluster, case["openmpi-mpirun"], spec, "--ntasks=3", "--time=2",
                    "--signal=USR1@30",
                    env={"FBMSWEEP_LEAD": "30", "FBMSWEEP_VENV": OPENMPI_VENV,
                         "FBMSWEEP_LAUNCH": OPENMPI_MPIRUN, **ROOT_OK, **SLOW}), spec)

    spec = write_spec(case["singleton"], name="single")
    out["singleton"] = (_sbatch(cluster, case["singleton"], spec, "--ntasks=3", "--time=10",
                                env={"FBMSWEEP_LAUNCH": "srun --mpi=none"}), spec)

    return out, references


def _finish(cluster, jobs, name, timeout):
    """(final job fields, the job's output text, spec path, campaign file) of one case."""
    job_id, spec = jobs[0][name]
    info = cluster.wait_job(job_id, timeout)
    folder = os.path.dirname(spec)
    outs = [n for n in os.listdir(folder) if n.endswith(f"-{job_id}.out")]
    assert outs == [f"fbmsweep-{job_id}.out"], outs          # %x-%j.out
    with open(os.path.join(folder, outs[0])) as fh:
        text = fh.read()
    h5 = os.path.splitext(spec)[0] + ".h5"
    return info, text, spec, h5


def _stops(text):
    return re.findall(r"fbmsweep: stop: (.*)", text)


def test_small_campaign_completes_in_one_allocation(cluster, jobs):
    info, text, spec, h5 = _finish(cluster, jobs, "small", 300)
    assert info["JobState"] == "COMPLETED" and info["ExitCode"] == "0:0", (info, text)
    assert info["Restarts"] == "0"
    assert _stops(text) == ["campaign complete: 18/18 tasks done"], text
    # the status table, with ten minutes left (not in the last 30 s: see the killed case)
    assert "tasks done/total per (gamma, L)" in text and "total: 18 done" in text, text
    with h5py.File(h5, "r") as f:
        assert f.attrs["last_run_ranks"] == 3
        assert set(f["tasks"]["rank"][:].tolist()) <= {1, 2}    # rank 0 manages only
    run_campaign_cli("verify", h5, check=0)
    ref = os.path.join(os.path.dirname(spec), "ref")
    os.mkdir(ref)
    run_campaign_cli("run", write_spec(ref, name="small"), check=0)
    assert_files_equal(h5, os.path.join(ref, "small.h5"))


def _assert_resumed_to_completion(info, text, h5, reference, total):
    assert info["JobState"] == "COMPLETED" and info["ExitCode"] == "0:0", (info, text)
    assert int(info["Restarts"]) >= 1, text                     # it needed a requeue
    assert "requeueing job" in text
    assert _stops(text) == [f"campaign complete: {total}/{total} tasks done"], text
    run_campaign_cli("verify", h5, check=0)
    assert_files_equal(h5, reference)
    done = [e["task"] for e in read_events(h5 + ".manifest") if e["event"] == "done"]
    assert len(done) == len(set(done)) == total                 # no task done twice


def _assert_drained_on_the_warning_and_completed(cluster, jobs, case):
    """The signalled case: drained on the warning, requeued, completed; (job text, file)."""
    info, text, spec, h5 = _finish(cluster, jobs, case, 480)
    _assert_resumed_to_completion(info, text, h5, jobs[1]["signal"], 800)
    assert "stopping: signal SIGUSR1" in text                   # drained on the warning
    ends = [e for e in read_events(h5 + ".manifest") if e.get("phase") == "end"]
    assert ends and all(e["exit_code"] in (0, 3) for e in ends)
    return text, h5


def test_signalled_campaign_requeues_and_completes(cluster, jobs):
    text, _ = _assert_drained_on_the_warning_and_completed(cluster, jobs, "signal")
    # slurmstepd's "*** STEP j.0 ON node CANCELLED AT time ***" would follow a SIGTERM warning
    # although the step runs on; "... CANCELLED AT time DUE TO JOB REQUEUE ***" is true.
    assert not re.search(r"STEP \S+ ON \S+ CANCELLED AT \S+ \*\*\*", text), text


@pytest.mark.skipif(not OPENMPI, reason="no .venv-openmpi/ (scripts/setup.sh makes it) or no "
                    "PMIx plugin in Slurm")
def test_signalled_campaign_requeues_and_completes_under_open_mpi(cluster, jobs):
    _, h5 = _assert_drained_on_the_warning_and_completed(cluster, jobs, "openmpi")
    with h5py.File(h5, "r") as f:
        assert f.attrs["mpi_library"].startswith("Open MPI v") and f.attrs["last_run_ranks"] == 3


@pytest.mark.skipif(not OPENMPI_MPIRUN, reason="no .venv-openmpi/ or no mpirun.openmpi "
                    "(scripts/setup.sh installs and builds both)")
def test_campaign_under_open_mpis_mpirun_ends_by_its_time_limit_and_completes(cluster, jobs):
    info, text, spec, h5 = _finish(cluster, jobs, "openmpi-mpirun", 480)
    _assert_resumed_to_completion(info, text, h5, jobs[1]["signal"], 800)
    # The ranks never see the warning; the run's own clock stops it, before the limit.
    assert "stopping: signal" not in text and "stopping: time limit" in text, text
    assert "DUE TO TIME LIMIT" not in text
    ends = [e for e in read_events(h5 + ".manifest") if e.get("phase") == "end"]
    assert ends and all(e["exit_code"] in (0, 3) for e in ends)
    with h5py.File(h5, "r") as f:
        assert f.attrs["mpi_library"].startswith("Open MPI v") and f.attrs["last_run_ranks"] == 3


def test_killed_at_the_limit_still_completes(cluster, jobs):
    info, text, spec, h5 = _finish(cluster, jobs, "nosignal", 480)
    _assert_resumed_to_completion(info, text, h5, jobs[1]["nosignal"], 400)
    assert "DUE TO TIME LIMIT" in text                          # Slurm's own teardown
    assert "this shell was signalled" in text                   # and the shell survived it


def test_task_longer_than_any_allocation_stops_requeueing(cluster, jobs):
    info, text, spec, h5 = _finish(cluster, jobs, "toolong", 300)
    assert info["Restarts"] == "0" and info["ExitCode"] == "5:0", (info, text)
    assert "no pending task fits in the time limit" in text and "L513-g2.2-r0" in text
    assert _stops(text) == ["a pending task is longer than an allocation of this size can "
                            "hold (see the line above); not requeueing: ask for a longer "
                            "--time"], text


def test_singleton_worlds_are_refused(cluster, jobs):
    info, text, spec, h5 = _finish(cluster, jobs, "singleton", 300)
    assert info["Restarts"] == "0" and info["ExitCode"] == "2:0", (info, text)
    assert text.count("MPI sees a world of 1 process") == 1, text   # said once, not 3 times
    assert "srun --mpi=pmi2" in text
    assert not os.path.exists(h5) and not os.path.exists(h5 + ".manifest")  # nothing written
    assert len(_stops(text)) == 1
