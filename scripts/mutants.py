#!/usr/bin/env python3
"""Seeded bugs that the test suite must catch: `make mutants`.

Each mutant is one small, plausible change to one file. It is applied to a temporary copy of
the repository (the numba caches copied along, so that only mutants of ``sim/`` recompile),
the tests that should catch it are run against the copy (PYTHONPATH points at it, for the
subprocesses too), and a table is printed. A mutant the tests do not catch is a gap in the
tests: the script exits 1. Keep the list current as the code moves: a mutant whose text is no
longer in its file is reported as stale, and also fails the run.

    python scripts/mutants.py [--only NAME ...] [--list] [--baseline]
"""
from __future__ import annotations

import argparse
import os
import py_compile
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Mutant:
    name: str
    path: str           # file, relative to the repository
    old: str            # text that occurs exactly once in it
    new: str
    tests: tuple        # pytest arguments that must fail


_REMOVE = ('            n_broken = remove_failing(failing, n_fail, thresholds, margin, D, intact, order,\n'
           '                                      n_broken, loads)\n            n_intact -= n_fail\n            if n_intact == 0:\n                break\n')
_STOP = ('            if stop_when_certain:\n'
         '                left = stop_if_certain(F, th_left, thresholds, failing, n_fail, intact, order,\n'
         '                                       n_broken)\n'
         '                if left:\n'
         '                    size += left\n'
         '                    n_broken += left\n'
         '                    n_intact = 0\n'
         '                    break\n')
_ZLOOP = ('            for a in range(n_fail):\n'
           '                j = failing[a]\n'
           '                if compensated:\n'
           '                    z[a] = _intact_sum_compensated(ktab, intact, L, j // L, j % L)\n'
           '                else:\n'
           '                    z[a] = _intact_sum(ktab, intact, L, j // L, j % L)\n')

