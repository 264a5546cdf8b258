"""A real single-node Slurm cluster on this machine, for the tests of ``jobs/slurm.sbatch``.

Debian's packages (``munge slurmctld slurmd slurm-client``, installed by scripts/setup.sh), run
without systemd: a ``munged`` of our own (as the munge user, its socket and key in our folder),
``slurmctld -D`` and ``slurmd -D`` detached with ``setsid``, every file (config, state, spool,
logs, pid files) under one fresh folder, on ports nobody else uses. ``stop()`` cancels every
job, then ends every process that carries our ``SLURM_CONF`` (daemons, step daemons, job
tasks) by PID, and leaves nothing running behind.

Measured facts this relies on (Debian 12, Slurm 22.05.8): every client command needs
``SLURM_CONF``; ``sched_interval=2,bf_interval=2`` cut the requeue delay from ~120 s to ~12 s;
a node declared with more CPUs than the machine has (``SlurmdParameters=config_overrides``)
runs several 3-rank jobs at once on two cores; time limits are whole minutes, checked every
~30 s.

Run ``python tests/slurm_cluster.py FOLDER`` to start one by hand (Ctrl-C stops it).
"""
from __future__ import annotations

import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import time

DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "srun")


def missing_programs():
    """The Slurm and munge programs this machine lacks (empty: a cluster can start)."""
    return [p for p in DAEMONS if shutil.which(p) is None
            and not os.path.exists(f"/usr/sbin/{p}")]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _program(name):
    return shutil.which(name) or f"/usr/sbin/{name}"


