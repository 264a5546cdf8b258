"""Benchmark of the campaign machinery: per-task overhead, and 2 workers against 1.

* Overhead: a campaign of tiny L = 9 tasks (the simulation itself takes ~0.1 ms), run under
  ``mpiexec -n 2`` (one worker) for each storage path, and in one process. Overhead per task =
  wall time between the first and the last confirmed task / tasks - mean simulation time.
* Throughput: L = 65 tasks under ``mpiexec -n 2`` (1 worker) and ``-n 3`` (2 workers), parallel
  store; tasks per second from the manifest's timestamps (start-up excluded).

Every figure is the median of ``--repeats`` runs, each in a fresh folder.

    .venv/bin/python bench/bench_campaign.py
"""
import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import mpiexec_command  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from bench_sim import machine  # noqa: E402

from campaign.manifest import read_events  # noqa: E402


def spec_text(L, gammas, realizations):
    return textwrap.dedent(f"""\
        name: bench
        output: bench.h5
        seed: 1
        grid:
          gamma: {gammas}
          L: [{L}]
          realizations: {realizations}
        record: {{maps: 0}}
        """)


def one_run(L, gammas, realizations, ranks, store):
    """(tasks per second between first and last confirmation, mean simulation seconds)."""
    folder = tempfile.mkdtemp(prefix="fbm-bench-")
    try:
        spec = os.path.join(folder, "bench.yaml")
        with open(spec, "w") as fh:
            fh.write(spec_text(L, gammas, realizations))
        cmd = [sys.executable, "-m", "campaign", "run", spec, "--store", store]
        if ranks > 1:
            cmd = [mpiexec_command(), "-n", str(ranks), *cmd]
        subprocess.run(cmd, check=True, capture_output=True)
        t = [e["time"] for e in read_events(os.path.join(folder, "bench.h5.manifest"))
             if e["event"] == "done"]
        with h5py.File(os.path.join(folder, "bench.h5"), "r") as f:
            sim_time = float(np.mean(f["tasks"]["wall_time"][:]))
        return (len(t) - 1) / (max(t) - min(t)), sim_time
    finally:
        shutil.rmtree(folder)


def median_run(repeats, *args):
    runs = [one_run(*args) for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    print(f"# campaign benchmark\n# machine: {machine()}\n# median of {args.repeats} runs\n")

    gammas = "[0.0, 1.0, 2.0, 3.0, 9.0]"
    print("## per-task overhead, L = 9 tasks (250 per run)\n")
    print("| launch | store | tasks/s | simulation ms/task | overhead ms/task |")
    print("|---|---|---:|---:|---:|")
    for ranks, store in ((1, "funnel"), (2, "funnel"), (2, "parallel")):
        rate, sim_s = median_run(args.repeats, 9, gammas, 50, ranks, store)
        launch = "one process" if ranks == 1 else f"mpiexec -n {ranks}"
        print(f"| {launch} | {store} | {rate:.0f} | {1e3 * sim_s:.2f} | "
              f"{1e3 * (1 / rate - sim_s):.2f} |", flush=True)

    print("\n## throughput, L = 65 tasks (200 per run), parallel store\n")
    print("| workers | tasks/s | speed-up |")
    print("|---:|---:|---:|")
    base = None
    for ranks in (2, 3):
        rate, _ = median_run(args.repeats, 65, gammas, 40, ranks, "parallel")
        base = base or rate
        print(f"| {ranks - 1} | {rate:.1f} | {rate / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
