"""The fast method: the same process as :func:`sim.kernels.run_direct`, sub-quadratic.

Every failing fiber j sends c_j K(r_ij) to each intact fiber i, with c_j = sigma_j / Z_j. The
kernel is split into three parts, K = Kmin + Knear + Kfar:

* **uniform**: Kmin, the smallest kernel value on the torus, goes to every intact fiber alike.
  It is a running offset ``E`` (with the quasi-static drive folded in), O(1) per failure.
  At gamma = 0 this is the whole kernel: global load sharing costs O(1) per failure.
* **near**: K - Kmin for 0 < r <= R, added at once to the ~pi R^2 fibers around j.
* **far**: Kfar = K - Kmin for r > R, deferred. Failures whose far field is not yet applied are
  *pending*; every so often a **flush** applies all of them at once with one FFT convolution
  on the periodic lattice (Kfar is a function on the torus, so the circular convolution is the
  exact sum, up to rounding).

A fiber i carries sigma_i = th_i - m_i + E + far_i, where m_i is its margin (threshold minus the
load applied so far) and far_i the pending far field. far_i is bounded by U_b, a sum over
pending failures of c_p times the largest Kfar between p and i's block: a fiber with
m_i - U_b > E cannot be over its threshold. The lattice is cut into B x B blocks, and the
blocks into groups of k x k; the bound is two levels deep, so that it stays tight near a
failure and cheap far from it. A failure adds to each block of the 3 x 3 groups around its
own the largest Kfar between its block and that block (Uf), and to every other group the
largest Kfar between the two groups (Uc): U_b = Uf_b + Uc_(b's group), about (3k)^2 +
(L / kB)^2 additions per failure. The fibers that could be over threshold (the *candidates*)
carry far_i exactly, summed in pending order, and are the only ones ever examined one by one;
the others are watched through the minimum margin of their block, and the blocks through the
smallest nbmin - Uf of their group. The drive's minimum and every step's failures are found
among the candidates. Which fibers are candidates, and when they became so, changes no
result: a candidate's far_i is the same sum in the same order whenever it was made one.

The intact sum Z_j = Kmin * n_intact + (near part, exact) + (far part) takes its far part from
the last flush (an FFT convolution of the intact map with Kfar) minus the pending failures near
j. Whenever that could have cost more than 1e-12 relative (the result is small against the
flushed sum), Z_j is recomputed exactly in O(N), as the direct method does. A failure whose
Z_j is below a single far kernel value (no intact fiber near it) would put a huge c_j into
the FFT, whose rounding is relative to its largest input: it is transferred exactly instead.
Both exact operations run over a list of the intact sites once at most N / LISTED are left,
with the same bits as over the whole lattice. Once few fibers are left (at most N / ENDGAME),
the rest runs by the direct method over the list of intact fibers, O(intact) per failure
(one failing fiber's terms after the other's, in site order, read from a folded table 8
times smaller than ktab).

The innermost passes (a candidate's far field over the pending failures, a step's far fields
to the candidates, the endgame's sums and transfers) advance four independent sums at a time
and index with unsigned integers: each sum still takes its terms in its own order, so these
are the bits of one sum at a time; tests hold them to that, bit for bit. Their terms are
gathers from the far kernel's table, at random places: above L = OCTANT_ABOVE_L the table is
kept as an octant (Kfar is symmetric in dx and dy), half the memory of the folded quarter, so
that more of it stays in the caches; the values and their order are the same, so are the bits.
There, too, a candidate's pass asks the caches for the values it will read a few failures on
(a prefetch: no effect on any value), so that the misses overlap.

Like the direct method, it can stop once the running avalanche is certain to break every fiber
left (``stop_when_certain``, as :func:`sim.simulate` runs it; :func:`sim.kernels.
certain_catastrophe`): the load F then exceeds the thresholds left, so some fiber is always
over its own. Nothing after the catastrophic avalanche's start is reported, and the part left
out is the costly one at large gamma (a crack through a mostly broken lattice, where the
exact O(N) sums and transfers run).

Given the same thresholds, the process is the direct method's: same avalanches, same broken
maps; the loads differ only in rounding (the order of additions, and the FFT's error of about
2e-15 of the pending loads, up to 2e-14 above L = 1025), so a decision could flip only where a
margin is that close to another or to its threshold. bench/bench_fast.py counts how often:
never, in 750 realizations.

The flush runs its FFTs in object mode (``numba.objmode``); the rest is compiled. They are
ducc0's: up to L = 1025 two real transforms in arrays kept for the run (:func:`convolve_far`;
1.6 to 1.9 times faster than scipy's pocketfft from L = 129 on, which served there before
2026-12-18; a flush inside a run at 1025 about 1.3 times), above
it the flush's two convolutions (the pending loads, the intact map) as one complex transform
(:func:`_flush_py`; half scipy's time at 2049 and 4097). Kfar's spectrum is scipy's rfft2.
The FFT's rounding depends on the ducc0 and scipy builds (a campaign file records both
versions), so the fast method is reproducible bit for bit on a given installation, not
across them (the direct method is, on any machine with the same C math library:
:mod:`sim.libm`).
"""
import math

import ducc0
import numpy as np
import scipy.fft
from llvmlite import ir
from numba import njit, objmode, types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from ._cache import before_kernels
from .libm import power
from .kernels import (_LANES, _intact_sum, _intact_sum_compensated, _transfer,
                      check_thresholds, distance_grid, kernel_table, new_records,
                      remove_failing, stop_if_certain, threshold_sum, trimmed)

before_kernels()  # above the first decorator (sim/_cache.py)

# A pending far field is bounded with the block-to-block table inflated by this much, so the
# bound holds against the rounding of the two sums (each ~1e-16 per term).
_BOUND_SLACK = 1e-9
# Error of the FFT circular convolution against its largest possible output, far_scale:
# where it could cost a failing fiber's intact sum more than Z_REL_TARGET relative, the sum
# is recomputed exactly. The bound follows the intact fraction f of the map convolved: by
# Parseval, with |Kfar^| <= far_scale, the error's root mean square over the sites is about
# eps sqrt(f) far_scale or less. Measured by bench_fast.py --fft-error on random maps, f from
# 0.005 to 0.9, against correctly rounded sums at sampled sites and, since 2026-12-18, at
# every site against the same convolution by FFTs in long double (bench/README.md, an
# eleventh pass). By ducc0's transforms, which serve at every size since then, the largest
# error over every site was 1.81e-15 sqrt(f) far_scale at L = 257, 1.40e-15 at 513 and
# 2.04e-15 at 1025 (two real transforms), 2.60e-15 at 2049 and 2.89e-15 at 4097 (one
# complex transform; 2049 = 3 x 683 and 4097 = 17 x 241 take Bluestein's path); at sampled
# sites alone about half that. The bound taken is 6e-15 sqrt(f) far_scale at every size,
# about twice the largest measured, and recomputes no sum exactly in runs at L = 257
# (gamma = 9), 1025 (gamma = 1, 3, 9) and 2049 (gamma = 2.2), as 3e-15 did not. (Above
# L = 1025 the bound was 3e-15 sqrt(f) until 2026-12-18, which the largest error at any site
# came within 1.04 times of at 4097. Up to L = 1025 a constant 1e-15 far_scale served until
# then, which the transforms were measured to exceed, by 1.16e-15 far_scale at sampled
# sites at 1025; a constant bound large enough would recompute exactly most intact sums of
# the last avalanche, which are small: 222,549 of them at L = 2049, gamma = 2.2, with
# 1e-14.)
_FFT_REL_ERR = 6e-15
_FFT_LARGE_L = 1025
Z_REL_TARGET = 1e-12
# Above this size the far kernel's table is kept as an octant (:func:`octant`), half the
# memory of the folded quarter that serves up to it: the same values, read in the same order,
# so the same bits. Its index costs a few more operations a term. Measured on one AMD EPYC
# VM (32 MB of L3; bench_fast.py --gathers, bench/README.md): at L = 2049 (8.4 MB against
# 4.2 MB) the octant's gathers were 2.4 to 2.9 times faster (1.4 to 2.8 in a busier run), at
# 4097 (33.6 against 16.8 MB) level with the quarter's, and at L <= 1025, where the quarter is
# at most 2.1 MB, 0.73 to 0.97 times as fast. A whole L = 2049 run gained 3 % on the quiet
# machine and 29 % beside other work (the caches contended). Not measured on other CPUs.
OCTANT_ABOVE_L = 1025
# How many pending failures ahead a candidate's pass asks the caches for its far kernel
# values (a prefetch, _add_far), in the octant above PREFETCH_ABOVE_L: there its gathers, at
# random places, leave the caches. Measured on one AMD EPYC VM (bench/README.md, a ninth
# pass): at L = 4097 (a 16.8 MB octant) a term costs 2.4 to 2.7 times less, a whole run 1.65
# times less; at 2049 (4.2 MB, mostly in the caches) 1.15 to 1.33 times more, so 2049 goes
# without. No effect on any value.
AHEAD = 32
PREFETCH_ABOVE_L = 2049
# Once at most N / ENDGAME fibers are intact, the rest runs by the direct method over them.
ENDGAME = 64
# Once at most N / LISTED fibers are intact, an exact intact sum or transfer (O(N) each, for
# a failure deep inside a broken region) runs over a list of the intact sites, bit for bit the
# same as over the whole lattice.
LISTED = 4


