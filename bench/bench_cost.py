"""The cost model's figures measured: seconds of one task, as a worker runs it, against the model.

For each (L, gamma), ``sim.simulate`` on several seeds one after the other in this process
(one core; the kernels compiled and the tables cached by a first, untimed run at that L and
gamma), and beside the times the seconds ``campaign.tasks.expected_seconds`` gives that task.
The model lists one figure a size for gamma > 0 (the slowest gamma, rounded up) and one for
gamma = 0 (the fast method's uniform path): bench/README.md, "The cost model".

    .venv/bin/python bench/bench_cost.py               # L = 65 ... 513, gamma 0 and 2.2
    .venv/bin/python bench/bench_cost.py --gamma 0 --L 65 129 257 513 1025 2049 4097
    .venv/bin/python bench/bench_cost.py --L 257 513 --gamma 1 2.2 3 9 --seeds 3
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench_sim import machine                       # noqa: E402

import sim                                          # noqa: E402
from campaign.tasks import expected_seconds         # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--L", type=int, nargs="+", default=[65, 129, 257, 513])
    p.add_argument("--gamma", type=float, nargs="+", default=[0.0, 2.2])
    p.add_argument("--seeds", type=int, default=5, help="timed seeds a cell (1, 2, ...)")
    p.add_argument("--method", default="auto", choices=sim.METHODS)
    args = p.parse_args(argv)
    print(f"# machine: {machine()}")
    print(f"# sim.simulate, method {args.method}, seeds 1 to {args.seeds}, one core\n")
    print("| L | gamma | method | median s | slowest s | model s (with C0) | model / median |")
    print("|---:|---:|:---|---:|---:|---:|---:|")
    for L in args.L:
        for gamma in args.gamma:
            sim.simulate(L, gamma, seed=0, method=args.method)      # compile, cache tables
            times = []
            for seed in range(1, args.seeds + 1):
                t0 = time.perf_counter()
                sim.simulate(L, gamma, seed=seed, method=args.method)
                times.append(time.perf_counter() - t0)
            median = statistics.median(times)
            model = expected_seconds(L, args.method, gamma)
            print(f"| {L} | {gamma:g} | {sim.resolve_method(L, gamma, args.method)} | "
                  f"{median:.4g} | {max(times):.4g} | {model:.4g} | {model / median:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