MUTANTS = [
    # -- the simulator --
    Mutant("minimum image dropped", "sim/kernels.py",
           "d = np.minimum(d, L - d).astype(np.float64)", "d = d.astype(np.float64)",
           ("tests/test_simulate.py", "-k", "matches_reference")),
    Mutant("intact sum over all fibers", "sim/kernels.py",
           "z[a] = _intact_sum(ktab, intact, L, j // L, j % L)",
           "z[a] = _intact_sum(ktab, np.ones_like(intact), L, j // L, j % L)",
           ("tests/test_simulate.py", "-k", "matches_reference")),
    Mutant("intact sum before the step's failures are removed", "sim/kernels.py",
           _REMOVE + _STOP + _ZLOOP, _ZLOOP + _REMOVE + _STOP,
           ("tests/test_simulate.py", "-k", "matches_reference")),
    Mutant("avalanche size not counted", "sim/kernels.py",
           "            steps += 1\n            size += n_fail\n",
           "            steps += 1\n            size += n_fail if steps > 1 else 0\n",
           ("tests/test_simulate.py", "-k", "matches_reference")),
    Mutant("last step of the final avalanche not counted", "sim/kernels.py",
           "            n_intact -= n_fail\n            if n_intact == 0:\n                break\n",
           "            n_intact -= n_fail\n            if n_intact == 0:\n"
           "                size -= n_fail\n                break\n",
           # simulate stops where the catastrophic avalanche is certain, mostly before its
           # last step: the runs to the end and the ties (every fiber in one step) reach it
           ("tests/test_simulate.py", "-k", "matches_reference or ties or invariants")),
    Mutant("the stop taken short of certain (F over 99 % of the thresholds left)",
           "sim/kernels.py", "    margin = max(CERTAIN_MARGIN, 4.0 * N * 2.220446049250313e-16)",
           "    margin = -1e-2",
           ("tests/test_simulate.py", "-k", "certain")),
    Mutant("the catastrophic avalanche's size left short at the stop", "sim/kernels.py",
           "                    size += left\n                    n_broken += left\n"
           "                    n_intact = 0\n",
           "                    n_broken += left\n                    n_intact = 0\n",
           ("tests/test_simulate.py", "-k", "certain")),
    Mutant("the certain stop without the step's thresholds", "sim/kernels.py",
           "    drop_thresholds(acc, thresholds, failing, n_fail)\n"
           "    if not certain_catastrophe(",
           "    if not certain_catastrophe(",
           ("tests/test_simulate.py", "-k", "certain")),
    Mutant("gamma = 0's own path adds a step's uniform shares at once", "sim/fast.py",
           "            for a in range(n_fail):\n                E += c * kmin\n",
           "            E += n_fail * (c * kmin)\n",
           ("tests/test_fast.py", "-k", "uniform_path")),
    Mutant("the far kernel's octant read one row off", "sim/fast.py",
           "    return ((hi * hi + hi) >> 1) + (a + b - hi)",
           "    return ((hi * hi - hi) >> 1) + (a + b - hi)",
           ("tests/test_fast.py", "-k", "octant or layouts")),
    Mutant("ducc0's complex inverse transform left unnormalized", "sim/fast.py",
           "forward=False, inorm=2, out=z, nthreads=1)", "forward=False, out=z, nthreads=1)",
           ("tests/test_fast.py", "-k", "complex")),
    Mutant("ducc0's real inverse transform left unnormalized", "sim/fast.py",
           "lastsize=L, inorm=2,", "lastsize=L,",
           ("tests/test_fast.py", "-k", "complex")),
    Mutant("the real convolutions' forward transform by scipy, not ducc0", "sim/fast.py",
           "    spec = ducc0.fft.r2c(a, axes=(0, 1), forward=True, out=spec, nthreads=1)",
           "    spec = scipy.fft.rfft2(a, workers=1)",
           ("tests/test_fast.py", "-k", "complex")),
    Mutant("the small sizes' flush without its kept arrays", "sim/fast.py",
           "rbuf = np.empty((L, L) if has_far and not k_full.size else (0, 0)",
           "rbuf = np.empty((0, 0)", ("tests/test_fast.py", "-k", "kept_arrays")),
    Mutant("fast method's block bound too low", "sim/fast.py",
           "return np.maximum(v, 0.0) * (1.0 + _BOUND_SLACK)",
           "return np.maximum(v, 0.0) * 0.5",
           ("tests/test_fast.py", "-x")),
    # (one that lets a NaN through corrupts the heap: pytest aborts, which the table calls
    # broken, not caught)
    Mutant("the kernels' threshold guard lets a negative one through", "sim/kernels.py",
           "        if not 0.0 <= th[i] <= THRESHOLD_MAX:",
           "        if not -1.0 <= th[i] <= THRESHOLD_MAX:",
           ("tests/test_fast.py", "-k", "refuse")),
    Mutant("thresholds drawn with another transform", "sim/libm.py",
           "out[i] = sigma0 * _scalar_power(-math.log1p(-u[i]), e)",
           "out[i] = sigma0 * _scalar_power(-math.log(u[i] + 1e-300), e)",
           ("tests/test_golden.py", "tests/test_simulate.py", "-k", "golden or weibull")),
    Mutant("uniform thresholds from 1 - u (not coupled to Weibull)", "sim/disorder.py",
           "return self.low + (self.high - self.low) * u",
           "return self.low + (self.high - self.low) * (1.0 - u)",
           ("tests/test_disorder.py", "-k", "inverse_transform or coupled")),
    Mutant("GLS bursts with a = t for Weibull", "sim/disorder.py",
           "grid, weight, a = t, np.exp(-t), disorder.rho * t",
           "grid, weight, a = t, np.exp(-t), t",
           ("tests/test_disorder.py", "-k", "burst and definition")),
    Mutant("GLS bursts summed over too narrow a window", "sim/disorder.py",
           "keep = np.flatnonzero(whole > whole.max() - 60.0)",
           "keep = np.flatnonzero(whole > whole.max() - 20.0)",
           ("tests/test_disorder.py", "-k", "whole_grid")),
    Mutant("numba cache not kept in step with the sources", "sim/_cache.py",
           "        keep_cache_in_step()\n", "        pass\n",
           ("tests/test_numba_cache.py", "-k", "callee")),
    # -- campaigns --
    Mutant("stop signals not caught before the run's imports", "campaign/__main__.py",
           '    if args.command == "run":\n', '    if False:\n',
           ("tests/test_launch.py", "-k", "heavy")),
    Mutant("`status --counts` by the whole report (h5py, numba)", "campaign/__main__.py",
           "        from .totals import counts\n",
           "        from .report import counts_per_cell  # noqa: F401\n"
           "        from .totals import counts\n",
           ("tests/test_launch.py", "-k", "counts_for_batch")),
    Mutant("a count per L ignored", "campaign/tasks.py",
           "    counts = [spec.realizations_at(Lv) for Lv in spec.Ls]",
           "    counts = [spec.realizations for Lv in spec.Ls]",
           ("tests/test_disorder.py", "-k", "realizations_per_L")),
    Mutant("the fast cost model's first segment not clamped", "campaign/tasks.py",
           "k = min(max(int(np.searchsorted(sizes, L)), 1), len(sizes) - 1)",
           "k = min(int(np.searchsorted(sizes, L)), len(sizes) - 1)",
           ("tests/test_campaign.py", "-k", "cost_model")),
    Mutant("gamma = 0 costed as any other gamma", "campaign/tasks.py",
           "(uniform_seconds(L) if gamma == 0.0 else fast_seconds(L))", "fast_seconds(L)",
           ("tests/test_campaign.py", "tests/test_launch.py", "-k", "cost_model or gamma_0")),
    Mutant("task seed derivation changed", "campaign/tasks.py",
           "SeedSequence([master_seed, L, realization])",
           "SeedSequence([master_seed, realization, L])",
           ("tests/test_golden.py",)),
    Mutant("vectorized seeds differ from SeedSequence", "campaign/tasks.py",
           "entropy += [L.astype(np.uint32), r.astype(np.uint32)]",
           "entropy += [r.astype(np.uint32), L.astype(np.uint32)]",
           ("tests/test_golden.py", "tests/test_fuzz.py", "-k", "seed")),
    Mutant("data checksum not compared on resume", "campaign/manifest.py",
           'if stored != ev["checksum"] or actual != ev["checksum"]:',
           'if stored != ev["checksum"]:',
           ("tests/test_durability.py", "-k", "array")),
    Mutant("sigma_c left out of the checksum", "campaign/store.py",
           'VOLATILE_FIELDS = ("checksum", "wall_time", "rank", "host", "finished", "error")',
           'VOLATILE_FIELDS = ("checksum", "wall_time", "rank", "host", "finished", "error", '
           '"sigma_c")',
           ("tests/test_durability.py", "-k", "field")),
    Mutant("non-empty error of a finished row outside the checksum", "campaign/store.py",
           '        if error:\n            h.update(b"error")',
           '        if False:\n            h.update(b"error")',
           ("tests/test_reliability.py", "-k", "error_field")),
    Mutant("no fsync of the file before the manifest confirms (funnel)", "campaign/run.py",
           "            f.flush()\n            sync_to_disk(spec.output)           # durable "
           "before the manifest confirms it\n",
           "            f.flush()\n",
           ("tests/test_durability.py", "-k", "durable")),
    Mutant("no fsync by the workers before they report (parallel)", "campaign/run.py",
           "                sync_to_disk(spec.output)       # durable before the manager "
           "confirms them\n",
           "                pass\n",
           ("tests/test_durability.py", "-k", "durable and parallel")),
    Mutant("done confirmed before the row is written (funnel)", "campaign/run.py",
           "    def record(outcomes, write=writes_here):\n        if write:",
           "    def record(outcomes, write=writes_here):\n"
           "        manifest.append_many([('done', dict(task=row['id'].decode(), row=index, "
           "checksum=row['checksum'].decode())) for kind, index, row, extra in outcomes "
           "if kind == 'done'])\n        if write:",
           ("tests/test_durability.py", "-k", "durable")),
    Mutant("suspects not isolated", "campaign/worker.py",
           '        if bundle.get("isolate"):', '        if False:',
           ("tests/test_reliability.py", "-k", "kills and crash and one-process")),
    Mutant("a task's own sys.exit ends the worker", "campaign/worker.py",
           "        except (Exception, SystemExit) as exc:  # noqa: BLE001 - recorded, as in "
           "run_task",
           "        except Exception as exc:  # noqa: BLE001 - recorded, as in run_task",
           ("tests/test_reliability.py", "-k", "systemexit and one-process")),
    Mutant("the lock is not taken", "campaign/manifest.py",
           "            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)",
           "            pass",
           ("tests/test_reliability.py", "-k", "lock")),
    Mutant("one-process worlds not refused", "campaign/cluster.py",
           "    if asked is None or world_size != 1 or asked[0] <= 1:",
           "    if True:",
           ("tests/test_launch.py", "-k", "singleton")),
    Mutant("a progress write that fails stops the run", "campaign/progress.py",
           "        try:\n            write()\n        except OSError as exc:",
           "        try:\n            write()\n        except ZeroDivisionError as exc:",
           ("tests/test_reliability.py", "-k", "progress_writes")),
    Mutant("a new layout that failed is left on disk", "campaign/run.py",
           "            if new and os.path.exists(path):\n                os.remove(path)",
           "            if False:\n                os.remove(path)",
           ("tests/test_reliability.py", "-k", "during_a_new_layout and one-process")),
    Mutant("the time limit gives tasks in flight no grace", "campaign/scheduler.py",
           "        if self.deadline is not None and now >= self.deadline:",
           "        if False:",
           ("tests/test_campaign.py", "-k", "grace_then_ends and 3-funnel")),
    Mutant("a stop before the first task hides that none fits", "campaign/scheduler.py",
           "            if left is not None and not self.n_started and self.pending():",
           "            if False:",
           ("tests/test_launch.py", "-k", "before_the_first")),
    Mutant("a complete run's end names a reason to stop", "campaign/run.py",
           "reason=stopped if left else None)", "reason=stopped)",
           ("tests/test_campaign.py", "-k", "outlast")),
    # -- analysis --
    Mutant("m1/m0 in place of m2/m1", "analysis/stats.py",
           'row["m2_over_m1"], row["m2_over_m1_err"] = bootstrap_ratio(m2, m1, n_boot, seed)',
           'row["m2_over_m1"], row["m2_over_m1_err"] = bootstrap_ratio(m1, m0, n_boot, seed)',
           ("tests/test_analysis.py", "tests/test_estimators.py", "-k", "ratio or moments")),
    Mutant("gamma* from the mean of m2/m1", "analysis/fits.py",
           "            best = _peak(gammas, np.nanmean(M2, 1) / np.nanmean(M1, 1), half_width, "
           "window)",
           "            best = _peak(gammas, np.nanmean(M2 / M1, 1), half_width, window)",
           ("tests/test_estimators.py", "-k", "gamma_star")),
    Mutant("tau's MLE biased by +0.01", "analysis/fits.py",
           '''    return float(minimize_scalar(nll, bounds=_TAU_BOUNDS, method="bounded",
                                 options={"xatol": 1e-7}).x)''',
           '''    return 0.01 + float(minimize_scalar(nll, bounds=_TAU_BOUNDS, method="bounded",
                                        options={"xatol": 1e-7}).x)''',
           ("tests/test_estimators.py", "-k", "tau")),
]