def _flush_py(cgrid, intact, m, zbase, kf_hat, L, margins, sums, k_full, work=None,
              rbuf=None):
    """Apply every pending far field (cgrid) to the margins (``margins``); rebuild the far
    intact sums (``sums``).

    Both are circular convolutions with Kfar on the L x L torus, by FFTs. Each is left out
    where it would change nothing: the margins with nothing pending (cgrid is zero), the sums
    with no failure since they were last rebuilt (the same map gives the same bits).

    Given ``k_full`` (Kfar's whole spectrum, which is real: Kfar is even), the sizes above
    _FFT_LARGE_L, the transforms are ducc0's (half the time of scipy's pocketfft at 2049 =
    3 x 683 and 4097 = 17 x 241, bench/README.md), and the two convolutions run as one
    complex transform, the pending loads the real part and the intact map the imaginary one:
    for those factors a real transform costs about three quarters of a complex one. The two
    parts share the transform's rounding. With loads spread over many failures it follows
    the largest values in the transform, the maps' sums (the zero frequency): the loads are
    scaled by a power of two (exactly) so that theirs is about an eighth of the intact count
    (0.09 to 0.18 of it). The intact sums then keep about the error of their own real
    transform, which their guard's bound rests on, and the pending far field's grows 1.4 to 6
    times, to under 1e-14 of its largest value at sampled sites, 1.6e-14 at every site of the
    maps measured at 2049 (bench_fast.py --fft-error measures both). One
    load far above the others (a failure with few intact fibers near it, at large gamma)
    would swamp the intact sums instead, by up to 90 times at L = 257: where the largest
    scaled load exceeds half the intact map's norm (sqrt of the intact count), the two run
    as two real transforms. Without ``k_full`` (L <= _FFT_LARGE_L) they are two real
    transforms (ducc0's too since 2026-12-18: 1.6 to 1.9 times faster than scipy's pocketfft
    at L = 129 to 1025, bench/README.md, an eleventh pass).

    ``work``, an L x L complex array or None, holds the complex transform: run_fast passes
    one for the whole run, as a fresh array of that size costs page faults and zeroed pages
    every flush (3 % of a flush at L = 2049, a quarter at 4097: bench/README.md). Without
    ``k_full`` (up to _FFT_LARGE_L, or fft_model=0 at any size), ``work`` (L x (L // 2 + 1)
    complex) and ``rbuf`` (L x L real), or None, hold the real transforms' spectrum and the
    map convolved (convolve_far): the same bits, with no array allocated (a flush 1.4 times
    faster at L = 1025, a run 1.14 times, in the tenth pass).
    Their contents in and out do not matter.
    """
    large = bool(k_full.size)
    if margins and sums and large:
        total = float(cgrid.sum())                   # the loads c_j = sigma_j / Z_j are >= 0
        n = float(intact.sum())
        s = math.ldexp(1.0, round(math.log2(0.125 * n / total))) if total > 0.0 < n else 0.0
        if 0.0 < s * float(cgrid.max()) <= 0.5 * math.sqrt(n):
            z = work if work is not None else np.empty((L, L), dtype=np.complex128)
            _pack(cgrid, intact, s, z)
            ducc0.fft.c2c(z, axes=(0, 1), forward=True, out=z, nthreads=1)
            z *= k_full
            ducc0.fft.c2c(z, axes=(0, 1), forward=False, inorm=2, out=z, nthreads=1)
            _unpack(z, 1.0 / s, m, zbase)
            return
    # two real convolutions, in the kept arrays where given (above _FFT_LARGE_L ``work`` is
    # the complex transform's: ducc0 then allocates, with the same bits)
    spec, out = (None, None) if large or work is None or rbuf is None else (work, rbuf)
    if margins:
        m -= convolve_far(cgrid.reshape(L, L), kf_hat, L, spec, out).reshape(L * L)  # broken: +inf
    if sums:
        if out is None:
            imap = intact.reshape(L, L).astype(np.float64)
        else:
            imap = out
            np.copyto(imap, intact.reshape(L, L))
        convolve_far(imap, kf_hat, L, spec, zbase.reshape(L, L))


def convolve_far(a, kf_hat, L, spec=None, out=None):
    """The circular convolution of the real L x L map ``a`` with Kfar (``kf_hat``: its half
    spectrum) by ducc0's real FFT and its inverse; returns ``out``. Given ``spec``
    (L x (L // 2 + 1) complex) and ``out`` (L x L real, not overlapping ``a``), the transforms
    run in them and allocate nothing, with the same bits as in arrays of their own (ducc0
    checks both shapes)."""
    spec = ducc0.fft.r2c(a, axes=(0, 1), forward=True, out=spec, nthreads=1)
    np.multiply(spec, kf_hat, out=spec)
    return ducc0.fft.c2r(spec, axes=(0, 1), forward=False, lastsize=L, inorm=2, out=out,
                         nthreads=1, allow_overwriting_input=True)


@njit(cache=True, nogil=True)
def _pack(cgrid, intact, s, z):
    """z = s * cgrid + i * intact, on the L x L grid (s is a power of two: exact)."""
    zf = z.reshape(cgrid.size)
    for i in range(cgrid.size):
        zf[i] = complex(s * cgrid[i], intact[i])


@njit(cache=True, nogil=True)
def _unpack(z, inv, m, zbase):
    """The margins less z's real part times inv (1 / s, exact), the far intact sums its
    imaginary part; broken fibers' margins stay +inf."""
    zf = z.reshape(m.size)
    for i in range(m.size):
        w = zf[i]
        m[i] -= w.real * inv
        zbase[i] = w.imag