class SlurmCluster:
    """One node (this host, ``hostname -s``), one partition, jobs run as root."""

    def __init__(self, folder, cpus=32):
        self.folder = os.path.abspath(folder)
        self.cpus = cpus
        self.node = socket.gethostname().split(".")[0]
        self.conf = os.path.join(self.folder, "slurm.conf")
        self._procs = {}

    # -- environment for client commands ---------------------------------------------------
    @property
    def env(self):
        """os.environ plus SLURM_CONF: what every sbatch/squeue/scontrol call needs."""
        return dict(os.environ, SLURM_CONF=self.conf)

    def command(self, *argv, timeout=30, check=True):
        """Run a Slurm client command against this cluster; returns its stdout."""
        p = subprocess.run(argv, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and p.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} exited {p.returncode}: {p.stderr.strip()}")
        return p.stdout

    # -- start and stop --------------------------------------------------------------------
    def start(self, timeout=60):
        munge = pwd.getpwnam("munge")
        mdir = os.path.join(self.folder, "munge")
        for sub in ("state", "spool", "log"):
            os.makedirs(os.path.join(self.folder, sub), exist_ok=True)
        os.makedirs(mdir, exist_ok=True)
        os.chmod(self.folder, 0o755)        # munged runs as munge and must reach its folder
        os.chown(mdir, munge.pw_uid, munge.pw_gid)
        os.chmod(mdir, 0o755)          # clients need to reach the socket
        key = os.path.join(mdir, "munge.key")
        with open(key, "wb") as fh:
            fh.write(os.urandom(1024))
        os.chown(key, munge.pw_uid, munge.pw_gid)
        os.chmod(key, 0o400)
        sock = os.path.join(mdir, "munge.socket")
        self._spawn("munged", ["runuser", "-u", "munge", "--", _program("munged"), "-F",
                               f"--socket={sock}", f"--key-file={key}",
                               f"--pid-file={mdir}/munged.pid", f"--log-file={mdir}/munged.log",
                               f"--seed-file={mdir}/munged.seed"])
        self._wait(lambda: os.path.exists(sock), timeout, "munged did not create its socket")
        self._write_conf(sock)
        self._spawn("slurmctld", [_program("slurmctld"), "-D", "-f", self.conf])
        self._spawn("slurmd", [_program("slurmd"), "-D", "-f", self.conf, "-N", self.node])

        def ready():
            p = subprocess.run(["sinfo", "-h", "-o", "%T"], env=self.env, capture_output=True,
                               text=True, timeout=10)
            return p.returncode == 0 and p.stdout.strip() in ("idle", "mixed", "allocated")
        self._wait(ready, timeout, "the Slurm node did not become idle")
        return self

    def stop(self):
        """Cancel every job, then end every process that carries our SLURM_CONF."""
        if "slurmctld" in self._procs and self._procs["slurmctld"].poll() is None:
            subprocess.run(["scancel", "--full", "--user=root"], env=self.env,
                           capture_output=True, timeout=30)
            deadline = time.time() + 15
            while time.time() < deadline and self._jobs_left():
                time.sleep(0.3)
        for name in ("slurmd", "slurmctld", "munged"):
            p = self._procs.pop(name, None)
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for pid in self._ours():              # step daemons and tasks left behind
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- jobs ------------------------------------------------------------------------------
    def job(self, job_id):
        """{field: value} of ``scontrol show job`` (JobState, Restarts, ExitCode, ...)."""
        out = self.command("scontrol", "-o", "show", "job", str(job_id))
        fields = {}
        for item in out.split():
            key, _, value = item.partition("=")
            fields[key] = value
        return fields

    def wait_job(self, job_id, timeout, states=("COMPLETED", "FAILED", "CANCELLED",
                                                "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY")):
        """Wait until the job is in a final state that no requeue follows; its fields.

        A requeue is decided by the batch script after its step ends; in a time limit's
        teardown Slurm shows TIMEOUT while the script still decides (up to KillWait / 2 for
        the launcher, then a Python start). Only the script requeues, so the state is final
        once no process of the job is left, read again after that."""
        deadline = time.time() + timeout
        while True:
            info = self.job(job_id)
            if (info.get("JobState") in states and info.get("BatchFlag") != "2"
                    and not self.job_processes(job_id)):
                again = self.job(job_id)
                if again.get("JobState") in states and again.get("Restarts") == info.get(
                        "Restarts"):
                    return again
            if time.time() > deadline:
                raise TimeoutError(f"job {job_id} still {info.get('JobState')} after "
                                   f"{timeout} s (restarts {info.get('Restarts')}, "
                                   f"processes {sorted(self.job_processes(job_id))})")
            time.sleep(1)

    def job_processes(self, job_id):
        """PIDs of the processes of job job_id on this cluster: its batch script and all it
        started (each carries SLURM_JOB_ID; the daemons do not)."""
        return self._ours(f"SLURM_JOB_ID={job_id}".encode())

    # -- internals -------------------------------------------------------------------------
    def _spawn(self, name, argv):
        log = open(os.path.join(self.folder, "log", f"{name}.out"), "ab")
        env = dict(os.environ, SLURM_CONF=self.conf)
        self._procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                             stdin=subprocess.DEVNULL, env=env,
                                             start_new_session=True)
        log.close()

    def _wait(self, ready, timeout, what):
        deadline = time.time() + timeout
        while not ready():
            for name, p in self._procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{what}: {name} exited {p.returncode} (logs in "
                                       f"{self.folder}/log)")
            if time.time() > deadline:
                raise RuntimeError(f"{what} within {timeout} s (logs in {self.folder}/log)")
            time.sleep(0.2)

    def _jobs_left(self):
        p = subprocess.run(["squeue", "-h", "-o", "%i"], env=self.env, capture_output=True,
                           text=True, timeout=10)
        return p.returncode == 0 and bool(p.stdout.strip())

    def _ours(self, also=None):
        """PIDs of every process whose environment holds our SLURM_CONF (and ``also``)."""
        want = f"SLURM_CONF={self.conf}".encode()
        pids = set()
        for entry in os.listdir("/proc"):
            if not entry.isdigit() or int(entry) == os.getpid():
                continue
            try:
                with open(f"/proc/{entry}/environ", "rb") as fh:
                    env = fh.read().split(b"\0")
            except OSError:
                continue
            if want in env and (also is None or also in env):
                pids.add(int(entry))
        return pids

    def _write_conf(self, munge_socket):
        d = self.folder
        lines = [
            "ClusterName=fbmtest",
            f"SlurmctldHost={self.node}(127.0.0.1)",
            "SlurmUser=root",
            "SlurmdUser=root",
            f"SlurmctldPort={_free_port()}",
            f"SlurmdPort={_free_port()}",
            "AuthType=auth/munge",
            "CredType=cred/munge",
            f"AuthInfo=socket={munge_socket},cred_expire=10",
            f"StateSaveLocation={d}/state",
            f"SlurmdSpoolDir={d}/spool",
            f"SlurmctldPidFile={d}/slurmctld.pid",
            f"SlurmdPidFile={d}/slurmd.pid",
            f"SlurmctldLogFile={d}/log/slurmctld.log",
            f"SlurmdLogFile={d}/log/slurmd.log",
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/none",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core",
            "MpiDefault=none",
            "JobRequeue=1",
            # Slurm's default: the batch script decides in the second half of it, with one
            # Python start (2 s, and 3 s and more beside six other jobs: 5 s left too little).
            "KillWait=30",
            "OverTimeLimit=0",
            "InactiveLimit=0",
            "MinJobAge=600",
            "ReturnToService=2",
            "SchedulerParameters=sched_interval=2,bf_interval=2",
            "SlurmdParameters=config_overrides",
            "AccountingStorageType=accounting_storage/none",
            "JobCompType=jobcomp/none",
            f"NodeName={self.node} NodeAddr=127.0.0.1 CPUs={self.cpus} State=UNKNOWN",
            f"PartitionName=test Nodes={self.node} Default=YES MaxTime=INFINITE State=UP",
        ]
        with open(self.conf, "w") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    folder = sys.argv[1] if len(sys.argv) > 1 else "/tmp/fbm-slurm"
    os.makedirs(folder, exist_ok=True)
    cluster = SlurmCluster(folder).start()
    print(f"export SLURM_CONF={cluster.conf}", flush=True)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        signal.pause()
    except KeyboardInterrupt:
        pass
    finally:
        cluster.stop()
