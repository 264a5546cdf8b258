"""What the batch script relies on, without a Slurm: the world check, `status --counts`, exit 5."""
import os
import re
import subprocess
import sys

import h5py
import pytest

from campaign.cluster import library_name, requested_world, world_mismatch
from campaign.store import DONE
from conftest import campaign_cmd, mpiexec_command, run_campaign_cli, write_spec


@pytest.mark.parametrize("environ, asked", [
    ({}, None),
    ({"SLURM_NTASKS": "3", "SLURM_PROCID": "0"}, None),          # the batch shell itself
    ({"SLURM_STEP_NUM_TASKS": "3", "SLURM_PROCID": "2"}, (3, 2)),
    ({"PMI_SIZE": "4", "PMI_RANK": "1", "SLURM_STEP_NUM_TASKS": "1"}, (4, 1)),   # mpirun
    ({"OMPI_COMM_WORLD_SIZE": "5", "OMPI_COMM_WORLD_RANK": "0"}, (5, 0)),
    ({"PMI_SIZE": "junk", "SLURM_STEP_NUM_TASKS": "2"}, (2, 0)),
])
def test_requested_world(environ, asked):
    got = requested_world(environ)
    assert (got if got is None else got[:2]) == asked


def test_world_mismatch_only_for_a_singleton_of_several():
    assert world_mismatch(3, {"SLURM_STEP_NUM_TASKS": "3"}) is None
    assert world_mismatch(1, {"SLURM_STEP_NUM_TASKS": "1"}) is None
    assert world_mismatch(1, {"SLURM_NTASKS": "3"}) is None
    message, first = world_mismatch(1, {"SLURM_STEP_NUM_TASKS": "3", "SLURM_PROCID": "1"})
    assert "one of 3 tasks" in message and "srun --mpi=pmi2" in message and not first


def test_a_launcher_of_the_other_mpi_is_named():
    """Installing Open MPI makes its mpirun the system's: with an mpi4py built with MPICH
    every rank is a world of one, and the message says which two libraries met."""
    mpich = library_name("MPICH Version:\t4.0.2\nMPICH Release date:\tThu Apr  7 2022\n")
    assert mpich == "MPICH Version:\t4.0.2"
    message, first = world_mismatch(1, {"OMPI_COMM_WORLD_SIZE": "3", "OMPI_COMM_WORLD_RANK": "0"},
                                    mpich)
    assert first and "(MPICH Version: 4.0.2)" in message
    assert "not built with Open MPI" in message and "mpiexec.mpich" in message
    ompi = library_name("Open MPI v4.1.4, package: Debian OpenMPI, ident: 4.1.4\0")
    assert ompi == "Open MPI v4.1.4, package: Debian OpenMPI, ident: 4.1.4"
    message, _ = world_mismatch(1, {"PMI_SIZE": "3"}, ompi)       # hydra and Open MPI's mpi4py
    assert "did not join the tasks" in message and "(Open MPI v4.1.4" in message
    assert world_mismatch(3, {"OMPI_COMM_WORLD_SIZE": "3"}, mpich) is None


def _env(**extra):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "OMPI_", "SLURM_"))}
    return dict(env, **extra)


def test_singleton_world_is_refused_before_anything(tmp_path):
    spec = write_spec(str(tmp_path))
    for rank, says in (("0", True), ("1", False)):
        p = subprocess.run(campaign_cmd("run", spec), capture_output=True, text=True,
                           env=_env(SLURM_STEP_NUM_TASKS="3", SLURM_PROCID=rank), timeout=120)
        assert p.returncode == 2, p.stderr
        assert ("MPI sees a world of 1 process" in p.stderr) == says, p.stderr
        assert "Traceback" not in p.stderr
    assert os.listdir(tmp_path) == ["t.yaml"]                 # no lock, no file, no log
    # The batch shell carries SLURM_NTASKS too: a one-process run there works.
    p = subprocess.run(campaign_cmd("run", spec), capture_output=True, text=True,
                       env=_env(SLURM_NTASKS="3", SLURM_PROCID="0"), timeout=300)
    assert p.returncode == 0, p.stderr


