"""Numba kernels of the direct method: O(N) work per failing fiber.

Conventions shared by every kernel here
---------------------------------------
* Sites are numbered ``i = y*L + x``; arrays of site values are 1-D of length N = L*L.
* ``ktab`` is the kernel table of :func:`kernel_table`: ``ktab[dy, k]`` is K(r) = r^-gamma
  for the minimum-image displacement (dy, k mod L), K(0) = 0, with every row written twice
  over (length 2L). The kernel row seen from a fiber at column ``xj`` is then the contiguous
  slice ``ktab[dy, L - xj : 2L - xj]``: no modulo, no power and no square root in any inner loop.
* Loads are kept as *margins* against a running drive offset ``D``: fiber i carries the load
  sigma_i = th_i - margin_i + D, so the quasi-static drive (add delta to every intact fiber) is
  ``D += delta`` in O(1), and fiber i is over its threshold when ``margin_i <= D``. A broken
  fiber has margin +inf, which absorbs every later update without a branch.

The kernels do not use fastmath: summation order is fixed in the source, so a realization is
bit-for-bit identical on every IEEE-754 machine, whatever its vector width, given the same
thresholds and kernel table; those come from the C library's log1p and pow on every CPU
(:mod:`sim.libm`).
"""
import numpy as np
from numba import njit

from ._cache import before_kernels
from .disorder import THRESHOLD_MAX
from .libm import power

before_kernels()  # above the first decorator (sim/_cache.py)

_LANES = 8  # independent partial sums per row: ILP for the reduction, fixed order for rounding


@njit(cache=True, nogil=True)
def _intact_sum(ktab, intact, L, yj, xj):
    """Z_j^-1 of the paper: sum over intact fibers k of K(r_kj), in a fixed summation order.

    Each row is summed in eight lanes and the row totals are added in row order, so the
    rounding error is bounded by about (L/8 + L) ulp: 1e-13 relative at L = 257.
    """
    off = L - xj
    total = 0.0
    for y in range(L):
        dy = y - yj
        if dy < 0:
            dy += L
        row = ktab[dy, off:off + L]
        w = intact[y * L:(y + 1) * L]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        a4 = 0.0
        a5 = 0.0
        a6 = 0.0
        a7 = 0.0
        x = 0
        while x + _LANES <= L:
            a0 += row[x] * w[x]
            a1 += row[x + 1] * w[x + 1]
            a2 += row[x + 2] * w[x + 2]
            a3 += row[x + 3] * w[x + 3]
            a4 += row[x + 4] * w[x + 4]
            a5 += row[x + 5] * w[x + 5]
            a6 += row[x + 6] * w[x + 6]
            a7 += row[x + 7] * w[x + 7]
            x += _LANES
        tail = 0.0
        while x < L:
            tail += row[x] * w[x]
            x += 1
        total += (((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))) + tail
    return total


@njit(cache=True, nogil=True)
def _intact_sum_compensated(ktab, intact, L, yj, xj):
    """The same sum as :func:`_intact_sum`, Neumaier-compensated: exact to about 1 ulp.

    Slower; the reference the fast sum is tested against.
    """
    off = L - xj
    s = 0.0
    comp = 0.0
    for y in range(L):
        dy = y - yj
        if dy < 0:
            dy += L
        for x in range(L):
            if intact[y * L + x]:
                v = ktab[dy, off + x]
                t = s + v
                if abs(s) >= abs(v):
                    comp += (s - t) + v
                else:
                    comp += (v - t) + s
                s = t
    return s + comp


@njit(cache=True, nogil=True)
def _transfer(ktab, margin, L, yj, xj, c):
    """Give every fiber i the load c*K(r_ij) (margin_i -= c*K). Broken fibers stay at +inf."""
    off = L - xj
    for y in range(L):
        dy = y - yj
        if dy < 0:
            dy += L
        row = ktab[dy, off:off + L]
        m = margin[y * L:(y + 1) * L]
        for x in range(L):
            m[x] -= c * row[x]


