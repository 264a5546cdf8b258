"""Benchmark of the fast method (sim.fast) against the direct method, one core.

1. Speed: for each (L, gamma), the median wall time of a realization by each method on the
   same thresholds (tables built outside the timing, as ``simulate`` caches them), the
   speed-up, and whether the two gave the same avalanche sequence and failure order.
2. Memory: the peak resident memory of a fresh process running one fast realization at the
   largest L (``--memory-L``), against one that only imports and builds the thresholds.
3. Agreement: over many seeds at small L, how often the two methods' avalanche sequences
   differ at all (a decision flipped by rounding), and at L = 257 the two sigma_c samples
   side by side (largest relative difference, two-sample KS test).

    .venv/bin/python bench/bench_fast.py                 # L = 65, 129, 257 (about 8 minutes)
    .venv/bin/python bench/bench_fast.py --L 513 --direct-repeats 1 --no-memory --no-agreement
    .venv/bin/python bench/bench_fast.py --L 1025 --gamma 2.2 --repeats 1 --direct-repeats 1 \
        --no-memory --no-agreement                       # the direct run alone: ~15 minutes
    .venv/bin/python bench/bench_fast.py --L 1025 2049 --gamma 2.2 --repeats 1 \
        --direct-max-L 0 --against HEAD~3 --no-memory --no-agreement

``--against REV`` times the fast method of git revision REV (its sim/fast.py, loaded beside
today's) on the same thresholds in the same run, and checks that the two give the same
sequence: the speed-up of a change, measured against its baseline on one machine at one time.
Both methods stop once the catastrophic avalanche is certain to break every fiber left, as
``sim.simulate`` has them (sim.kernels.certain_catastrophe), and "same sequence" compares what
simulate reports (the avalanches, the lifetimes but the catastrophic one's, the failure order
up to its start); ``--to-the-end`` runs every realization to the last fiber and compares whole
processes, as this benchmark did before 2026-12-15 (a baseline of ``--against`` from before
3f447b5, which cannot stop, always runs to the end).
``--gathers L ...`` times a candidate's far field per pending term with the far kernel's table
as its folded quarter and as its octant (``--gathers 257 513 1025 2049 4097 --L --repeats 7
--no-memory --no-agreement``). ``--fft-error L ...`` measures the flush's error against exact
sums at random sites, by the route the fast method takes at each L (the constants behind its
guard of the intact sums, and the pending far field's error beside that of two real
transforms; sim/fast.py). ``--check-L
513 --check-seeds 3 --L`` checks the avalanche sequences against the direct method at L = 513
for every ``--gamma`` on three seeds (15 to 25 minutes).
"""
import argparse
import atexit
import importlib.util
import inspect
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.fft
import scipy.stats

sys.path.insert(0, os.path.dirname(__file__))
from bench_sim import machine  # noqa: E402

import sim  # noqa: E402
from sim import fast  # noqa: E402
from sim.kernels import kernel_table, run_direct  # noqa: E402
from sim.model import _cached_fast  # noqa: E402


_BASE_TABLES = {}


def tables_of(L, gamma, module=fast):
    """``module``'s parameters and tables at (L, gamma): today's (cached as ``simulate`` has
    them), or a baseline's from fast_at, built by its own default_params and fast_tables."""
    if module is fast:
        return _cached_fast(L, gamma)
    if (L, gamma) not in _BASE_TABLES:
        R, B, pmax = module.default_params(L, gamma)
        _BASE_TABLES[L, gamma] = (R, B, pmax) + module.fast_tables(L, gamma, R, B)
    return _BASE_TABLES[L, gamma]


# Whether today's methods stop once the catastrophic avalanche is certain, as sim.simulate
# has them (the default), or run it to the last fiber (--to-the-end, as before 2026-12-15).
STOP = [True]


def run_fast(th, L, gamma, module=fast):
    """One realization by ``module``'s fast method, with its own parameters and tables. It
    stops as STOP says where it can (a baseline from before 3f447b5 runs to the end), so
    that --against measures the change, not the stop."""
    R, B, pmax, kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = tables_of(L, gamma, module)
    return _call(module, (th, L, kernel_table(L, gamma), kfar, kf_hat, kmin, ndy, ndx, nw, R,
                          B, T, pmax, far_scale, False))


def _takes(func, name):
    """Whether ``func`` (a numba dispatcher or a Python function) has a parameter ``name``:
    what a baseline from fast_at has of today's arguments."""
    return name in inspect.signature(getattr(func, "py_func", func)).parameters