def test_counts_for_batch_scripts(tmp_path):
    spec = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[9]", realizations=2)
    p = run_campaign_cli("status", spec, "--counts", check=3)
    assert p.stdout == "0 0 4 4\n"
    env = _env(FBMSWEEP_INJECT="raise:L9-g2.2-r1")
    subprocess.run(campaign_cmd("run", spec), env=env, capture_output=True, timeout=300)
    assert run_campaign_cli("status", spec, "--counts", check=4).stdout == "3 1 0 4\n"
    assert _counts_loading(spec) == ["3 1 0 4", "4 loaded:"]
    out = str(tmp_path / "t.h5")
    assert run_campaign_cli("status", out, "--counts", check=4).stdout == "3 1 0 4\n"
    # A spec that grows the campaign: its new tasks count as pending.
    big = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[9, 17]", realizations=2)
    assert run_campaign_cli("status", big, "--counts", check=3).stdout == "3 1 4 8\n"
    # The manifest of a deleted file confirms nothing.
    os.remove(out)
    assert run_campaign_cli("status", big, "--counts", check=3).stdout == "0 0 8 8\n"


def _counts_loading(spec):
    """What `status SPEC --counts` prints, then its exit code and the heavy modules it loaded:
    the batch script asks it in the time-limit teardown, before KillWait's SIGKILL, so it
    reads the spec and the manifest without h5py, numba, MPI or the kernels (docs/CLUSTER.md)."""
    code = ("import sys\n"
            "from campaign.__main__ import main\n"
            "code = main(['status', sys.argv[1], '--counts'])\n"
            "heavy = ('h5py', 'mpi4py', 'numba', 'scipy', 'pandas', 'sim.kernels', 'sim.fast')\n"
            "print(code, 'loaded:', *sorted(m for m in heavy if m in sys.modules))\n")
    p = subprocess.run([sys.executable, "-c", code, spec], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout.splitlines()


def test_nothing_fits_the_time_limit_is_exit_5(tmp_path):
    spec = write_spec(str(tmp_path), gamma="[2.2]", L="[9, 513]", realizations=1, maps=0,
                      extra="method: direct\n")
    # The L = 9 task fits and runs; the L = 513 one (about 50 s) does not: incomplete.
    p = run_campaign_cli("run", spec, "--time-limit", "20s", check=3)
    assert "no pending task would finish in time" in p.stderr
    assert run_campaign_cli("status", spec, "--counts", check=3).stdout == "1 0 1 2\n"
    # Now nothing fits from the start: more runs of this length cannot help.
    p = run_campaign_cli("run", spec, "--time-limit", "20s", check=5)
    # (20 s less the start-up: 19 on a busy machine)
    assert re.search(r"no pending task fits in the time limit \((19|20) s left\): the "
                     r"shortest, L513-g2\.2-r0, is estimated at 51 s", p.stderr), p.stderr


def test_the_time_limit_knows_gamma_0_is_cheap(tmp_path):
    """At L = 1025 a task is estimated at 18.1 s, but at gamma = 0 (its own path) at well under
    a second: a 17 s limit runs that one, and leaves the other, instead of exit 5. The run's
    own warm-up (campaign.worker.warm_up) fills numba's cache first, so that the limit holds
    the run and not a cold compilation on a slow machine."""
    spec = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[1025]", realizations=1, maps=0)
    subprocess.run([sys.executable, "-c", "import sys; from campaign.spec import load_spec; "
                    "from campaign.worker import warm_up; warm_up(load_spec(sys.argv[1]))",
                    spec], check=True, timeout=600)
    plan = run_campaign_cli("plan", spec, check=0).stdout
    assert re.search(r"L = 1025:      1 tasks x   18\.\d+ s = .* a bundle\n", plan), plan
    assert re.search(r"L = 1025:      1 tasks x    0\.\d+ s = .* a bundle \(gamma = 0\)",
                     plan), plan
    p = run_campaign_cli("run", spec, "--time-limit", "17s", check=3)
    assert "no pending task would finish in time" in p.stderr, p.stderr
    assert run_campaign_cli("status", spec, "--counts", check=3).stdout == "1 0 1 2\n"
    with h5py.File(str(tmp_path / "t.h5"), "r") as f:
        done = f["tasks"][f["tasks"]["status"][:] == DONE]
    assert done["id"].tolist() == [b"L1025-g0.0-r0"]


@pytest.mark.parametrize("ranks", [None, 2])
def test_a_stop_signal_before_the_first_task_still_says_nothing_fits(tmp_path, ranks):
    """Slurm's warning can reach every rank before the first hand-out (a 1-minute allocation
    is warned 10-28 s after its start). The run stops at once, and must still say, with exit
    5, that the task would not have fitted: exit 3 would read as "no progress"."""
    spec = write_spec(str(tmp_path), gamma="[2.2]", L="[513]", realizations=1, maps=0,
                      extra="method: direct\n")
    code = ("import os, signal, sys\n"
            "from campaign.signals import catch_early\n"
            "catch_early()\n"
            "os.kill(os.getpid(), signal.SIGUSR1)     # every rank, as Slurm does\n"
            "from campaign.__main__ import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    cmd = [sys.executable, "-c", code, "run", spec, "--time-limit", "20s"]
    if ranks:
        cmd = [*mpiexec_command(), "-n", str(ranks), *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 5, (p.returncode, p.stderr)
    assert "stopping: signal SIGUSR1" in p.stderr, p.stderr
    assert re.search(r"no pending task fits in the time limit \(\d+ s left\): the shortest, "
                     r"L513-g2\.2-r0, is estimated at 51 s", p.stderr), p.stderr
    assert run_campaign_cli("status", spec, "--counts", check=3).stdout == "0 0 1 1\n"
    # A task that fits is not called too long: the same signal ends the run incomplete.
    p = subprocess.run([*cmd[:-2], "--time-limit", "10m"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 3 and "no pending task fits" not in p.stderr, p.stderr


def test_the_stop_signals_are_caught_before_anything_heavy_is_imported(tmp_path):
    """`fbm-campaign run` catches the stop signals before numpy, h5py, numba or MPI load
    (1.7 s here, 7 s and more on a busy node): a warning in that time would kill the rank
    with exit 138, as it did under Slurm. Seen from inside the call, on the path a run takes;
    and the package's names still load, on first use."""
    code = ("import sys\n"
            "import campaign.signals as signals\n"
            "catch = signals.catch_early\n"
            "def spy():\n"
            "    heavy = ('numpy', 'h5py', 'mpi4py', 'numba', 'yaml', 'pandas', 'sim')\n"
            "    print('loaded:', *sorted(m for m in heavy if m in sys.modules))\n"
            "    catch()\n"
            "signals.catch_early = spy\n"
            "from campaign.__main__ import main\n"
            "code = main(['run', sys.argv[1]])\n"
            "from campaign import run_campaign, SpecError\n"
            "print(code, run_campaign.__module__, SpecError.__module__)\n")
    missing = str(tmp_path / "missing.yaml")
    p = subprocess.run([sys.executable, "-c", code, missing], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == ["loaded:", "2 campaign.run campaign.spec"], p.stdout
    assert "missing.yaml" in p.stderr, p.stderr


def test_a_stop_signal_while_starting_is_noted_and_stops_the_run_at_once():
    """Slurm's warning may come before the run has its handlers (up to a minute early): from
    the first line of `run` it is noted, and the run then stops at once instead of dying."""
    code = ("import os, signal\n"
            "from campaign.signals import catch_early\n"
            "catch_early()\n"
            "os.kill(os.getpid(), signal.SIGUSR1)       # while 'importing numba'\n"
            "from campaign.scheduler import StopFlag\n"
            "flag = StopFlag()\n"
            "print(flag.reason)\n"
            "flag.install()\n"
            "print(flag.reason)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["None", "SIGUSR1"]