@njit(cache=True, nogil=True)
def _row_minima(margin, L, rowmin):
    """rowmin[y] = min over the row y of the margins (+inf for a row with no intact fiber)."""
    for y in range(L):
        m = margin[y * L:(y + 1) * L]
        b0 = np.inf
        b1 = np.inf
        b2 = np.inf
        b3 = np.inf
        x = 0
        while x + 4 <= L:
            b0 = min(b0, m[x])
            b1 = min(b1, m[x + 1])
            b2 = min(b2, m[x + 2])
            b3 = min(b3, m[x + 3])
            x += 4
        while x < L:
            b0 = min(b0, m[x])
            x += 1
        rowmin[y] = min(min(b0, b1), min(b2, b3))


@njit(cache=True, nogil=True)
def _collect_over(margin, L, rowmin, level, out):
    """Write into ``out`` every site with margin <= level (only rows whose minimum allows it).

    Returns how many were written, in site order.
    """
    n = 0
    for y in range(L):
        if rowmin[y] <= level:
            base = y * L
            for x in range(L):
                if margin[base + x] <= level:
                    out[n] = base + x
                    n += 1
    return n


@njit(cache=True, nogil=True)
def remove_failing(failing, n_fail, thresholds, margin, D, intact, order, n_broken, loads):
    """Break the step's fibers failing[:n_fail]: loads[a] = the load each carried (threshold
    - margin + D), margin +inf, intact 0, appended to ``order``. Returns the new n_broken."""
    for a in range(n_fail):
        j = failing[a]
        loads[a] = thresholds[j] - margin[j] + D
        margin[j] = np.inf
        intact[j] = 0
        order[n_broken] = j
        n_broken += 1
    return n_broken


# An avalanche is certain to break every fiber left once the load they carry, F, exceeds the sum
# of their thresholds by this much relative (certain_catastrophe), or by 4 N eps where that is
# more. It stands for the rounding of the computed loads, whose sum can drift from F: at worst
# about N eps (sum of thresholds + F), under 2 N eps of F where the stop could come; measured
# far less (8e-16 of F at the stop in a review's emulation of the direct method at gamma = 0,
# 200 sets of thresholds over 150 decades). The running sum of thresholds is compensated: its
# own error is of order (N eps)^2.
CERTAIN_MARGIN = 1e-8


@njit(cache=True, nogil=True)
def threshold_sum(thresholds):
    """The running sum of the intact fibers' thresholds at the start: ``acc`` of
    :func:`drop_thresholds` (Neumaier-compensated, [sum, compensation])."""
    acc = np.zeros(2, dtype=np.float64)
    for i in range(thresholds.shape[0]):
        _neumaier(acc, thresholds[i])
    return acc


@njit(cache=True, nogil=True)
def _neumaier(acc, v):
    s = acc[0]
    t = s + v
    if abs(s) >= abs(v):
        acc[1] += (s - t) + v
    else:
        acc[1] += (v - t) + s
    acc[0] = t


@njit(cache=True, nogil=True)
def drop_thresholds(acc, thresholds, failing, n_fail):
    """Take the thresholds of the step's fibers failing[:n_fail] out of the running sum."""
    for a in range(n_fail):
        _neumaier(acc, -thresholds[failing[a]])


@njit(cache=True, nogil=True)
def certain_catastrophe(F, acc, N=0):
    """Whether the running avalanche will break every fiber left, whatever happens next.

    Within an avalanche the intact fibers carry F between them (SPEC: load is conserved),
    and failures only take thresholds out of their sum. While F exceeds that sum, some intact
    fiber carries more than its threshold (the loads cannot all be below their thresholds and
    add up to more than the thresholds do), so the avalanche cannot stop until no fiber is
    left: it is the catastrophic one. Nothing after its start is reported (σ_c, the avalanches
    before it, the broken map before it: :func:`sim.simulate`), so the rest of it need not be
    simulated. ``acc`` is the running threshold sum (:func:`threshold_sum`), N the number of
    fibers (the margin, CERTAIN_MARGIN; 0 for the bare constant, as the fast method of
    3f447b5 to a40a5e7 calls it under ``bench_fast.py --against``).
    """
    margin = max(CERTAIN_MARGIN, 4.0 * N * 2.220446049250313e-16)
    return F * (1.0 - margin) > acc[0] + acc[1]


