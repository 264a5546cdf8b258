"""Campaign throughput at cluster scale: bundles, group commit, the manager's own cost.

Four measurements, each the median of ``--repeats`` runs in fresh folders, bundled (``--bundle-
seconds 1``, the default) side by side with unbundled (``--bundle-seconds 0``):

1. **Worker efficiency**: L = 33 and L = 65 tasks, 2 workers (``mpiexec -n 3``), both stores.
   Efficiency = summed simulation time / (wall time x workers), wall time from the first task
   handed out to the last one confirmed (start-up and close excluded), from the manifest.
2. **Confirmations per second** with trivial tasks (L = 5, ``record: {maps: 0, stress:
   false}``) at 3, 9, 17 and 33 ranks (oversubscribed on this machine's cores).
3. **The manager alone**: its loop (``Manager.run_mpi`` and the real ``record``: manifest
   appends and fsyncs, and in the funnel store the HDF5 writes) fed by in-process fake workers
   that answer every bundle at once with a ready row, so that the manager's own cost per task is
   seen apart from the workers. The fake workers' one row copy per task is included.
4. **Start-up and close** against the number of ranks: from the launch to the run's start
   event, and from the last confirmation to the exit of ``mpiexec``.

    .venv/bin/python bench/bench_throughput.py [--repeats 3] [--quick]
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import mpiexec_command  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from bench_sim import machine  # noqa: E402

from campaign.manifest import read_events  # noqa: E402


def spec_text(L, n_gamma, realizations, record="{maps: 0, stress: false}"):
    gammas = "[" + ", ".join(f"{0.5 * k:g}" for k in range(n_gamma)) + "]"
    return textwrap.dedent(f"""\
        name: bench
        output: bench.h5
        seed: 1
        grid:
          gamma: {gammas}
          L: [{L}]
          realizations: {realizations}
        record: {record}
        method: direct
        """)


def one_run(L, n_gamma, realizations, ranks, store, bundle):
    """A dict of: efficiency, rate (confirmations/s), startup and close seconds."""
    folder = tempfile.mkdtemp(prefix="fbm-bench-")
    try:
        spec = os.path.join(folder, "bench.yaml")
        with open(spec, "w") as fh:
            fh.write(spec_text(L, n_gamma, realizations))
        cmd = [sys.executable, "-m", "campaign", "run", spec, "--store", store,
               "--bundle-seconds", str(bundle)]
        if ranks > 1:
            cmd = [mpiexec_command(), "-n", str(ranks), *cmd]
        t_launch = time.time()
        subprocess.run(cmd, check=True, capture_output=True)
        t_exit = time.time()
        events = read_events(os.path.join(folder, "bench.h5.manifest"))
        start = next(e["time"] for e in events if e.get("phase") == "start")
        first = min(e["time"] for e in events if e["event"] == "started")
        done = [e["time"] for e in events if e["event"] == "done"]
        with h5py.File(os.path.join(folder, "bench.h5"), "r") as f:
            sim_time = float(np.sum(f["tasks"]["wall_time"][:]))
        wall = max(done) - first
        workers = max(1, ranks - 1)
        return {"efficiency": sim_time / (wall * workers), "rate": len(done) / wall,
                "startup": start - t_launch, "close": t_exit - max(done)}
    finally:
        shutil.rmtree(folder)


def median_run(repeats, *args):
    runs = [one_run(*args) for _ in range(repeats)]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


# -- the manager alone, fed by fake workers ----------------------------------------------------

class FakeWorkers:
    """Stands in for the MPI communicator of ``Manager.run_mpi``: every bundle sent to a
    worker is answered at once with a finished row per task (a copy of a template)."""

    def __init__(self, size, template, arrays):
        from mpi4py import MPI
        self.size, self.rank = size, 0
        self._template, self._arrays = template, arrays
        self._answers = []
        self._any = MPI.ANY_SOURCE

    def send(self, obj, dest, tag):
        if obj is None:
            return
        outcomes = []
        for index, row in obj["tasks"]:
            out = self._template.copy()
            for name in ("id", "gamma", "L", "realization", "seed", "lrow", "map_row"):
                out[name] = row[name]
            outcomes.append(("done", index, out, self._arrays))
        self._answers.append((dest, {"outcomes": outcomes, "ioerror": None}))

    def iprobe(self, source, tag, status=None):
        if not self._answers:
            return False
        if status is not None:
            status.Set_source(self._answers[0][0])
        return True

    def recv(self, source, tag):
        return self._answers.pop(0)[1]

    def Abort(self, code):
        raise SystemExit(code)


def manager_alone(n_tasks, workers, store, bundle):
    """Confirmations per second of the manager's loop and record, fake workers."""
    import sim
    from campaign.manifest import CampaignLock
    from campaign.run import RunOptions, _layout, _manage, make_plan
    from campaign.scheduler import StopFlag
    from campaign.spec import parse_spec
    from campaign.store import Layout, encode, open_datasets
    folder = tempfile.mkdtemp(prefix="fbm-bench-")
    try:
        spec_path = os.path.join(folder, "bench.yaml")
        text = spec_text(5, 10, n_tasks // 10)
        with open(spec_path, "w") as fh:
            fh.write(text)
        spec = parse_spec(text, spec_path)
        layout = Layout(spec.maps, spec.stress)
        plan = make_plan(spec)
        comm = FakeWorkers(workers + 1, None, None)
        comm.bcast = lambda obj, root=0: obj
        comm.Barrier = lambda: None
        f = _layout(spec, comm, "funnel", layout, plan, {"format": "fbmsweep-campaign",
                                                         "name": "bench"})
        _, first = plan.todo.item(0)
        real = sim.simulate(5, 0.0, seed=1, method="direct")
        template, arrays = encode(first, real, layout)
        comm._template = template
        comm._arrays = arrays if store == "funnel" else None
        datasets = open_datasets(f) if store == "funnel" else None
        options = RunOptions(bundle_seconds=bundle)
        lock = CampaignLock(spec.output)
        devnull = open(os.devnull, "w")
        t0 = time.perf_counter()
        code, _ = _manage(spec, comm, f, datasets, store, plan, layout, lock, StopFlag(),
                          None, options, devnull)
        seconds = time.perf_counter() - t0
        devnull.close()
        f.close()
        assert code == 0, code
        return n_tasks / seconds
    finally:
        shutil.rmtree(folder)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="fewer tasks and rank counts")
    args = p.parse_args(argv)
    R = args.repeats
    print(f"# campaign throughput\n# machine: {machine()}\n# median of {R} runs\n")

    print("## worker efficiency, 2 workers (mpiexec -n 3), start-up and close excluded\n")
    print("| L | tasks | store | unbundled | bundled |")
    print("|---:|---:|---|---:|---:|")
    # about 10 s of simulation per worker (6 s with --quick)
    for L, n_gamma, reals in ((33, 10, 1000 if args.quick else 1600),
                              (65, 10, 80 if args.quick else 120)):
        for store in ("funnel", "parallel"):
            cells = [median_run(R, L, n_gamma, reals, 3, store, b)["efficiency"]
                     for b in (0, 1)]
            print(f"| {L} | {n_gamma * reals} | {store} | {100 * cells[0]:.1f} % | "
                  f"{100 * cells[1]:.1f} % |", flush=True)

    print("\n## confirmations per second, trivial tasks (L = 5), and start-up / close\n")
    print("| ranks | store | unbundled /s | bundled /s | start-up s | close s |")
    print("|---:|---|---:|---:|---:|---:|")
    for ranks in ((3, 9) if args.quick else (3, 9, 17, 33)):
        for store in ("funnel", "parallel"):
            runs = [median_run(R, 5, 10, 100 if args.quick else 300, ranks, store, b)
                    for b in (0, 1)]
            print(f"| {ranks} | {store} | {runs[0]['rate']:.0f} | {runs[1]['rate']:.0f} | "
                  f"{runs[1]['startup']:.2f} | {runs[1]['close']:.2f} |", flush=True)

    print("\n## the manager alone, fed by in-process fake workers\n")
    print("| workers | store | unbundled /s | bundled /s |")
    print("|---:|---|---:|---:|")
    n = 5000 if args.quick else 20000
    for workers in (2, 32, 500):
        for store in ("funnel", "parallel"):
            rates = [statistics.median(manager_alone(n, workers, store, b) for _ in range(R))
                     for b in (0, 1)]
            print(f"| {workers} | {store} | {rates[0]:.0f} | {rates[1]:.0f} |", flush=True)


if __name__ == "__main__":
    main()
