"""Tasks of a campaign: the (gamma, L, realization) grid, stable identities, seeds, cost model."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import sim

# Cost model of one realization, one core of the development machine (bench/README.md).
# Direct method: seconds = C0 + C2 * N**2 (3.2 s at L = 257, 0.22 s at L = 129).
COST_C0 = 0.02
COST_C2 = 7.4e-10
# Fast method: seconds = C0 + the time measured at the sizes below (the slowest of gamma = 1,
# 2.2, 3 and 9, rounded up, by sim.simulate or bench_fast.py, whichever said more; bench/
# README.md, "The cost model"), a power of N between two of them and beyond the ends that of
# the nearest two. Its cost grows faster than N^1.5 past the caches (x10 per doubling of L
# above 513): the single power it had (0.02 s + 4e-8 s x N^1.5) was up to 2.8 times high.
# At 2049 and 4097 (2026-12-18) the Xeon's figures less what ducc0's FFT gained: at 2049
# each gamma's time divided by its measured speed-up, the largest (gamma = 1: 180 s / 1.22 =
# 148 s) rounded up. At 4097 the figure at 2049 times the x9.6 per doubling measured alone on
# the AMD EPYC the same day, with the prefetch (2276 s against 237.8 s; bench/README.md,
# "Alone, one day"), rounded up: the 900 s it was (the Xeon's 1945 s less the gains of
# ducc0's FFT and of the prefetch, measured on the EPYC) was 2.5 times below the EPYC's time,
# where 1025 and 2049 are 1.5 and 1.6 times below it.
FAST_SECONDS = ((65, 0.011), (129, 0.055), (257, 0.36), (513, 1.9), (1025, 18.1), (2049, 150.0),
                (4097, 1450.0))
# gamma = 0 by the fast method: a uniform kernel, run by its own O(N log N) path (sim.fast.
# _run_uniform), under 6 % of the time above from L = 513 up (1.3 % at 2049). The slowest of 5
# seeds, rounded up, by bench/bench_cost.py on the AMD EPYC (bench/README.md, "The cost
# model"), which is 1.2 to 1.4 times slower than the Xeon of FAST_SECONDS at gamma > 0.
UNIFORM_SECONDS = ((65, 0.0025), (129, 0.007), (257, 0.025), (513, 0.11), (1025, 0.65),
                   (2049, 2.5), (4097, 11.5))


@dataclass(frozen=True, order=True)
class Task:
    """One realization of one (gamma, L): the unit of work.

    ``id`` is derived from the parameters alone, so adding values to a spec never renumbers or
    changes the existing tasks.
    """

    L: int
    gamma: float
    realization: int

    @property
    def id(self) -> str:
        return task_id(self.gamma, self.L, self.realization)

    @property
    def N(self) -> int:
        return self.L * self.L


def task_id(gamma, L, realization) -> str:
    """The stable name of a task, e.g. ``L65-g2.2-r3``."""
    return f"L{int(L)}-g{float(gamma)!r}-r{int(realization)}"


def task_seed(master_seed: int, L: int, realization: int) -> int:
    """The threshold seed of realization r at size L (SPEC: common random numbers across gamma).

    A 64-bit integer drawn from ``SeedSequence([master_seed, L, r])``; ``sim.simulate(...,
    seed=task_seed(...))`` and ``fbm-sim --seed`` with it reproduce the task bit for bit.
    """
    state = np.random.SeedSequence([master_seed, L, realization]).generate_state(2, np.uint32)
    return int(state[0]) | (int(state[1]) << 32)


# numpy's SeedSequence (O'Neill's seed_seq_fe, pool of 4 words), for many entropies at once.
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_M32 = 0xFFFFFFFF


def _words(n):
    """An int as numpy's SeedSequence reads it: 32-bit words, least significant first."""
    out = [n & _M32]
    n >>= 32
    while n:
        out.append(n & _M32)
        n >>= 32
    return out


def task_seeds(master_seed, L, realization):
    """:func:`task_seed` of many (L, realization) pairs at once (uint64 array), by numpy's
    SeedSequence algorithm written over arrays: equal to it bit for bit (a test checks), and
    a thousand times faster for a campaign of a million tasks."""
    L = np.asarray(L, dtype=np.uint64)
    r = np.asarray(realization, dtype=np.uint64)
    if np.any(L >= 2**32) or np.any(r >= 2**32):
        raise ValueError("L and realization must be below 2**32")
    entropy = [np.full(L.shape, w, np.uint32) for w in _words(int(master_seed))]
    entropy += [L.astype(np.uint32), r.astype(np.uint32)]
    if len(entropy) > 4:
        raise ValueError("master seed too large for the vectorized seed derivation")
    with np.errstate(over="ignore"):
        hc = [_INIT_A]

        def hashmix(value):
            value = value ^ np.uint32(hc[0])
            hc[0] = (hc[0] * _MULT_A) & _M32
            value = value * np.uint32(hc[0])
            return value ^ (value >> np.uint32(16))

        def mix(x, y):
            result = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
            return result ^ (result >> np.uint32(16))

        zero = np.zeros(L.shape, np.uint32)
        pool = [hashmix(entropy[i] if i < len(entropy) else zero) for i in range(4)]
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        hb = _INIT_B
        state = []
        for i in range(2):
            value = pool[i] ^ np.uint32(hb)
            hb = (hb * _MULT_B) & _M32
            value = value * np.uint32(hb)
            state.append(value ^ (value >> np.uint32(16)))
    return state[0].astype(np.uint64) | (state[1].astype(np.uint64) << np.uint64(32))