def _call(module, args):
    """module.run_fast(*args), stopping as STOP says where the module can (the keyword given
    or left out the same way every time: numba compiles each apart)."""
    if _takes(module.run_fast, "stop_when_certain"):
        return module.run_fast(*args, stop_when_certain=STOP[0])
    return module.run_fast(*args)


def warm(module=fast):
    """Compile ``module``'s fast method outside the timings, for each layout of the far
    kernel's table (numba compiles each apart; the octant serves above L = 1025): a
    baseline from fast_at has no numba cache on disk, and today's after an edit neither."""
    th = sim.weibull_thresholds(9, 2.0, 0)
    layouts = (False, True) if _takes(module.fast_tables, "octant_table") else (None,)
    for octant in layouts:
        R, B, pmax = module.default_params(9, 2.2)
        extra = {} if octant is None else {"octant_table": octant}
        kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = module.fast_tables(9, 2.2, R, B,
                                                                            **extra)
        _call(module, (th, 9, kernel_table(9, 2.2), kfar, kf_hat, kmin, ndy, ndx, nw, R, B,
                       T, pmax, far_scale, False))


def run_direct_as_simulate(table, th, L):
    return run_direct(table, th, L, False, False, STOP[0])


def fast_at(rev):
    """sim/fast.py as of git revision ``rev``, imported as a module of its own."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = subprocess.run(["git", "-C", root, "show", f"{rev}:sim/fast.py"], check=True,
                          capture_output=True, text=True).stdout
    folder = tempfile.mkdtemp(prefix="bench_fast_")
    atexit.register(shutil.rmtree, folder, True)   # the copy, and its numba cache where that
    # stays beside it (sim/_cache.py may move it); a kill skips this
    path = os.path.join(folder, "fast_baseline.py")
    with open(path, "w") as f:
        f.write(re.sub(r"^from \.(\w+) import", r"from sim.\1 import", text, flags=re.M))
    spec = importlib.util.spec_from_file_location("fast_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module         # numba's object mode looks its globals up there
    spec.loader.exec_module(module)
    return module


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def same(a, b):
    """The same realization as sim.simulate reports it: every avalanche's size, every
    lifetime but the catastrophic avalanche's, and the failure order up to its start (the
    rest of it is left unsimulated where its outcome is certain)."""
    if not STOP[0]:                  # run to the end: the whole process
        return all(np.array_equal(x, y) for x, y in ((a[0], b[0]), (a[1], b[1]), (a[3], b[3])))
    n = int(a[4][-1])
    return (np.array_equal(a[0], b[0]) and np.array_equal(a[1][:-1], b[1][:-1])
            and np.array_equal(a[4], b[4]) and np.array_equal(a[3][:n], b[3][:n]))


def speed(args):
    print(f"## speed: median of {args.repeats} (direct: {args.direct_repeats}), one core\n")
    base = fast_at(args.against) if args.against else None
    extra = (f" {args.against} s | vs {args.against} | same as {args.against} |" if base
             else "")
    print("| L | gamma | direct s | fast s | speed-up | same sequence | flushes | "
          f"exact Z / transfers |{extra}")
    print("|---:|---:|---:|---:|---:|:---:|---:|---:|" + ("---:|---:|:---:|" if base else ""))
    if base:                                    # compile the baseline outside the timings
        warm(base)
    times = {}
    for L in args.L:
        th = sim.weibull_thresholds(L, 2.0, seed=L)
        for gamma in args.gamma:
            table = kernel_table(L, gamma)
            tables_of(L, gamma)                 # tables built outside the timings
            if base:
                tables_of(L, gamma, base)
            t_fast, f = timed(lambda: run_fast(th, L, gamma), args.repeats)
            times[L, gamma] = t_fast
            if L <= args.direct_max_L:
                t_dir, d = timed(lambda: run_direct_as_simulate(table, th, L),
                                 args.direct_repeats)
                ratio, agree = f"{t_dir / t_fast:.1f}", "yes" if same(f, d) else "**no**"
                t_dir = f"{t_dir:.3f}"
            else:
                t_dir, ratio, agree = "-", "-", "-"
            flushes, exact, xfer = f[6][:3]
            if base:
                t_base, b = timed(lambda: run_fast(th, L, gamma, base), args.repeats)
                extra = (f" {t_base:.3f} | {t_base / t_fast:.2f} | "
                         f"{'yes' if same(f, b) else '**no**'} |")
            print(f"| {L} | {gamma:g} | {t_dir} | {t_fast:.3f} | {ratio} | {agree} | "
                  f"{flushes} | {exact} / {xfer} |{extra}", flush=True)
    print()
    for (L, gamma), t in sorted(times.items()):
        half = (L + 1) // 2
        if (half, gamma) in times:
            print(f"per doubling, gamma = {gamma:g}: L = {half} -> {L} costs "
                  f"x{t / times[half, gamma]:.1f} ({times[half, gamma]:.3f} s -> {t:.3f} s)")
    print()


def fft_error(args):
    """The flush's error against exact sums at random sites of random maps, by the route the
    fast method takes at each L (sim.fast._flush_py: two real transforms up to L = 1025,
    one complex one above, all ducc0's since 2026-12-18, scipy's pocketfft up to 1025
    before): for the intact sums, max |FFT - exact| / far_scale (the constant behind the
    guard of the intact sums, _FFT_REL_ERR), at the sites and at every site (against the
    same convolution by FFTs in long double); for the margins, the pending far field's error
    against its largest value, at the sites by this route and by two real transforms (the
    fallback above L = 1025) side by side, and at every site."""
    print("## FFT error: the flush against exact sums at random sites of random maps (f "
          "intact: 0.9, 0.5, 0.05, 0.005; pending loads U(0, 1) on 7208 broken sites, or on "
          "all of them if fewer)\n")
    print("| L | route | gamma | sites | sums: largest | median | largest / sqrt(f) | "
          "by two real | all sites: largest / sqrt(f) | bound used | margins: largest | "
          "by two real | all sites | long double against fsum |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    rng = np.random.default_rng(2)
    for L in args.fft_error:
        N = L * L
        large = L > fast._FFT_LARGE_L
        for gamma in (0.5, 2.2, 4.0):
            kmin, kfar, kf_hat, far_scale, *_ = fast.fast_tables(L, gamma, 8, 64)
            k_full = fast.full_spectrum(kf_hat, L) if large else np.empty((0, 0))
            grid = fast.kfar_grid(kfar, L)
            # every site's exact sums, by FFTs in long double (scipy's pocketfft: a rounding
            # some 2000 times finer), checked against the correctly rounded ones sampled
            long_hat = scipy.fft.rfft2(grid.astype(np.longdouble), workers=1)

            def long_conv(v):
                v_hat = scipy.fft.rfft2(v.reshape(L, L).astype(np.longdouble), workers=1)
                return scipy.fft.irfft2(v_hat * long_hat, s=(L, L), workers=1)

            errs, scaled, scaled_real, merr, merr_real = [], [], [], [], []
            all_z, all_m, ref_dev = [], [], []
            for broken in (0.1, 0.5, 0.95, 0.995):
                intact = (rng.random(N) > broken).astype(np.uint8)
                cgrid = np.zeros(N)
                broken_sites = np.flatnonzero(intact == 0)
                sites = rng.choice(broken_sites, min(7208, broken_sites.size), replace=False)
                cgrid[sites] = rng.random(sites.size)
                m, zbase = np.zeros(N), np.zeros(N)
                fast._flush_py(cgrid, intact, m, zbase, kf_hat, L, True, True, k_full)
                out = [(-m.reshape(L, L), zbase.reshape(L, L)),   # the route, and its real pair
                       tuple(fast.convolve_far(v.reshape(L, L), kf_hat, L)
                             for v in (cgrid, intact.astype(np.float64)))]
                f = intact.mean()
                ref_z, ref_m = long_conv(intact), long_conv(cgrid)
                all_z.append(float(np.abs(out[0][1] - ref_z).max()) / far_scale / np.sqrt(f))
                ex_m, got_m, got_real = [], [], []
                for _ in range(args.fft_sites):
                    y, x = rng.integers(0, L, 2)
                    g = np.roll(grid, (y, x), (0, 1))
                    exact = math.fsum(g.reshape(N)[intact == 1])   # correctly rounded
                    ref_dev.append(abs(float(ref_z[y, x]) - exact) / far_scale)
                    errs.append(abs(out[0][1][y, x] - exact) / far_scale)
                    scaled.append(errs[-1] / np.sqrt(f))
                    scaled_real.append(abs(out[1][1][y, x] - exact) / far_scale / np.sqrt(f))
                    ex_m.append(math.fsum(g.reshape(N)[sites] * cgrid[sites]))
                    got_m.append(out[0][0][y, x])
                    got_real.append(out[1][0][y, x])
                top = max(np.abs(ex_m))
                all_m.append(float(np.abs(out[0][0] - ref_m).max() / np.abs(ref_m).max()))
                merr.append(max(np.abs(np.subtract(got_m, ex_m))) / top)
                merr_real.append(max(np.abs(np.subtract(got_real, ex_m))) / top)
            bound = f"{fast._FFT_REL_ERR:.0e} sqrt(f)"
            print(f"| {L} | {'ducc0, one complex' if large else 'ducc0, two real'} | {gamma:g} | "
                  f"{len(errs)} | {max(errs):.2e} | {np.median(errs):.2e} | "
                  f"{max(scaled):.2e} | {max(scaled_real):.2e} | {max(all_z):.2e} | {bound} | "
                  f"{max(merr):.1e} | {max(merr_real):.1e} | {max(all_m):.1e} | "
                  f"{max(ref_dev):.0e} |",
                  flush=True)
    print()


def flush_time(args):
    """Seconds of one flush (sim.fast._flush_py, both convolutions due, by the route each L
    takes) on a random map with 70 % of the fibers intact and the default pending list's
    loads on broken sites, against the flush of ``--against REV`` on the same maps, the two
    alternated: the median of ``--repeats`` each. Each is given its transforms' arrays as
    run_fast gives them, where it takes them (_flush_arrays)."""
    base = fast_at(args.against) if args.against else None
    extra = f" {args.against} s | vs {args.against} |" if base else ""
    print(f"## one flush, both convolutions due (median of {args.repeats}, alternated)\n")
    print(f"| L | pending | fast s |{extra}")
    print("|---:|---:|---:|" + ("---:|---:|" if base else ""))
    rng = np.random.default_rng(3)
    for L in args.flush_time:
        N = L * L
        pmax = fast.default_params(L, 2.2)[2]
        kmin, kfar, kf_hat, far_scale, *_ = fast.fast_tables(L, 2.2, 8, 64)
        large = L > fast._FFT_LARGE_L
        k_full = fast.full_spectrum(kf_hat, L) if large else np.empty((0, 0))
        intact = (rng.random(N) > 0.3).astype(np.uint8)
        cgrid = np.zeros(N)
        cgrid[rng.choice(np.flatnonzero(intact == 0), pmax, replace=False)] = rng.random(pmax)
        times = {}
        kws = {name: _flush_arrays(module, L, large)
               for name, module in (("fast", fast), ("base", base)) if module}
        for _ in range(args.repeats):
            for name, module in (("fast", fast), ("base", base)):
                if module is None:
                    continue
                m, zbase = np.zeros(N), np.zeros(N)
                kw = kws[name]
                t0 = time.perf_counter()
                module._flush_py(cgrid, intact, m, zbase, kf_hat, L, True, True, k_full, **kw)
                times.setdefault(name, []).append(time.perf_counter() - t0)
        t = statistics.median(times["fast"])
        row = f"| {L} | {pmax} | {t:.3f} |"
        if base:
            tb = statistics.median(times["base"])
            row += f" {tb:.3f} | {tb / t:.2f} |"
        print(row, flush=True)
    print()


def _flush_arrays(module, L, large):
    """The arrays run_fast keeps for its flush's transforms, as keywords of ``module``'s
    _flush_py, where it takes them: the complex transform's above L = 1025 (``work``, from
    2026-12-18 on), the real transforms' spectrum and map up to it (``work`` and ``rbuf``,
    from 2026-12-18 later on)."""
    if large and _takes(module._flush_py, "work"):
        return {"work": np.empty((L, L), dtype=np.complex128)}
    if not large and _takes(module._flush_py, "rbuf"):
        return {"work": np.empty((L, L // 2 + 1), dtype=np.complex128),
                "rbuf": np.empty((L, L))}
    return {}


def gathers(args):
    """ns per pending term of a candidate's far field (sim.fast._add_far), by both layouts of
    the far kernel's table, the folded quarter and the octant, and the octant asking the
    caches fast.AHEAD failures ahead (as above L = PREFETCH_ABOVE_L), at each L of --gathers:
    the default pending list (random sites, random loads) summed for 2,000 candidates, one at
    a time (as the drive promotes them) or four from the same 8 x 8 block (as a step does),
    the three in turn, median of --repeats. All must give the same bits. A timed run calls
    _add_far from Python n / (candidates a pass) times, alike for each: at small L that
    overhead pulls the ratios towards 1."""
    print("## gathers: ns per pending term, the far kernel's table as its folded quarter or "
          f"its octant (median of {args.repeats})\n")
    print("| L | pending | quarter MB | octant MB | candidates a pass | quarter ns | "
          f"octant ns | octant faster | octant, {fast.AHEAD} ahead, ns | ahead faster |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    n = 2000
    for L in args.gathers:
        R, B, P = fast.default_params(L, 2.2)
        rng = np.random.default_rng(L)
        psy = rng.integers(0, L, P).astype(np.uint64)
        psx = rng.integers(0, L, P).astype(np.uint64)
        pc = rng.random(P)
        quarter = fast.fast_tables(L, 2.2, R, B, octant_table=False)[1]
        layouts = [fast.far_layout(table, L) + (0,) for table in (quarter, fast.octant(quarter))]
        layouts.append(layouts[1][:3] + (fast.AHEAD,))
        for group in (1, 4):
            corner = rng.integers(0, L - 8, (2, n // group)).repeat(group, axis=1)
            cy, cx = (corner + rng.integers(0, 8, (2, n))).astype(np.int32)

            def run(table, FY, FX, ahead):
                far, zs = np.zeros(n), np.zeros(n)
                FY, FX = fast._unsigned(FY), fast._unsigned(FX)
                for k in range(0, n, group):
                    fast._add_far(cy, cx, far, zs, k, k + group, 0, P, P, table, L, psy, psx,
                                  pc, FY, FX, ahead)
                return far

            first = run(*layouts[0])
            if not all(np.array_equal(first, run(*layout)) for layout in layouts[1:]):
                raise SystemExit(f"L = {L}: the layouts differ")
            times = [[], [], []]
            for _ in range(args.repeats):
                for t, layout in zip(times, layouts):
                    t0 = time.perf_counter()
                    run(*layout)
                    t.append(time.perf_counter() - t0)
            q, o, a = (statistics.median(t) / (n * P) * 1e9 for t in times)
            print(f"| {L} | {P} | {layouts[0][0].nbytes / 1e6:.1f} | "
                  f"{layouts[1][0].nbytes / 1e6:.1f} | {group} | {q:.2f} | {o:.2f} | "
                  f"{q / o:.2f} | {a:.2f} | {o / a:.2f} |", flush=True)
    print()


# The peak is the process's own: VmHWM, the high-water mark of its resident set, reset at its
# exec. Not ru_maxrss, which Linux carries over an exec from the process that forked it:
# this benchmark's own peak, gigabytes once it has timed L = 4097.
_MEM_SCRIPT = """
import resource, sys
import sim
L, gamma, run = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1"
th = sim.weibull_thresholds(L, 2.0, seed=1)
if run:
    sim.simulate(L, gamma, thresholds=th, method="fast")