def kfar_grid(kfar, L):
    """Kfar on the whole L x L torus, grid[dy, dx], from the table of :func:`fast_tables`
    (its folded quarter or its octant): for tests and benchmarks."""
    fold = np.minimum(np.arange(L), L - np.arange(L))
    a, b = fold[:, None], fold[None, :]
    if kfar.ndim == 2:
        return kfar[a, b]
    hi = np.maximum(a, b)
    return kfar[hi * (hi + 1) // 2 + np.minimum(a, b)]


@njit(cache=True, nogil=True)
def full_spectrum(kf_hat, L):
    """Kfar's whole L x L spectrum from its half, ``kf_hat`` (scipy's rfft2): the real parts
    (Kfar is even, so its transform is real), and column x >= L // 2 + 1 that of L - x."""
    h = L // 2 + 1
    k_full = np.empty((L, L), dtype=np.float64)
    for y in range(L):
        for x in range(L):
            k_full[y, x] = kf_hat[y, x].real if x < h else kf_hat[y, L - x].real
    return k_full


@njit(cache=True, nogil=True)
def _zguard(far_scale, L, n_intact):
    """Below this an intact sum is recomputed exactly: where the FFT's error (of the intact
    map with n_intact fibers, convolved at the last flush) could exceed Z_REL_TARGET of it.
    The bound follows sqrt(n_intact / N) (_FFT_REL_ERR)."""
    return far_scale * _FFT_REL_ERR * math.sqrt(n_intact / (L * L)) / Z_REL_TARGET


@njit(cache=True, nogil=True)
def fold_tables(L):
    """FY[d + L] = h * min(|d|, L - |d|), FX[d + L] = min(|d|, L - |d|) for -L <= d < L, with
    h = L // 2 + 1: Kfar between rows y, y' and columns x, x' is kfar[FY[y - y' + L] +
    FX[x - x' + L]] in a folded quarter, two lookups in tables of 2L entries that stay in the
    caches (in the far kernel's octant, _kf reads FX alone)."""
    FY = np.empty(2 * L, dtype=np.int64)
    FX = np.empty(2 * L, dtype=np.int64)
    h = L // 2 + 1
    for k in range(2 * L):
        d = abs(k - L)
        FX[k] = min(d, L - d)
        FY[k] = FX[k] * h
    return FY, FX


def _unsigned(a):
    """The same non-negative int64 values, seen as uint64 (the same memory); None stays None
    (the octant's FY)."""
    return None if a is None else a.view(np.uint64)


@overload(_unsigned, inline="always")
def _unsigned_typed(a):
    if isinstance(a, types.NoneType):
        return lambda a: None
    return lambda a: a.view(np.uint64)


def octant(quarter):
    """The far kernel's folded quarter, ``quarter[a, b]`` for a, b in 0 ... L // 2, as the
    flat octant table that :func:`_kf` reads with FY None: row max(a, b) of the lower
    triangle, entry min(a, b), the rows in order. Kfar depends on the distance alone, so the
    quarter is symmetric, exactly, and the octant holds the same values in half the memory:
    more of it stays in the caches for the gathers of the pending far fields."""
    if not np.array_equal(quarter, quarter.T):
        raise ValueError("the far kernel's folded quarter is not symmetric")
    return np.ascontiguousarray(quarter[np.tril_indices(quarter.shape[0])])


def _quarter_layout(kfar, L):
    h = L // 2 + 1
    if kfar.shape[0] != h or kfar.shape[1] != h:
        raise ValueError("the far kernel's folded quarter must be h x h, h = L // 2 + 1")
    FY, FX = fold_tables(L)
    return kfar.reshape(kfar.size), FY, FX


def _octant_layout(kfar, L):
    h = L // 2 + 1
    if kfar.size != h * (h + 1) // 2:   # a flat quarter, say: it would read wrong values
        raise ValueError("the far kernel's octant must hold h (h + 1) / 2 values, "
                         "h = L // 2 + 1")
    return kfar, None, fold_tables(L)[1]


def far_layout(kfar, L):
    """(table, FY, FX) for :func:`_kf` from the table of :func:`fast_tables`: a folded
    quarter (h x h) flat with FY, or an octant (flat) with FY None, a type of its own, so
    that numba compiles the passes of each layout apart, with no test per term."""
    return (_quarter_layout if kfar.ndim == 2 else _octant_layout)(kfar, L)


@overload(far_layout)
def _far_layout_typed(kfar, L):
    return _quarter_layout if kfar.ndim == 2 else _octant_layout


def _kf_quarter(kfar, FY, FX, iy, ix):
    return kfar[FY[iy] + FX[ix]]


def _octant_index(FX, iy, ix):
    a = FX[iy]
    b = FX[ix]
    hi = max(a, b)
    return ((hi * hi + hi) >> 1) + (a + b - hi)


def _kf_octant(kfar, FY, FX, iy, ix):
    return kfar[_octant_index(FX, iy, ix)]


def _kf(kfar, FY, FX, iy, ix):
    """Kfar between two sites whose rows differ by iy - L and columns by ix - L (table, FY
    and FX from :func:`far_layout`): from the folded quarter, kfar[FY[iy] + FX[ix]], or with
    FY None from the octant (:func:`octant`), at the folded distances FX[iy] and FX[ix]."""
    return (_kf_octant if FY is None else _kf_quarter)(kfar, FY, FX, iy, ix)


@overload(_kf, inline="always")
def _kf_typed(kfar, FY, FX, iy, ix):
    return _kf_octant if isinstance(FY, types.NoneType) else _kf_quarter


@overload(_octant_index, inline="always")
def _octant_index_typed(FX, iy, ix):
    return _octant_index


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Ask the caches for arr[idx] (LLVM's llvm.prefetch: a read, to be kept in every
    level), without waiting for it: no effect on any value. Nothing is read, so not even an
    index outside the array could fault."""
    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]],
                                       wraparound=False, boundscheck=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = builder.module.declare_intrinsic(
            "llvm.prefetch", [i8p], ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]))
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()
    return types.void(arr, idx), codegen


def _fetch(kfar, FY, FX, iy, ix):
    """Ask the caches ahead for what _kf(kfar, FY, FX, iy, ix) will read: in the octant
    (FY None), whose gathers leave the caches; nothing in the folded quarter."""


@overload(_fetch, inline="always")
def _fetch_typed(kfar, FY, FX, iy, ix):
    if isinstance(FY, types.NoneType):
        return lambda kfar, FY, FX, iy, ix: _prefetch(kfar, _octant_index(FX, iy, ix))
    return lambda kfar, FY, FX, iy, ix: None


@njit(cache=True, nogil=True)
def _far_at(kfar, L, psy, psx, pc, q0, q1, yi, xi, FY, FX):
    """sum over pending q in [q0, q1) of pc[q] * Kfar(r_{q,i}), in pending order."""
    s = 0.0
    for q in range(q0, q1):
        s += pc[q] * _kf(kfar, FY, FX, psy[q] - yi + L, psx[q] - xi + L)
    return s


@njit(cache=True, nogil=True)
def _kfar_sum(kfar, L, psy, psx, q0, q1, yj, xj, FY, FX):
    """sum over q in [q0, q1) of Kfar(r_{q,j}): the far kernel of failures since the flush."""
    s = 0.0
    for q in range(q0, q1):
        s += _kf(kfar, FY, FX, psy[q] - yj + L, psx[q] - xj + L)
    return s


@njit(cache=True, nogil=True)
def _watch(i, L, m, cand, cy, cx, cm, pos, k):
    """Make fiber i candidate k, its far field to be filled in by _fill_far. Beside cand[k],
    by the same slot k: the candidate's row cy[k], column cx[k] and margin cm[k] (= m[i],
    kept so while it is a candidate), its far field far[k] and its zs[k], so that the passes
    over the candidates read them in order, not m at random."""
    yi = i // L
    pos[i] = k
    cand[k] = i
    cy[k] = yi
    cx[k] = i - yi * L
    cm[k] = m[i]


@njit(cache=True, nogil=True)
def _offsets4(L, ys, xs, i):
    """L - ys[i + j] and L - xs[i + j] for j = 0 ... 3, unsigned: the offsets that the passes
    of four sums at a time add to a row or column to index FY and FX."""
    return (np.uint64(L - ys[i]), np.uint64(L - ys[i + 1]), np.uint64(L - ys[i + 2]),
            np.uint64(L - ys[i + 3]), np.uint64(L - xs[i]), np.uint64(L - xs[i + 1]),
            np.uint64(L - xs[i + 2]), np.uint64(L - xs[i + 3]))


@njit(cache=True, nogil=True, inline="always")
def _fetch4(kfar, FY, FX, y, x, y0, y1, y2, y3, x0, x1, x2, x3):
    """_fetch for the four candidates of a pass of _add_far, at pending row y, column x."""
    _fetch(kfar, FY, FX, y + y0, x + x0)
    _fetch(kfar, FY, FX, y + y1, x + x1)
    _fetch(kfar, FY, FX, y + y2, x + x2)
    _fetch(kfar, FY, FX, y + y3, x + x3)


@njit(cache=True, nogil=True, inline="always")
def _terms4(kfar, FY, FX, psy, psx, pc, q0, q1, ahead, fetch, sums, off, f, z):
    """The far fields f of four candidates (row and column offsets off, _offsets4) plus the
    terms of pending failures q0 ... q1 - 1, in order, and with ``sums`` their far kernels
    alone added to z (their zs); with ``fetch``, asking the caches for the values ``ahead``
    failures on (_fetch4). ``fetch`` and ``sums`` are constants: each call compiles to a
    plain loop. For _add_far."""
    y0, y1, y2, y3, x0, x1, x2, x3 = off
    f0, f1, f2, f3 = f
    z0, z1, z2, z3 = z
    for q in range(q0, q1):
        if fetch:
            _fetch4(kfar, FY, FX, psy[q + ahead], psx[q + ahead], y0, y1, y2, y3, x0, x1, x2,
                    x3)
        y = psy[q]
        x = psx[q]
        c = pc[q]
        v0 = _kf(kfar, FY, FX, y + y0, x + x0)
        v1 = _kf(kfar, FY, FX, y + y1, x + x1)
        v2 = _kf(kfar, FY, FX, y + y2, x + x2)
        v3 = _kf(kfar, FY, FX, y + y3, x + x3)
        f0 += c * v0
        f1 += c * v1
        f2 += c * v2
        f3 += c * v3
        if sums:
            z0 += v0
            z1 += v1
            z2 += v2
            z3 += v3
    return (f0, f1, f2, f3), (z0, z1, z2, z3)


@njit(cache=True, nogil=True, inline="always")
def _terms1(kfar, FY, FX, psy, psx, pc, q0, q1, ahead, fetch, sums, y, x, f, z):
    """_terms4 for one candidate (offsets y, x)."""
    for q in range(q0, q1):
        if fetch:
            _fetch(kfar, FY, FX, psy[q + ahead] + y, psx[q + ahead] + x)
        v = _kf(kfar, FY, FX, psy[q] + y, psx[q] + x)
        f += pc[q] * v
        if sums:
            z += v
    return f, z


@njit(cache=True, nogil=True)
def _add_far(cy, cx, far, zs, k0, k1, q0, q1, zfrom, kfar, L, psy, psx, pc, FY, FX, ahead=0):
    """Add to candidates k0 ... k1 - 1 the far fields of pending failures q0 ... q1 - 1, and
    to their zs (for their intact sums, should they fail) the far kernel of those since the
    last flush (q >= zfrom). Each candidate takes the failures in pending order: the same
    bits whether it was watched from the first failure or from the last. Four candidates
    per pass over the failures, so that four sums advance at once.

    psy, psx, FY and FX come as unsigned views (_unsigned): every index is then unsigned,
    and numba leaves out the test for a negative one. With the octant (FY None) and
    ``ahead`` > 0 (run_fast: AHEAD above PREFETCH_ABOVE_L, where the table leaves the caches)
    each pass asks the caches for the values it will read ``ahead`` failures on (_fetch), so
    that those misses overlap."""
    qz = max(q0, min(q1, zfrom))
    # failures q < qa ask ahead (none without ``ahead``): each range in two, so that the
    # passes without it are the plain loops
    qa = max(q0, q1 - ahead) if ahead > 0 and FY is None else q0
    q1a = min(qz, qa)
    q2a = max(qz, qa)
    k = k0
    while k + 4 <= k1:
        off = _offsets4(L, cy, cx, k)
        f = (far[k], far[k + 1], far[k + 2], far[k + 3])
        z = (zs[k], zs[k + 1], zs[k + 2], zs[k + 3])
        f, z = _terms4(kfar, FY, FX, psy, psx, pc, q0, q1a, ahead, True, False, off, f, z)
        f, z = _terms4(kfar, FY, FX, psy, psx, pc, q1a, qz, ahead, False, False, off, f, z)
        f, z = _terms4(kfar, FY, FX, psy, psx, pc, qz, q2a, ahead, True, True, off, f, z)
        f, z = _terms4(kfar, FY, FX, psy, psx, pc, q2a, q1, ahead, False, True, off, f, z)
        far[k], far[k + 1], far[k + 2], far[k + 3] = f
        zs[k], zs[k + 1], zs[k + 2], zs[k + 3] = z
        k += 4
    for k in range(k, k1):
        y = np.uint64(L - cy[k])
        x = np.uint64(L - cx[k])
        f, z = far[k], zs[k]
        f, z = _terms1(kfar, FY, FX, psy, psx, pc, q0, q1a, ahead, True, False, y, x, f, z)
        f, z = _terms1(kfar, FY, FX, psy, psx, pc, q1a, qz, ahead, False, False, y, x, f, z)
        f, z = _terms1(kfar, FY, FX, psy, psx, pc, qz, q2a, ahead, True, True, y, x, f, z)
        f, z = _terms1(kfar, FY, FX, psy, psx, pc, q2a, q1, ahead, False, True, y, x, f, z)
        far[k] = f
        zs[k] = z


@njit(cache=True, nogil=True)
def _fill_far(cy, cx, far, zs, k0, k1, kfar, L, psy, psx, pc, P, zfrom, FY, FX, ahead):
    """Watch candidates k0 ... k1 - 1 exactly: their pending far field and zs (_add_far)."""
    for k in range(k0, k1):
        far[k] = 0.0
        zs[k] = 0.0
    if P > 0:
        _add_far(cy, cx, far, zs, k0, k1, 0, P, zfrom, kfar, L, psy, psx, pc, FY, FX, ahead)


@njit(cache=True, nogil=True)
def _remove_candidate(i, cand, cy, cx, cm, far, zs, pos, ncand):
    k = pos[i]
    last = cand[ncand - 1]
    cand[k] = last
    cy[k] = cy[ncand - 1]
    cx[k] = cx[ncand - 1]
    cm[k] = cm[ncand - 1]
    far[k] = far[ncand - 1]
    zs[k] = zs[ncand - 1]
    pos[last] = k
    pos[i] = -1
    return ncand - 1


@njit(cache=True, nogil=True)
def _scan_block(b, G, B, L, m, pos, cand, cy, cx, cm, far, zs, ncand, nbmin, Ub, limit, drive,
                kfar, psy, psx, pc, P, zfrom, FY, FX, ahead):
    """Make a candidate of every intact non-candidate of block b with m_i - Ub <= limit.

    With ``drive``, ``limit`` is the best exact value m_i - far_i found so far: the block's
    smallest margin is made a candidate first (it may lower the limit), then every fiber that
    could still beat the limit. Refreshes the block's minimum over its non-candidates.
    Returns (ncand, limit).
    """
    by = b // G
    bx = b - by * G
    y0, y1 = by * B, min((by + 1) * B, L)
    x0, x1 = bx * B, min((bx + 1) * B, L)
    if drive:
        first = -1
        mfirst = np.inf
        for y in range(y0, y1):
            for x in range(x0, x1):
                i = y * L + x
                if pos[i] < 0 and m[i] < mfirst:
                    mfirst = m[i]
                    first = i
        if first < 0:
            nbmin[b] = np.inf
            return ncand, limit
        _watch(first, L, m, cand, cy, cx, cm, pos, ncand)
        _fill_far(cy, cx, far, zs, ncand, ncand + 1, kfar, L, psy, psx, pc, P, zfrom, FY, FX,
                  ahead)
        ncand += 1
        limit = min(limit, mfirst - far[ncand - 1])
    # every fiber that could beat the limit: with ``drive`` one at a time, as each may lower
    # the limit; else all in one pass over the pending failures
    k0 = ncand
    nb = np.inf
    for y in range(y0, y1):
        for x in range(x0, x1):
            i = y * L + x
            mi = m[i]
            if mi == np.inf or pos[i] >= 0:
                continue
            if mi - Ub <= limit:
                _watch(i, L, m, cand, cy, cx, cm, pos, ncand)
                ncand += 1
                if drive:
                    _fill_far(cy, cx, far, zs, ncand - 1, ncand, kfar, L, psy, psx, pc, P,
                              zfrom, FY, FX, ahead)
                    limit = min(limit, mi - far[ncand - 1])
            elif mi < nb:
                nb = mi
    if not drive:
        _fill_far(cy, cx, far, zs, k0, ncand, kfar, L, psy, psx, pc, P, zfrom, FY, FX, ahead)
    nbmin[b] = nb
    return ncand, limit


@njit(cache=True, nogil=True)
def _group_open(cmin_C, uc, limit, uf_top):
    """Whether a block of the group could hold a fiber with m_i - U_b <= limit. cmin_C is
    at most min of nbmin - Uf over the group, rounded once, and the blocks' test rounds
    nbmin - (Uf + uc) instead: the difference is below 1.5 ulp of the largest of |limit|,
    Uf and uc, so the group is opened within 1e-15 of them."""
    return cmin_C - uc <= limit + 1e-15 * (abs(limit) + uf_top + uc)


@njit(cache=True, nogil=True)
def _scan_group(C, Gc, k, G, B, L, m, pos, cand, cy, cx, cm, far, zs, ncand, nbmin, Uf, Uc, cmin,
                limit, drive, kfar, psy, psx, pc, P, zfrom, FY, FX, ahead):
    """Scan every block of group C whose bound could reach ``limit`` (see _scan_block); with
    ``drive``, the block with the smallest bound first. Sets cmin[C] exactly.
    Returns (ncand, limit)."""
    gy = C // Gc
    gx = C - gy * Gc
    r0, r1 = gy * k, min((gy + 1) * k, G)
    c0, c1 = gx * k, min((gx + 1) * k, G)
    uc = Uc[C]
    if drive:
        first = -1
        lfirst = np.inf
        for by in range(r0, r1):
            for bx in range(c0, c1):
                b = by * G + bx
                v = nbmin[b] - Uf[b]
                if v < lfirst:
                    lfirst = v
                    first = b
        if first >= 0 and nbmin[first] - (Uf[first] + uc) <= limit:
            ncand, limit = _scan_block(first, G, B, L, m, pos, cand, cy, cx, cm, far, zs, ncand,
                                       nbmin, Uf[first] + uc, limit, True, kfar, psy, psx, pc,
                                       P, zfrom, FY, FX, ahead)
    low = np.inf
    for by in range(r0, r1):
        for bx in range(c0, c1):
            b = by * G + bx
            if nbmin[b] - (Uf[b] + uc) <= limit:   # rounded as _scan_block's m_i - Ub
                ncand, limit = _scan_block(b, G, B, L, m, pos, cand, cy, cx, cm, far, zs, ncand,
                                           nbmin, Uf[b] + uc, limit, drive, kfar, psy, psx,
                                           pc, P, zfrom, FY, FX, ahead)
            v = nbmin[b] - Uf[b]
            if v < low:
                low = v
    cmin[C] = low
    return ncand, limit


@njit(cache=True, nogil=True)
def _refresh_all_blocks(G, B, L, m, pos, nbmin, Uf, cmin, group):
    """Every block's minimum margin over its intact non-candidates, and every group's
    smallest nbmin - Uf."""
    cmin[:] = np.inf
    for b in range(G * G):
        by = b // G
        bx = b - by * G
        nb = np.inf
        for y in range(by * B, min((by + 1) * B, L)):
            for x in range(bx * B, min((bx + 1) * B, L)):
                i = y * L + x
                if pos[i] < 0 and m[i] < nb:
                    nb = m[i]
        nbmin[b] = nb
        cmin[group[b]] = min(cmin[group[b]], nb - Uf[b])


@njit(cache=True)  # the object-mode block takes the GIL itself; run_fast releases it
def _flush(cgrid, intact, m, zbase, kf_hat, k_full, work, rbuf, L, psite, P, Uf, Uc, cmin,
           group, cand, ncand, pos, nbmin, G, B, sums):
    with objmode():
        _flush_py(cgrid, intact, m, zbase, kf_hat, L, P > 0, sums, k_full,
                  work if work.size else None, rbuf if rbuf.size else None)
    for q in range(P):
        cgrid[psite[q]] = 0.0
    Uf[:] = 0.0
    Uc[:] = 0.0
    for k in range(ncand):
        pos[cand[k]] = -1
    _refresh_all_blocks(G, B, L, m, pos, nbmin, Uf, cmin, group)


@njit(cache=True, nogil=True)
def _list_intact(intact, L, rowptr, cols):
    """The intact sites row by row: the columns of row y are cols[rowptr[y]:rowptr[y + 1]].
    Fibers only ever break, so the list stays a superset of the intact fibers."""
    n = 0
    for y in range(L):
        rowptr[y] = n
        for x in range(L):
            if intact[y * L + x]:
                cols[n] = x
                n += 1
    rowptr[L] = n
    return n


@njit(cache=True, nogil=True)
def _relist(intact, L, n_intact, rowptr, cols, n_listed):
    """The list of intact sites: built the first time (n_listed < 0), rebuilt once it holds
    more than twice as many as there are (so O(N log N) over a realization).
    Returns (cols, length)."""
    if 0 <= n_listed <= 2 * n_intact:
        return cols, n_listed
    if cols.shape[0] < n_intact:
        cols = np.empty(n_intact, dtype=np.int32)
    return cols, _list_intact(intact, L, rowptr, cols)


@njit(cache=True, nogil=True)
def _intact_sum_listed(ktab, intact, L, yj, xj, rowptr, cols, acc):
    """kernels._intact_sum over the listed sites: bit for bit the same sum, since each term
    goes to the same lane in the same order and a broken fiber's term is +0.0 (a + 0.0 = a
    for the non-negative partial sums here), in O(listed) instead of O(N)."""
    off = L - xj
    L8 = L - L % _LANES
    total = 0.0
    for y in range(L):
        t0 = rowptr[y]
        t1 = rowptr[y + 1]
        if t0 == t1:
            continue
        dy = y - yj
        if dy < 0:
            dy += L
        acc[:] = 0.0
        base = y * L
        for t in range(t0, t1):
            x = cols[t]
            if intact[base + x]:
                if x < L8:
                    acc[x % _LANES] += ktab[dy, off + x]
                else:
                    acc[_LANES] += ktab[dy, off + x]
        total += (((acc[0] + acc[1]) + (acc[2] + acc[3])) +
                  ((acc[4] + acc[5]) + (acc[6] + acc[7]))) + acc[8]
    return total


@njit(cache=True, nogil=True)
def _transfer_listed(ktab, m, L, yj, xj, c, rowptr, cols):
    """kernels._transfer over the listed sites (the others are broken, at +inf either way):
    the same operation on every fiber, so the same bits."""
    off = L - xj
    for y in range(L):
        dy = y - yj
        if dy < 0:
            dy += L
        base = y * L
        for t in range(rowptr[y], rowptr[y + 1]):
            x = cols[t]
            m[base + x] -= c * ktab[dy, off + x]


@njit(cache=True, nogil=True)
def _collect(cand, ncand, cm, far, E, out):
    """The candidates over their threshold (m_i - far_i <= E), in site order."""
    n = 0
    for k in range(ncand):
        if cm[k] - far[k] <= E:
            out[n] = cand[k]
            n += 1
    out[:n] = np.sort(out[:n])
    return n


@njit(cache=True, nogil=True)
def _audit(L, N, th, m, E, F, pos, far, Uf, Uc, group, blk, kfar, psy, psx, pc, P, FY, FX,
           cand, ncand, cm):
    """Assertion mode: every deferred fiber checked exactly. Returns (violations, load error).

    A violation is a non-candidate whose exact pending far field exceeds its block's bound, or
    that is over its threshold, or a candidate whose kept margin is not its margin; the load
    error is |sum of intact loads - F| / F.
    """
    bad = 0
    for k in range(ncand):
        if cm[k] != m[cand[k]]:
            bad += 1
    total = 0.0
    for i in range(N):
        if m[i] == np.inf:
            continue
        if pos[i] >= 0:
            f = far[pos[i]]
        else:
            yi = i // L
            f = _far_at(kfar, L, psy, psx, pc, 0, P, yi, i - yi * L, FY, FX)
            b = blk[i]
            if f > Uf[b] + Uc[group[b]] or m[i] - f <= E:
                bad += 1
        total += th[i] - m[i] + E + f
    err = abs(total - F) / F if F > 0.0 else abs(total)
    return bad, err


@njit(cache=True, nogil=True)
def _endgame_sums(kfold, FY, FX, L, ay, ax, n_alive, fy, fx, n_fail, z):
    """z[a] = the intact sum of failing fiber a at (fy[a], fx[a]): the kernel to every alive
    fiber, added in the alive fibers' (site) order, four failing fibers per pass. ay, ax, FY
    and FX unsigned (_unsigned), as in _add_far."""
    a = 0
    while a + 4 <= n_fail:
        y0, y1, y2, y3, x0, x1, x2, x3 = _offsets4(L, fy, fx, a)
        z0 = 0.0
        z1 = 0.0
        z2 = 0.0
        z3 = 0.0
        for t in range(n_alive):
            y = ay[t]
            x = ax[t]
            z0 += kfold[FY[y + y0] + FX[x + x0]]
            z1 += kfold[FY[y + y1] + FX[x + x1]]
            z2 += kfold[FY[y + y2] + FX[x + x2]]
            z3 += kfold[FY[y + y3] + FX[x + x3]]
        z[a] = z0
        z[a + 1] = z1
        z[a + 2] = z2
        z[a + 3] = z3
        a += 4
    for a in range(a, n_fail):
        yy = np.uint64(L - fy[a])
        xx = np.uint64(L - fx[a])
        s = 0.0
        for t in range(n_alive):
            s += kfold[FY[ay[t] + yy] + FX[ax[t] + xx]]
        z[a] = s


@njit(cache=True, nogil=True)
def _endgame_transfers(kfold, FY, FX, L, ay, ax, ma, n_alive, fy, fx, c, n_fail):
    """ma[t] -= c[a] * K(a, t) for every failing fiber a and alive fiber t, each ma[t] taking
    the failing fibers in their order (as one transfer after the other would), four per
    pass."""
    a = 0
    while a + 4 <= n_fail:
        y0, y1, y2, y3, x0, x1, x2, x3 = _offsets4(L, fy, fx, a)
        c0 = c[a]
        c1 = c[a + 1]
        c2 = c[a + 2]
        c3 = c[a + 3]
        for t in range(n_alive):
            y = ay[t]
            x = ax[t]
            mt = ma[t]
            mt -= c0 * kfold[FY[y + y0] + FX[x + x0]]
            mt -= c1 * kfold[FY[y + y1] + FX[x + x1]]
            mt -= c2 * kfold[FY[y + y2] + FX[x + x2]]
            mt -= c3 * kfold[FY[y + y3] + FX[x + x3]]
            ma[t] = mt
        a += 4
    for a in range(a, n_fail):
        yy = np.uint64(L - fy[a])
        xx = np.uint64(L - fx[a])
        ca = c[a]
        for t in range(n_alive):
            ma[t] -= ca * kfold[FY[ay[t] + yy] + FX[ax[t] + xx]]


@njit(cache=True, nogil=True)
def _endgame(ktab, th, m, intact, L, E, F, failing, loads, n_fail, n_broken, order, sizes,
             lifetimes, stress, start, n_aval, size, steps, check, max_err):
    """Finish the realization by the direct method over the list of intact fibers.

    Entered in the middle of a step (its failures removed, their loads known) once few fibers
    are left, with every far field applied (the loads are th - m + E): from here each failure
    costs O(intact), and the intact sums, tiny for fibers deep in broken regions, are summed
    afresh from the intact fibers. The kernel is read from its folded quarter (the values of
    ktab, in a table 8 times smaller) and the alive fibers' margins from a list of their own
    (ma); every sum and every margin takes the same terms in the same order as plain loops
    over the list, one failing fiber after the other, would. Only the failing fibers'
    margins are written back to m (for their loads): m is stale for the alive ones.
    Returns (n_aval, n_broken, max_err).
    """
    N = L * L
    h = L // 2 + 1
    kfold = np.empty(h * h, dtype=np.float64)   # K at (|dy|, |dx|) folded: ktab's values
    for dy in range(h):
        for dx in range(h):
            kfold[dy * h + dx] = ktab[dy, dx]
    FY, FX = fold_tables(L)
    FY, FX = _unsigned(FY), _unsigned(FX)
    alive = np.flatnonzero(intact)
    n_alive = alive.shape[0]
    ay = _unsigned(alive // L)
    ax = _unsigned(alive % L)
    ma = np.empty(n_alive, dtype=np.float64)
    for t in range(n_alive):
        ma[t] = m[alive[t]]
    pcs = np.empty(n_fail, dtype=np.float64)
    fy = np.empty(n_fail, dtype=np.int64)
    fx = np.empty(n_fail, dtype=np.int64)
    while True:
        for a in range(n_fail):
            fy[a] = failing[a] // L
            fx[a] = failing[a] - fy[a] * L
        _endgame_sums(kfold, FY, FX, L, ay, ax, n_alive, fy, fx, n_fail, pcs)
        for a in range(n_fail):
            pcs[a] = loads[a] / pcs[a]
        _endgame_transfers(kfold, FY, FX, L, ay, ax, ma, n_alive, fy, fx, pcs, n_fail)
        if check:
            total = 0.0
            for t in range(n_alive):
                total += th[alive[t]] - ma[t] + E
            max_err = max(max_err, abs(total - F) / F)
        n_fail = 0
        for t in range(n_alive):
            if ma[t] <= E:
                failing[n_fail] = alive[t]
                n_fail += 1
        if n_fail == 0:
            sizes[n_aval] = size
            lifetimes[n_aval] = steps
            n_aval += 1
            best = np.inf
            for t in range(n_alive):
                best = min(best, ma[t])
            F += (best - E) * n_alive
            E = best
            stress[n_aval] = F / N
            start[n_aval] = n_broken
            for t in range(n_alive):
                if ma[t] <= E:
                    failing[n_fail] = alive[t]
                    n_fail += 1
            size = 0
            steps = 0
        steps += 1
        size += n_fail
        if pcs.shape[0] < n_fail:
            pcs = np.empty(n_fail, dtype=np.float64)
            fy = np.empty(n_fail, dtype=np.int64)
            fx = np.empty(n_fail, dtype=np.int64)
        for t in range(n_alive):          # the failing fibers' margins, for their loads
            if ma[t] <= E:
                m[alive[t]] = ma[t]
        n_broken = remove_failing(failing, n_fail, th, m, E, intact, order, n_broken, loads)
        k = 0
        for t in range(n_alive):
            if intact[alive[t]]:
                alive[k] = alive[t]
                ay[k] = ay[t]
                ax[k] = ax[t]
                ma[k] = ma[t]
                k += 1
        n_alive = k
        if n_alive == 0:
            sizes[n_aval] = size
            lifetimes[n_aval] = steps
            n_aval += 1
            return n_aval, n_broken, max_err


@njit(cache=True, nogil=True)
def uniform_kernel(far_scale, near_w):
    """Whether the kernel is the same at every distance (gamma = 0): nothing far (Kfar >= 0
    sums to 0) and nothing near. :func:`run_fast` then runs :func:`_run_uniform`."""
    return far_scale == 0.0 and not np.any(near_w != 0.0)


@njit(cache=True, nogil=True)
def _run_uniform(th, L, kmin, check, stop_when_certain):
    """:func:`run_fast` for a uniform kernel (gamma = 0, global load sharing): the same
    process in the same arithmetic, bit for bit, without the blocks and candidates.

    Every intact fiber then carries the same load E and keeps its margin m_i = th_i (nothing
    is near or far), so the drive's minimum is the smallest threshold left and a step breaks
    the intact fibers with th_i <= E: the broken fibers are always the weakest, a prefix of
    the thresholds in ascending order (ties by site). Each failing fiber carries
    th_j - m_j + E + 0 = E, its intact sum is kmin * n_intact + 0, and E takes c * kmin once
    per failing fiber, in site order: the values and the order of operations of the general
    path, at O(N log N) in all.
    """
    N = L * L
    check_thresholds(th, L)
    rank = np.argsort(th, kind="mergesort")
    ths = th[rank]
    failing = np.empty(N, dtype=np.int64)
    order, sizes, lifetimes, stress, start = new_records(N)
    th_left = threshold_sum(th) if stop_when_certain else np.zeros(2)
    intact = np.ones(N, dtype=np.uint8) if stop_when_certain else np.ones(0, dtype=np.uint8)
    E = 0.0
    F = 0.0
    k = 0            # ths[:k] are broken
    n_aval = 0
    n_left = 0
    max_err = 0.0
    while k < N:
        best = ths[k]
        F += (best - E) * (N - k)
        E = best
        stress[n_aval] = F / N
        start[n_aval] = k
        size = 0
        steps = 0
        k1 = k
        while k1 < N and ths[k1] <= E:
            k1 += 1
        while k1 > k:
            n_fail = k1 - k
            steps += 1
            size += n_fail
            failing[:n_fail] = np.sort(rank[k:k1])
            order[k:k1] = failing[:n_fail]
            load = E          # th_j - m_j + E + far_j, with m_j = th_j and far_j = 0
            k = k1
            n_intact = N - k
            if n_intact == 0:
                break
            if stop_when_certain:
                for a in range(n_fail):
                    intact[failing[a]] = 0
                left = stop_if_certain(F, th_left, th, failing, n_fail, intact, order, k)
                if left:
                    size += left
                    n_left = left
                    k = N
                    break
            c = load / (kmin * n_intact)     # Z_j: kmin * n_intact + 0 (nothing near)
            for a in range(n_fail):
                E += c * kmin
            if check:
                total = 0.0
                for i in range(n_intact):
                    total += E
                max_err = max(max_err, abs(total - F) / F if F > 0.0 else abs(total))
            while k1 < N and ths[k1] <= E:
                k1 += 1
        sizes[n_aval] = size
        lifetimes[n_aval] = steps
        n_aval += 1
    return trimmed(sizes, lifetimes, stress, order, start, n_aval) + (
        max_err, (0, 0, 0, 0, 0.0, n_left))


@njit(cache=True, nogil=True)
def run_fast(th, L, ktab, kfar, kf_hat, kmin, near_dy, near_dx, near_w, R, B, T, pmax,
             far_scale, check, endgame=ENDGAME, fft_model=-1, listed=LISTED,
             stop_when_certain=False, uniform=True, ahead=-1):
    """Simulate one realization to global failure by the fast method (see the module doc).

    Same returns as :func:`sim.kernels.run_direct`, and a tuple of counters: (flushes,
    intact sums recomputed exactly, transfers made exactly, and with ``check``: deferred
    fibers found over their bound or their threshold, the largest relative error of an
    intact sum; then the fibers left unsimulated by ``stop_when_certain``, as in
    :func:`sim.kernels.run_direct`: the catastrophic avalanche is certain to break them).

    ``check`` also audits, after every drive and step, every deferred fiber exactly
    (O(N * pending)): for tests. ``fft_model`` picks the flush's FFT: -1 by size (one
    complex transform above L = 1025), 0 two real transforms, 1 one complex transform (so
    that tests run it on small lattices). ``listed``:
    from how few intact fibers on (N / listed) the exact sums and transfers run over a list of
    the intact sites (the same bits either way: 1 always, a huge value never).
    ``stop_when_certain``: as in :func:`sim.kernels.run_direct`. ``uniform``: a uniform
    kernel (gamma = 0) runs by :func:`_run_uniform`, the same bits in O(N log N); False runs
    it by the general path (for tests). ``ahead``: how many pending failures ahead the passes
    over the octant ask the caches for their values (:func:`_add_far`): -1 by size (AHEAD
    above L = PREFETCH_ABOVE_L, none below), 0 never; no effect on any value.
    """
    N = L * L
    check_thresholds(th, L)
    if uniform and uniform_kernel(far_scale, near_w):
        return _run_uniform(th, L, kmin, check, stop_when_certain)
    G = (L + B - 1) // B
    k_group, Tc, kbt, D1, dmin, nbr, nnbr = T
    Gc = (G + k_group - 1) // k_group
    GGc = Gc * Gc
    has_far = far_scale > 0.0
    m = th.copy()
    intact = np.ones(N, dtype=np.uint8)
    cgrid = np.zeros(N, dtype=np.float64)
    zbase = np.full(N, far_scale)   # every fiber intact: the full far sum (Kfar(0) = 0)
    psite = np.empty(N, dtype=np.int64)
    psy = np.empty(N, dtype=np.int64)
    psx = np.empty(N, dtype=np.int64)
    pc = np.empty(N, dtype=np.float64)
    cand = np.empty(N, dtype=np.int64)
    pos = np.full(N, -1, dtype=np.int64)
    far = np.zeros(N, dtype=np.float64)   # candidate k: exact pending far field
    zs = np.zeros(N, dtype=np.float64)    # candidate k: sum of Kfar over failures since flush
    zsf = np.zeros(N, dtype=np.float64)   # zs of this step's failures
    cy = np.empty(N, dtype=np.int32)      # the candidates' rows and columns
    cx = np.empty(N, dtype=np.int32)
    cm = np.empty(N, dtype=np.float64)    # the candidates' margins: cm[k] = m[cand[k]]
    kfar, FY, FX = far_layout(kfar, L)    # the table flat, and how _kf reads it
    if ahead < 0:
        ahead = AHEAD if L > PREFETCH_ABOVE_L else 0
    FYu, FXu, psyu, psxu = _unsigned(FY), _unsigned(FX), _unsigned(psy), _unsigned(psx)
    blk = np.empty(N, dtype=np.int64)
    for y in range(L):
        for x in range(L):
            blk[y * L + x] = (y // B) * G + x // B
    group = np.empty(G * G, dtype=np.int64)
    for by in range(G):
        for bx in range(G):
            group[by * G + bx] = (by // k_group) * Gc + bx // k_group
    Uf = np.zeros(G * G, dtype=np.float64)   # the bound of blocks from nearby failures
    Uc = np.zeros(GGc, dtype=np.float64)     # the bound of groups from the other failures
    cmin = np.empty(GGc, dtype=np.float64)   # group C: at most min of nbmin - Uf over it
    nbmin = np.empty(G * G, dtype=np.float64)
    n_local = nnbr.max() ** 2 + GGc          # blocks and groups a failure's bound visits
    wrap = np.empty(L + 2 * R, dtype=np.int64)
    for k in range(L + 2 * R):
        wrap[k] = (k - R) % L
    near_off = near_dy * L + near_dx   # a near site of a fiber R or more from every edge
    failing = np.empty(N, dtype=np.int64)
    loads = np.empty(N, dtype=np.float64)
    order, sizes, lifetimes, stress, start = new_records(N)
    nn = near_w.shape[0]
    one_complex = L > _FFT_LARGE_L if fft_model < 0 else fft_model == 1
    # the sizes above _FFT_LARGE_L flush both maps in one complex transform (_flush_py)
    k_full = full_spectrum(kf_hat, L) if one_complex and has_far else np.empty((0, 0))
    # the arrays of the flush's transforms, one each for the run (_flush_py): the complex
    # transform's with Kfar's whole spectrum (above _FFT_LARGE_L), else the real ones'
    # spectrum and map
    shape = (L, L) if k_full.size else (L, L // 2 + 1) if has_far else (0, 0)
    work = np.empty(shape, dtype=np.complex128)
    rbuf = np.empty((L, L) if has_far and not k_full.size else (0, 0), dtype=np.float64)
    zguard = _zguard(far_scale, L, N)
    work_budget = 8.0 * N * math.log2(N)

    E = 0.0          # uniform load per intact fiber: the drive plus every Kmin share
    F = 0.0
    n_intact = N
    n_broken = 0
    n_aval = 0
    P = 0            # pending failures with known c: psite[:P], pc[:P]
    zfrom = 0        # failures psite[zfrom:] are not in zbase (broken after the last flush)
    ncand = 0
    n_flush = 0
    n_exact = 0
    n_bad = 0
    max_err = 0.0
    max_zerr = 0.0
    n_xfer = 0
    ended = False
    zstale = False   # whether failures happened since zbase was last rebuilt
    uf_top = 0.0     # the largest Uf since the last flush
    rowptr = np.zeros(L + 1, dtype=np.int64)   # a list of (at least) the intact sites,
    cols = np.empty(0, dtype=np.int32)         # for the exact O(N) sums and transfers
    n_listed = -1                              # (built when first needed)
    acc = np.zeros(_LANES + 1, dtype=np.float64)
    kfar_max = kfar.max()
    th_left = threshold_sum(th) if stop_when_certain else np.zeros(2)
    n_left = 0
    _refresh_all_blocks(G, B, L, m, pos, nbmin, Uf, cmin, group)
    while n_intact > 0:
        # ---- the drive: the smallest exact margin, among candidates and watched blocks
        if has_far and P >= pmax:
            _flush(cgrid, intact, m, zbase, kf_hat, k_full, work, rbuf, L, psite, P, Uf, Uc,
                   cmin, group, cand, ncand, pos, nbmin, G, B, zstale)
            zstale = False
            uf_top = 0.0
            zguard = _zguard(far_scale, L, n_intact)
            n_flush += 1
            P = 0
            zfrom = 0
            ncand = 0
        best = np.inf
        for k in range(ncand):
            v = cm[k] - far[k]
            if v < best:
                best = v
        C0 = 0
        lb0 = np.inf
        for C in range(GGc):
            lb = cmin[C] - Uc[C]
            if lb < lb0:
                lb0 = lb
                C0 = C
        if _group_open(cmin[C0], Uc[C0], best, uf_top):
            ncand, best = _scan_group(C0, Gc, k_group, G, B, L, m, pos, cand, cy, cx, cm, far, zs,
                                      ncand, nbmin, Uf, Uc, cmin, best, True, kfar, psyu,
                                      psxu, pc, P, zfrom, FYu, FXu, ahead)
        for C in range(GGc):
            if _group_open(cmin[C], Uc[C], best, uf_top):
                ncand, best = _scan_group(C, Gc, k_group, G, B, L, m, pos, cand, cy, cx, cm,
                                          far, zs, ncand, nbmin, Uf, Uc, cmin, best, True,
                                          kfar, psyu, psxu, pc, P, zfrom, FYu, FXu, ahead)
        F += (best - E) * n_intact
        E = best
        stress[n_aval] = F / N
        start[n_aval] = n_broken
        n_fail = _collect(cand, ncand, cm, far, E, failing)
        if check:
            bad, err = _audit(L, N, th, m, E, F, pos, far, Uf, Uc, group, blk, kfar, psy, psx,
                              pc, P, FY, FX, cand, ncand, cm)
            n_bad += bad
        size = 0
        steps = 0
        while n_fail > 0:
            steps += 1
            size += n_fail
            for a in range(n_fail):
                j = failing[a]
                loads[a] = th[j] - m[j] + E + far[pos[j]]
                zsf[a] = zs[pos[j]]
                m[j] = np.inf
                intact[j] = 0
                ncand = _remove_candidate(j, cand, cy, cx, cm, far, zs, pos, ncand)
                order[n_broken] = j
                n_broken += 1
            n_intact -= n_fail
            zstale = True          # zbase does not know this step's failures
            if n_intact == 0:
                break
            if stop_when_certain:
                left = stop_if_certain(F, th_left, th, failing, n_fail, intact, order, n_broken)
                if left:
                    size += left
                    n_broken += left
                    n_left = left
                    n_intact = 0
                    break
            if has_far and n_intact * endgame <= N:
                if P > 0 or ncand > 0:      # the endgame has no use for zbase
                    _flush(cgrid, intact, m, zbase, kf_hat, k_full, work, rbuf, L, psite, P,
                           Uf, Uc, cmin, group, cand, ncand, pos, nbmin, G, B, False)
                    zguard = _zguard(far_scale, L, n_intact)
                    n_flush += 1
                n_aval, n_broken, max_err = _endgame(
                    ktab, th, m, intact, L, E, F, failing, loads, n_fail, n_broken, order,
                    sizes, lifetimes, stress, start, n_aval, size, steps, check, max_err)
                ended = True
                break
            pre = has_far and P + n_fail - zfrom > pmax
            if pre:
                # too many failures since the intact sums were flushed: flush them first
                _flush(cgrid, intact, m, zbase, kf_hat, k_full, work, rbuf, L, psite, P, Uf,
                       Uc, cmin, group, cand, ncand, pos, nbmin, G, B, zstale)
                zstale = False
                uf_top = 0.0
                zguard = _zguard(far_scale, L, n_intact)
                n_flush += 1
                P = 0
                ncand = 0
                zfrom = n_fail
            # a step too large to carry as pending: flush its far field right after it
            big = has_far and (P + n_fail > pmax or n_fail * (ncand + n_local) > work_budget)
            for a in range(n_fail):
                j = failing[a]
                q = P + a
                psite[q] = j
                psy[q] = j // L
                psx[q] = j - (j // L) * L
            # ---- intact sums, all after the whole step's failures are removed
            for a in range(n_fail):
                j = failing[a]
                yj = psy[P + a]
                xj = psx[P + a]
                zn = 0.0
                inner = R <= yj < L - R and R <= xj < L - R
                for k in range(nn):
                    if inner:
                        t = j + near_off[k]
                    else:
                        t = wrap[yj + near_dy[k] + R] * L + wrap[xj + near_dx[k] + R]
                    if intact[t]:
                        zn += near_w[k]
                z = kmin * n_intact + zn
                if has_far:
                    # the failures since the flush: those of earlier steps were summed while
                    # j was a candidate, this step's are summed here (none after a flush
                    # in this step: zbase already knows them)
                    if pre:
                        z += zbase[j]
                    else:
                        zstep = _kfar_sum(kfar, L, psy, psx, P, P + n_fail, yj, xj, FY, FX)
                        z += zbase[j] - (zsf[a] + zstep)
                    if z < zguard:
                        if n_intact * listed <= N:
                            cols, n_listed = _relist(intact, L, n_intact, rowptr, cols, n_listed)
                            z = _intact_sum_listed(ktab, intact, L, yj, xj, rowptr, cols, acc)
                        else:
                            z = _intact_sum(ktab, intact, L, yj, xj)
                        n_exact += 1
                if check:
                    zx = _intact_sum_compensated(ktab, intact, L, yj, xj)
                    max_zerr = max(max_zerr, abs(z - zx) / zx)
                pc[P + a] = loads[a] / z
            # ---- transfers: uniform and near now, far pending
            refresh = False
            for a in range(n_fail):
                j = failing[a]
                c = pc[P + a]
                yj = psy[P + a]
                xj = psx[P + a]
                if has_far and c * kfar_max > loads[a]:
                    # Z_j is below a single far kernel value (j has almost no intact
                    # neighbour): c_j is so large that the FFT's rounding, relative to
                    # c_j * max Kfar, would swamp the load it moves. Transfer it exactly.
                    if n_intact * listed <= N:
                        cols, n_listed = _relist(intact, L, n_intact, rowptr, cols, n_listed)
                        _transfer_listed(ktab, m, L, yj, xj, c, rowptr, cols)
                    else:
                        _transfer(ktab, m, L, yj, xj, c)
                    c = 0.0
                    pc[P + a] = 0.0      # stays listed: the intact sums still subtract it
                    n_xfer += 1
                    refresh = True
                else:
                    inner = R <= yj < L - R and R <= xj < L - R
                    for k in range(nn):
                        if inner:
                            t = j + near_off[k]
                        else:
                            t = wrap[yj + near_dy[k] + R] * L + wrap[xj + near_dx[k] + R]
                        mt = m[t] - c * near_w[k]
                        m[t] = mt
                        b = blk[t]
                        if pos[t] >= 0:
                            cm[pos[t]] = mt
                        elif mt < nbmin[b]:
                            nbmin[b] = mt
                            if mt - Uf[b] < cmin[group[b]]:
                                cmin[group[b]] = mt - Uf[b]
                    E += c * kmin
                if has_far:
                    cgrid[j] = c
                    if not big:
                        # the bound: block by block over the groups next to j's, group by
                        # group beyond them
                        by = yj // B
                        bx = xj // B
                        gjy = by // k_group
                        gjx = bx // k_group
                        for iy in range(nnbr[gjy]):
                            ry = nbr[gjy, iy]
                            row = dmin[by, ry] * D1
                            for ix in range(nnbr[gjx]):
                                rx = nbr[gjx, ix]
                                b = ry * G + rx
                                u = Uf[b] + c * kbt[row + dmin[bx, rx]]
                                Uf[b] = u
                                uf_top = max(uf_top, u)
                                C = group[b]
                                if nbmin[b] - u < cmin[C]:
                                    cmin[C] = nbmin[b] - u
                        Tj = Tc[gjy * Gc + gjx]
                        for C in range(GGc):      # a loop: no temporary array per failure
                            Uc[C] += c * Tj[C]
            if has_far and not big:
                # the step's far fields to every candidate (pc[q] = 0 for a load transferred
                # exactly, but its kernel still counts in zs: its site is no longer intact)
                _add_far(cy, cx, far, zs, 0, ncand, P, P + n_fail, P, kfar, L, psyu, psxu, pc,
                         FYu, FXu, ahead)
            if has_far:          # without a far field nothing is ever pending
                P += n_fail
            if refresh:
                _refresh_all_blocks(G, B, L, m, pos, nbmin, Uf, cmin, group)
                for k in range(ncand):
                    cm[k] = m[cand[k]]
            if big:
                _flush(cgrid, intact, m, zbase, kf_hat, k_full, work, rbuf, L, psite, P, Uf,
                       Uc, cmin, group, cand, ncand, pos, nbmin, G, B, zstale)
                zstale = False
                uf_top = 0.0
                zguard = _zguard(far_scale, L, n_intact)
                n_flush += 1
                P = 0
                zfrom = 0
                ncand = 0
            # ---- the next step: promote what could be over threshold, then test exactly
            for C in range(GGc):
                if _group_open(cmin[C], Uc[C], E, uf_top):
                    ncand, _ = _scan_group(C, Gc, k_group, G, B, L, m, pos, cand, cy, cx, cm,
                                           far, zs, ncand, nbmin, Uf, Uc, cmin, E, False, kfar,
                                           psyu, psxu, pc, P, zfrom, FYu, FXu, ahead)
            n_fail = _collect(cand, ncand, cm, far, E, failing)
            if check:
                bad, err = _audit(L, N, th, m, E, F, pos, far, Uf, Uc, group, blk, kfar, psy,
                                  psx, pc, P, FY, FX, cand, ncand, cm)
                n_bad += bad
                max_err = max(max_err, err)
        if ended:
            break
        sizes[n_aval] = size
        lifetimes[n_aval] = steps
        n_aval += 1
    return trimmed(sizes, lifetimes, stress, order, start, n_aval) + (
        max_err, (n_flush, n_exact, n_xfer, n_bad, max_zerr, n_left))


# ---------------------------------------------------------------------------- set-up


def default_params(L, gamma):
    """(R, B, pmax) for size L and exponent gamma: near radius, block side, flush interval.

    Tuned at L = 257, 513 and 1025 for gamma from 1 to 9 (bench/README.md): R = 8 is best or
    within noise of the best for every gamma. Blocks of 8 x 8 sites (fewer below L = 100), in
    groups of about sqrt(L / 24) blocks a side (group_side), keep the bound tight near a
    failure; one block size for every L, where one level needed blocks of 0.75 sqrt(L).
    A flush costs O(N log N) and each failure O(pending), so the flush interval grows like
    sqrt(N log N); above L = 257 a shorter one wins (the pending pass leaves the caches).
    gamma = 0 needs neither: its kernel is all uniform.
    """
    N = L * L
    B = min(8, max(2, int(round(0.75 * math.sqrt(L)))))
    if gamma == 0.0:
        return 0, B, N
    R = min(8, (L - 1) // 2)
    pmax = max(16, int((2.0 if L <= 257 else 0.75) * math.sqrt(N * math.log2(N))))
    return R, B, pmax


def fast_tables(L, gamma, R, B, k_group=None, octant_table=None):
    """Everything :func:`run_fast` needs that depends on (L, gamma, R, B) only (and the
    group side, :func:`group_side` unless given). The far kernel's table is its folded
    quarter, h x h with h = L // 2 + 1, or with ``octant_table`` its octant (flat): unless
    given, above L = OCTANT_ABOVE_L. The two give the same results, bit for bit."""
    if not 0 <= 2 * R + 1 <= L:
        raise ValueError(f"near radius R = {R} too large for L = {L} (need 2R + 1 <= L)")
    if B < 1:
        raise ValueError(f"block side B = {B} must be >= 1")
    r = distance_grid(L)
    k = kernel_table(L, gamma)[:, :L]   # the direct method's kernel, value for value
    kmin = float(k[r > 0.0].min())
    far_grid = np.where(r > R, k - kmin, 0.0)
    far_grid[0, 0] = 0.0
    h = L // 2 + 1
    # Kfar(|dy|, |dx|) with the minimum image folded: kfar[fold(dy), fold(dx)], or its octant
    kfar = np.ascontiguousarray(far_grid[:h, :h])
    if octant_table is None:
        octant_table = L > OCTANT_ABOVE_L
    if octant_table:
        kfar = octant(kfar)
    kf_hat = scipy.fft.rfft2(far_grid, workers=1)
    far_scale = float(far_grid.sum())   # the largest far intact sum, every fiber intact

    # near offsets, in a fixed order (row by row)
    dy, dx = np.mgrid[-R:R + 1, -R:R + 1]
    rr = np.sqrt(dy ** 2 + dx ** 2)
    sel = (rr > 0) & (rr <= R)
    near_dy = np.ascontiguousarray(dy[sel].astype(np.int64))
    near_dx = np.ascontiguousarray(dx[sel].astype(np.int64))
    near_w = np.ascontiguousarray(k[dy[sel] % L, dx[sel] % L] - kmin)

    rnext = float(r[r > R].min()) if np.any(r > R) else np.inf
    return kmin, kfar, kf_hat, far_scale, near_dy, near_dx, near_w, _bound_tables(
        L, gamma, kmin, rnext, B, group_side(L, B) if k_group is None else k_group,
        far_scale == 0.0)


def group_side(L, B):
    """Blocks per side of a group: about sqrt(G / 3) for G blocks a side, so that a failure's
    bound update visits about as many blocks near it, (3k)^2, as groups beyond them, (G/k)^2."""
    G = (L + B - 1) // B
    return max(1, int(round(math.sqrt(G / 3.0))))


def _min_distance(parts, L):
    """d[a, b]: the smallest distance on the ring of L sites between a site of part a and
    one of part b, for a partition of 0..L-1 into consecutive parts (a list of ranges)."""
    n = len(parts)
    d = np.empty((n, n), dtype=np.int64)
    for a in range(n):
        ya = np.asarray(parts[a])
        for b in range(n):
            dd = np.abs(ya[:, None] - np.asarray(parts[b])[None, :])
            d[a, b] = np.minimum(dd, L - dd).min()
    return d


def _bound_tables(L, gamma, kmin, rnext, B, k, zero):
    """The two-level bound of a pending far field, for blocks of B x B sites in groups of
    k x k blocks: (k, Tc, kbt, D1, dmin, nbr, nnbr).

    A failure bounds its far field on each block of the 3 x 3 groups around its own by the
    far kernel at the nearest two sites of the two blocks, kbt[dmin_y * D1 + dmin_x], and on
    every other group by the same at the nearest sites of the two groups, Tc. dmin is the
    blocks' smallest distance along an axis; nbr[g, :nnbr[g]] are the block rows (or
    columns) of the groups next to group row g (itself included).
    """
    G = (L + B - 1) // B
    Gc = (G + k - 1) // k
    blocks = [range(a * B, min((a + 1) * B, L)) for a in range(G)]
    groups = [range(a * k * B, min((a + 1) * k * B, L)) for a in range(Gc)]
    dmin = _min_distance(blocks, L)
    dgrp = _min_distance(groups, L)
    ga = np.arange(Gc)
    gd = np.abs(ga[:, None] - ga[None, :])
    near = np.minimum(gd, Gc - gd) <= 1                  # groups next to each other
    nbr = np.zeros((Gc, 3 * k), dtype=np.int64)
    nnbr = np.zeros(Gc, dtype=np.int64)
    for g in range(Gc):
        rows = [a for a in range(G) if near[g, a // k]]
        nnbr[g] = len(rows)
        nbr[g, :len(rows)] = rows
    D1 = int(max(dmin[a, b] for g in range(Gc) for a in range(G) if a // k == g
                 for b in nbr[g, :nnbr[g]])) + 1

    def bound(dy, dx):
        dist = np.sqrt(np.asarray(dy, dtype=np.float64) ** 2 + np.asarray(dx) ** 2)
        v = power(np.maximum(dist, rnext), -float(gamma)) - kmin
        return np.maximum(v, 0.0) * (1.0 + _BOUND_SLACK)

    d = np.arange(D1)
    kbt = np.ascontiguousarray(bound(d[:, None], d[None, :]).reshape(D1 * D1))
    Tc = bound(dgrp[:, None, :, None], dgrp[None, :, None, :])      # [ay, ax, by, bx]
    Tc[near[:, None, :, None] & near[None, :, None, :]] = 0.0        # those go block by block
    Tc = np.ascontiguousarray(Tc.reshape(Gc * Gc, Gc * Gc))
    if zero:
        kbt[:] = 0.0
        Tc[:] = 0.0
    return k, Tc, kbt, D1, dmin, nbr, nnbr