def _copy_tree(dst):
    """Tracked and untracked-but-not-ignored files, mtimes kept, with sim's numba cache."""
    files = subprocess.run(["git", "-C", REPO, "ls-files", "-co", "--exclude-standard"],
                           capture_output=True, text=True, check=True).stdout.split("\n")
    for rel in filter(None, files):
        src = os.path.join(REPO, rel)
        if not os.path.isfile(src):
            continue
        os.makedirs(os.path.dirname(os.path.join(dst, rel)), exist_ok=True)
        shutil.copy2(src, os.path.join(dst, rel))
    cache = os.path.join(REPO, "sim", "__pycache__")
    if os.path.isdir(cache):
        shutil.copytree(cache, os.path.join(dst, "sim", "__pycache__"),
                        ignore=shutil.ignore_patterns("*.lock"), dirs_exist_ok=True)


def run_mutant(m, python, timeout, apply=True):
    """('caught'|'SURVIVED'|'stale'|'broken', seconds, detail). ``apply`` False runs the
    mutant's tests on the unchanged copy (they must pass: --baseline)."""
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="fbmsweep-mutant-") as tree:
        _copy_tree(tree)
        path = os.path.join(tree, m.path)
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        if text.count(m.old) != 1:
            return "stale", 0.0, f"{m.path}: the text to change occurs {text.count(m.old)} times"
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text.replace(m.old, m.new) if apply else text)
        try:
            py_compile.compile(path, doraise=True)
        except py_compile.PyCompileError as exc:
            return "broken", 0.0, f"the mutant does not compile: {exc.msg.splitlines()[0]}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("FBMSWEEP_")}
        env["PYTHONPATH"] = tree
        try:
            p = subprocess.run([python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                                *m.tests], cwd=tree, env=env, capture_output=True, text=True,
                               timeout=timeout)
        except subprocess.TimeoutExpired:
            return "caught", time.time() - t0, f"the tests hung past {timeout} s"
        tail = (p.stdout.strip().splitlines() or [""])[-1]
        if p.returncode == 1:
            return "caught", time.time() - t0, tail
        if p.returncode == 0:
            return "SURVIVED", time.time() - t0, tail
        if p.returncode < 0:
            # A crash of the tests' process (a segfault in compiled code) is the mutant seen;
            # pytest's own codes 2 to 5 (interrupted, internal error, usage, no tests) are not.
            return ("caught", time.time() - t0,
                    f"pytest crashed ({signal.Signals(-p.returncode).name})")
        return "broken", time.time() - t0, f"pytest exited {p.returncode}: {tail}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="mutants whose name contains...")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    ap.add_argument("--baseline", action="store_true",
                    help="run each mutant's tests on the unchanged copy instead: all must pass")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or any(s in m.name for s in args.only)]
    if args.list:
        for m in chosen:
            print(f"{m.name:60s} {m.path:22s} {' '.join(m.tests)}")
        return 0
    python = sys.executable
    print(f"{len(chosen)} mutants; each applied to a copy of {REPO}, its tests run there\n")
    wide = max(len(m.path) for m in MUTANTS)       # the file column fits every path
    print(f"| {'mutant':58s} | {'file':{wide}s} | result   | seconds |")
    print(f"|{'-' * 60}|{'-' * (wide + 2)}|----------|---------|")
    results = []
    t0 = time.time()
    for m in chosen:
        state, secs, detail = run_mutant(m, python, args.timeout, apply=not args.baseline)
        if args.baseline:
            state = {"SURVIVED": "passes", "caught": "FAILS"}.get(state, state)
        results.append((m, state, detail))
        print(f"| {m.name:58s} | {m.path:{wide}s} | {state:8s} | {secs:7.1f} |", flush=True)
    good = "passes" if args.baseline else "caught"
    bad = [(m, s, d) for m, s, d in results if s != good]
    print(f"\n{len(results) - len(bad)} of {len(results)} {good} in {time.time() - t0:.0f} s")
    for m, state, detail in bad:
        print(f"  {state}: {m.name}: {detail}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
