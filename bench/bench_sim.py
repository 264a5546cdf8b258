"""Benchmark of the direct method against the straightforward numba baseline, one core.

For each (L, gamma): the median wall time of a realization (thresholds given, so the kernel
table and thresholds are not timed; the table is built once per (L, gamma), outside the
timing, as in a campaign), failures per second (N / time: every fiber fails once), and the
ratio against ``baseline.run_naive`` timed in the same run on the same thresholds. Both
methods must produce the same avalanche sequence, or the benchmark stops.

    .venv/bin/python bench/bench_sim.py            # the full table (about 10 minutes here)
    .venv/bin/python bench/bench_sim.py --quick    # no baseline at L = 257
"""
import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from baseline import run_naive  # noqa: E402

import sim  # noqa: E402
from sim.kernels import kernel_table, run_direct  # noqa: E402


def machine():
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--L", type=int, nargs="+", default=[65, 129, 257])
    p.add_argument("--gamma", type=float, nargs="+", default=[0.0, 2.2, 9.0])
    p.add_argument("--repeats", type=int, default=5, help="repeats of the direct method")
    p.add_argument("--baseline-repeats", type=int, default=3,
                   help="repeats of the baseline (1 at L >= 257)")
    p.add_argument("--quick", action="store_true", help="skip the baseline at L >= 257")
    args = p.parse_args(argv)

    # Compile (or load from the numba cache) outside every timing.
    th = sim.weibull_thresholds(4, 2.0, 0)
    run_direct(kernel_table(4, 1.0), th, 4, False, False)
    run_naive(th, 4, 1.0)

    print(f"# direct method vs straightforward numba baseline, one core\n"
          f"# machine: {machine()}\n"
          f"# direct: median of {args.repeats}; baseline: median of "
          f"{args.baseline_repeats} (1 at L >= 257)\n")
    print("| L | gamma | direct s/realization | failures/s | baseline s | speed-up |")
    print("|---:|---:|---:|---:|---:|---:|")
    for L in args.L:
        N = L * L
        th = sim.weibull_thresholds(L, 2.0, seed=L)
        for gamma in args.gamma:
            table = kernel_table(L, gamma)
            t_direct, out = median_time(
                lambda: run_direct(table, th, L, False, False), args.repeats)
            if args.quick and L >= 257:
                t_base = float("nan")
            else:
                reps = 1 if L >= 257 else args.baseline_repeats
                t_base, (sizes, stress) = median_time(lambda: run_naive(th, L, gamma), reps)
                if not np.array_equal(sizes, out[0]):
                    raise SystemExit(f"L={L} gamma={gamma}: the two methods disagree")
            print(f"| {L} | {gamma:g} | {t_direct:.3f} | {N / t_direct:,.0f} | "
                  f"{t_base:.2f} | {t_base / t_direct:.1f} |", flush=True)


if __name__ == "__main__":
    main()