@njit(cache=True, nogil=True)
def finish_certain(intact, order, n_broken):
    """After a certain catastrophe: the fibers still intact go to ``order`` in site order
    (they would all fail in this avalanche; in what order is left unsimulated)."""
    for i in range(intact.shape[0]):
        if intact[i]:
            order[n_broken] = i
            n_broken += 1
    return n_broken


@njit(cache=True, nogil=True)
def stop_if_certain(F, acc, thresholds, failing, n_fail, intact, order, n_broken):
    """The certain stop, after a step's fibers failing[:n_fail] are out of ``intact``: takes
    their thresholds out of the running sum ``acc``, and where the avalanche is now certain to
    break every fiber left (:func:`certain_catastrophe`) lists those in ``order`` after the
    n_broken broken ones (:func:`finish_certain`). Returns how many it listed, 0 where the
    avalanche is not certain yet."""
    drop_thresholds(acc, thresholds, failing, n_fail)
    if not certain_catastrophe(F, acc, intact.shape[0]):
        return 0
    return finish_certain(intact, order, n_broken) - n_broken


@njit(cache=True, nogil=True)
def new_records(N):
    """What every kernel records of a realization, room for N of each: the failure order,
    and by avalanche its size, lifetime, stress and start (:func:`trimmed` cuts them)."""
    return (np.empty(N, dtype=np.int64), np.empty(N, dtype=np.int64),
            np.empty(N, dtype=np.int64), np.empty(N, dtype=np.float64),
            np.empty(N, dtype=np.int64))


@njit(cache=True, nogil=True)
def trimmed(sizes, lifetimes, stress, order, start, n_aval):
    """The records of :func:`new_records` as the kernels return them: the n_aval avalanches'
    sizes, lifetimes, stresses, the whole failure order and the avalanches' starts."""
    return (sizes[:n_aval].copy(), lifetimes[:n_aval].copy(), stress[:n_aval].copy(), order,
            start[:n_aval].copy())


@njit(cache=True, nogil=True)
def check_thresholds(th, L):
    """The kernels' own guard, for their direct callers (:func:`sim.simulate` checks first,
    naming the site): one threshold per site, each finite, >= 0 and <= THRESHOLD_MAX. A NaN
    fails every comparison, so a run would never find it over its load and would write past
    its arrays."""
    if th.size != L * L:
        raise ValueError("thresholds must hold one value per site, L * L")
    for i in range(th.size):
        if not 0.0 <= th[i] <= THRESHOLD_MAX:
            raise ValueError("thresholds must be finite, >= 0 and <= THRESHOLD_MAX "
                             "(sim.simulate names the site)")