try:
    with open("/proc/self/status") as fh:
        print(next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:")))
except (OSError, StopIteration):
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def memory(args):
    L, gamma = args.memory_L, 2.2
    kib = [int(subprocess.run([sys.executable, "-c", _MEM_SCRIPT, str(L), str(gamma), run],
                              check=True, capture_output=True, text=True).stdout)
           for run in ("0", "1")]
    print(f"## memory: one fast realization, L = {L}, gamma = {gamma:g}\n")
    print(f"peak resident memory {kib[1] / 2**20:.2f} GiB (a process that only builds the "
          f"thresholds: {kib[0] / 2**20:.2f} GiB)\n")


def agreement(args):
    print(f"## agreement: {args.seeds} seeds per cell, same thresholds for both methods\n")
    print("| L | gamma | sequences that differ |")
    print("|---:|---:|---:|")
    for L in (17, 33, 65):
        for gamma in (0.0, 1.0, 2.2, 3.0, 9.0):
            table = kernel_table(L, gamma)
            differ = 0
            for seed in range(args.seeds):
                th = sim.weibull_thresholds(L, 2.0, seed=seed)
                differ += not same(run_fast(th, L, gamma),
                                   run_direct_as_simulate(table, th, L))
            print(f"| {L} | {gamma:g} | {differ} of {args.seeds} |", flush=True)
    print()
    L, gamma = 257, 2.2
    table = kernel_table(L, gamma)
    a, b, differ = [], [], 0
    for seed in range(args.dist_seeds):
        th = sim.weibull_thresholds(L, 2.0, seed=seed)
        f, d = run_fast(th, L, gamma), run_direct_as_simulate(table, th, L)
        a.append(f[2][-1])
        b.append(d[2][-1])
        differ += not same(f, d)
    a, b = np.array(a), np.array(b)
    ks = scipy.stats.ks_2samp(a, b, method="asymp")  # exact fails on tied samples
    print(f"sigma_c at L = {L}, gamma = {gamma:g}, {args.dist_seeds} seeds: fast "
          f"{a.mean():.6f} +- {a.std(ddof=1) / np.sqrt(len(a)):.6f}, direct "
          f"{b.mean():.6f} +- {b.std(ddof=1) / np.sqrt(len(b)):.6f}; largest relative "
          f"difference of a pair {np.max(np.abs(a - b) / b):.2e}; sequences that differ "
          f"{differ}; KS two-sample p = {ks.pvalue:.3f}\n")


def check_large(args):
    """The same avalanche sequence as the direct method at a larger L, every gamma, several
    seeds (a realization of the direct method costs about a minute at L = 513)."""
    L = args.check_L
    print(f"## same sequence as the direct method at L = {L}: {args.check_seeds} seeds per "
          "gamma\n")
    print("| L | gamma | seeds | sequences that differ | sigma_c largest relative difference |")
    print("|---:|---:|---:|---:|---:|")
    for gamma in args.gamma:
        table = kernel_table(L, gamma)
        differ, rel = 0, 0.0
        for seed in range(args.check_seeds):
            th = sim.weibull_thresholds(L, 2.0, seed=seed)
            f, d = run_fast(th, L, gamma), run_direct_as_simulate(table, th, L)
            differ += not same(f, d)
            rel = max(rel, abs(f[2][-1] - d[2][-1]) / d[2][-1])
        print(f"| {L} | {gamma:g} | {args.check_seeds} | {differ} | {rel:.1e} |", flush=True)
    print()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--L", type=int, nargs="*", default=[65, 129, 257])
    p.add_argument("--gamma", type=float, nargs="+", default=[0.0, 1.0, 2.2, 3.0, 9.0])
    p.add_argument("--repeats", type=int, default=3, help="repeats of the fast method")
    p.add_argument("--direct-repeats", type=int, default=3)
    p.add_argument("--direct-max-L", type=int, default=1025,
                   help="time the direct method up to this L only")
    p.add_argument("--memory-L", type=int, default=1025)
    p.add_argument("--seeds", type=int, default=50, help="seeds per cell of the agreement table")
    p.add_argument("--dist-seeds", type=int, default=30, help="seeds of the L = 257 sample")
    p.add_argument("--no-memory", action="store_true")
    p.add_argument("--no-agreement", action="store_true")
    p.add_argument("--against", metavar="REV",
                   help="also time the fast method of git revision REV, same thresholds")
    p.add_argument("--fft-error", type=int, nargs="*", default=[], metavar="L",
                   help="measure the FFT convolution's error at these sizes")
    p.add_argument("--fft-sites", type=int, default=15, help="sites per map of --fft-error")
    p.add_argument("--flush-time", type=int, nargs="*", default=[], metavar="L",
                   help="seconds of one flush at these sizes (against --against REV's)")
    p.add_argument("--gathers", type=int, nargs="*", default=[], metavar="L",
                   help="ns per pending term by both layouts of the far kernel's table")
    p.add_argument("--check-L", type=int, default=0, metavar="L",
                   help="also check the sequences against the direct method at this L, for "
                        "every --gamma, on --check-seeds seeds")
    p.add_argument("--check-seeds", type=int, default=3)
    p.add_argument("--to-the-end", action="store_true",
                   help="run the catastrophic avalanche to the last fiber instead of stopping "
                        "where its outcome is certain (as sim.simulate does), and compare "
                        "whole processes")
    args = p.parse_args(argv)
    STOP[0] = not args.to_the_end

    th = sim.weibull_thresholds(9, 2.0, 0)      # compile or load the caches outside timings
    warm()
    run_direct(kernel_table(9, 2.2), th, 9, False, False)
    print(f"# fast method vs direct method\n# machine: {machine()}\n")
    if args.fft_error:
        fft_error(args)
    if args.flush_time:
        flush_time(args)
    if args.gathers:
        gathers(args)
    if args.L:
        speed(args)
    if args.check_L:
        check_large(args)
    if not args.no_memory:
        memory(args)
    if not args.no_agreement:
        agreement(args)


if __name__ == "__main__":
    main()