def expected_cost(rows, method="auto") -> float:
    """Summed :func:`expected_seconds` of task rows (fields "L" and "gamma"): one cost for
    each distinct L, and another for gamma = 0 there."""
    Ls, zero = np.asarray(rows["L"]), np.asarray(rows["gamma"]) == 0.0
    total = 0.0
    for uniform in (False, True):
        values, counts = np.unique(Ls[zero == uniform], return_counts=True)
        gamma = 0.0 if uniform else None
        total += sum(c * expected_seconds(int(v), method, gamma) for v, c in zip(values, counts))
    return float(total)


def expected_seconds(L, method="auto", gamma=None) -> float:
    """Estimated wall time of one task at size L on one core of the reference machines (the
    Xeon and EPYC of bench/README.md), by the algorithm ``method`` resolves to at that size
    (``sim.resolve_method``). Only gamma = 0 changes it (the fast method's uniform path);
    None stands for any other gamma."""
    if sim.resolve_method(int(L), 1.0 if gamma is None else gamma, method) == "fast":
        return COST_C0 + (uniform_seconds(L) if gamma == 0.0 else fast_seconds(L))
    N = float(L) * float(L)
    return COST_C0 + COST_C2 * N * N


def zero_apart(L, method="auto") -> bool:
    """Whether gamma = 0 has a figure of its own at size L (the fast method's uniform path),
    so that its tasks are costed, bundled and timed apart from the others of that size."""
    return expected_seconds(L, method, 0.0) != expected_seconds(L, method)


def fast_seconds(L) -> float:
    """The fast method's measured seconds at size L (FAST_SECONDS), a power of N between the
    two sizes around L, or beyond the ends that of the two nearest."""
    return _through(FAST_SECONDS, L)


def uniform_seconds(L) -> float:
    """The same for gamma = 0 (UNIFORM_SECONDS)."""
    return _through(UNIFORM_SECONDS, L)


def _through(measured, L):
    sizes = [size for size, _ in measured]
    k = min(max(int(np.searchsorted(sizes, L)), 1), len(sizes) - 1)
    (L0, t0), (L1, t1) = measured[k - 1], measured[k]
    power = math.log(t1 / t0) / math.log(L1 / L0)      # of L, twice that of N
    return t0 * (L / L0) ** power


def cost_model_text(method="auto") -> str:
    """The cost model in words, for reports."""
    direct = f"{COST_C0:g} s + {COST_C2:.2g} s x N^2"
    fast = (f"{COST_C0:g} s + the time measured at L = {FAST_SECONDS[0][0]} to "
            f"{FAST_SECONDS[-1][0]}, e.g. {fast_seconds(1025):.3g} s at L = 1025 "
            f"({uniform_seconds(1025):.2g} s at gamma = 0)")
    if method == "direct":
        return f"direct method, {direct}"
    if method == "fast":
        return f"fast method, {fast}"
    return f"direct method below L = {sim.limits.AUTO_MIN_L}, {direct}; fast from there, {fast}"


def spec_tasks(spec) -> list[Task]:
    """Every task of a spec, in the canonical order (L, gamma, realization)."""
    return [Task(L, g, r) for L in spec.Ls for g in spec.gammas
            for r in range(spec.realizations_at(L))]


def n_tasks(spec) -> int:
    return len(spec.gammas) * sum(spec.realizations_at(L) for L in spec.Ls)


def spec_grid(spec):
    """Every task of a spec as arrays, in the canonical order (L, gamma, realization): a dict
    of ``id`` (S48, :func:`task_id`), ``L``, ``gamma``, ``realization``. Built at once, so a
    spec of a million tasks plans in seconds."""
    nG = len(spec.gammas)
    counts = [spec.realizations_at(Lv) for Lv in spec.Ls]
    r = np.concatenate([np.tile(np.arange(R, dtype=np.int64), nG) for R in counts])
    L = np.repeat(np.asarray(spec.Ls, dtype=np.int64), [nG * R for R in counts])
    gamma = np.concatenate([np.repeat(np.asarray(spec.gammas, dtype=np.float64), R)
                            for R in counts])
    suffixes = [str(k) for k in range(max(counts))]
    ids = [prefix + k for Lv, R in zip(spec.Ls, counts) for g in spec.gammas
           for prefix in (f"L{int(Lv)}-g{float(g)!r}-r",) for k in suffixes[:R]]
    return {"id": np.array(ids, dtype="S48"), "L": L, "gamma": gamma, "realization": r}