@njit(cache=True, nogil=True)
def run_direct(ktab, thresholds, L, check, compensated, stop_when_certain=False):
    """Simulate one realization to global failure by the direct method (SPEC, exactly).

    Parameters
    ----------
    ktab : float64[L, 2L]
        Kernel table from :func:`kernel_table`.
    thresholds : float64[N]
        sigma_th,i in site order.
    L : int
        Linear size.
    check : bool
        Also measure, after every parallel step, the total load carried by the intact fibers
        against F (load conservation); costs O(N) per step.
    compensated : bool
        Compute every intact sum with compensated summation (for tests of the fast sum).
    stop_when_certain : bool
        Stop once the running avalanche is certain to break every fiber left
        (:func:`certain_catastrophe`): its size is then every fiber intact at its start, as
        it would be, but its lifetime counts only the steps run and ``order`` lists the
        fibers it had not yet broken in site order. Everything before it is unchanged bit
        for bit; :func:`sim.simulate` reports nothing after its start.

    Returns
    -------
    sizes, lifetimes : int64[n]
        Every avalanche in order, the catastrophic one last.
    stress : float64[n]
        F/N at the drive that triggered each avalanche.
    order : int64[N]
        Sites in the order they failed (within a step, in site order).
    start : int64[n]
        Number of fibers broken when each avalanche started.
    max_load_error : float
        With ``check``: the largest |sum of intact loads - F| / F seen after any step; else 0.
    """
    N = L * L
    check_thresholds(thresholds, L)
    margin = thresholds.copy()
    intact = np.ones(N, dtype=np.uint8)
    rowmin = np.empty(L, dtype=np.float64)
    failing = np.empty(N, dtype=np.int64)
    loads = np.empty(N, dtype=np.float64)
    z = np.empty(N, dtype=np.float64)
    order, sizes, lifetimes, stress, start = new_records(N)

    D = 0.0          # drive offset: total external load added per intact fiber
    F = 0.0          # total load carried by the intact fibers
    n_intact = N
    n_broken = 0
    n_aval = 0
    max_err = 0.0
    th_left = threshold_sum(thresholds) if stop_when_certain else np.zeros(2)
    _row_minima(margin, L, rowmin)
    while n_intact > 0:
        # Quasi-static drive: raise every intact fiber to the weakest one's threshold.
        level = rowmin.min()
        F += (level - D) * n_intact
        D = level
        stress[n_aval] = F / N
        start[n_aval] = n_broken
        n_fail = _collect_over(margin, L, rowmin, D, failing)
        size = 0
        steps = 0
        while n_fail > 0:
            steps += 1
            size += n_fail
            # Remove every fiber of this step before any load moves (SPEC: I is the set
            # of intact fibers after the step's failures).
            n_broken = remove_failing(failing, n_fail, thresholds, margin, D, intact, order,
                                      n_broken, loads)
            n_intact -= n_fail
            if n_intact == 0:
                break
            if stop_when_certain:
                left = stop_if_certain(F, th_left, thresholds, failing, n_fail, intact, order,
                                       n_broken)
                if left:
                    size += left
                    n_broken += left
                    n_intact = 0
                    break
            for a in range(n_fail):
                j = failing[a]
                if compensated:
                    z[a] = _intact_sum_compensated(ktab, intact, L, j // L, j % L)
                else:
                    z[a] = _intact_sum(ktab, intact, L, j // L, j % L)
            for a in range(n_fail):
                j = failing[a]
                _transfer(ktab, margin, L, j // L, j % L, loads[a] / z[a])
            _row_minima(margin, L, rowmin)
            if check:
                total = 0.0
                for i in range(N):
                    if intact[i]:
                        total += thresholds[i] - margin[i] + D
                err = abs(total - F) / F if F > 0.0 else abs(total)
                max_err = max(max_err, err)
            n_fail = _collect_over(margin, L, rowmin, D, failing)
        sizes[n_aval] = size
        lifetimes[n_aval] = steps
        n_aval += 1
    return trimmed(sizes, lifetimes, stress, order, start, n_aval) + (max_err,)


def kernel_table(L, gamma):
    """The table ``ktab[dy, k] = K(r)`` with r the minimum-image distance of (dy, k mod L).

    Shape (L, 2L), float64, read-only; K(r) = r**-gamma for r > 0 and K(0) = 0, so a fiber
    never sends load to itself. Built once per (L, gamma), with the correctly rounded ``sqrt``
    and the C library's ``pow`` on every CPU (:mod:`sim.libm`).
    """
    r = distance_grid(L)
    k = np.where(r > 0.0, power(np.where(r > 0.0, r, 1.0), -float(gamma)), 0.0)
    table = np.ascontiguousarray(np.concatenate([k, k], axis=1))
    table.setflags(write=False)
    return table


def distance_grid(L):
    """r[dy, dx]: the minimum-image distance of the displacement (dy, dx), float64 (L, L)."""
    d = np.arange(L)
    d = np.minimum(d, L - d).astype(np.float64)
    return np.sqrt(d[:, None] ** 2 + d[None, :] ** 2)
