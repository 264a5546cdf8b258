"""The fast method (sim.fast) against the direct method, the reference and its own bound."""
import math

import ducc0
import numba
import numpy as np
import pytest

import reference
import sim
from sim import fast
from sim import kernels
from sim.kernels import kernel_table, run_direct

GAMMAS = [0.0, 0.5, 1.0, 1.5, 2.2, 3.0, 9.0, 30.0]


def _run_fast(th, L, gamma, R=None, B=None, pmax=None, check=True, endgame=fast.ENDGAME,
              fft_model=-1, k_group=None, listed=fast.LISTED, octant_table=None, ahead=-1):
    R0, B0, p0 = fast.default_params(L, gamma)
    R = (R0 if R is None else R) if gamma > 0 else 0
    B = B0 if B is None else B
    pmax = p0 if pmax is None else pmax
    kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = fast.fast_tables(L, gamma, R, B, k_group,
                                                                      octant_table)
    return fast.run_fast(th, L, kernel_table(L, gamma), kfar, kf_hat, kmin, ndy, ndx, nw, R, B,
                         T, pmax, far_scale, check, endgame, fft_model, listed, ahead=ahead)


def _assert_same_process(f, d):
    """Same avalanches (catastrophic included), same failure order, stresses to 1e-10."""
    np.testing.assert_array_equal(f[0], d[0])
    np.testing.assert_array_equal(f[1], d[1])
    np.testing.assert_allclose(f[2], d[2], rtol=1e-10, atol=0)
    np.testing.assert_array_equal(f[3], d[3])
    np.testing.assert_array_equal(f[4], d[4])


def _assert_audit_clean(f):
    flushes, exact, xfer, bad, zerr = f[6][:5]
    assert bad == 0                          # no deferred fiber over its bound or threshold
    assert zerr <= fast.Z_REL_TARGET         # every intact sum to 1e-12 relative
    assert f[5] < 1e-10                      # load conserved through every step


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("L", [2, 3, 4, 7, 11, 15])
def test_same_as_direct_with_frequent_flushes(L, gamma):
    # Tiny blocks, a short pending list: every path (drive flush, big-step flushes, block
    # promotion, the exact fallback of the intact sum) runs many times per realization.
    for seed in range(3):
        th = sim.weibull_thresholds(L, 2.0, seed=100 * L + seed)
        d = run_direct(kernel_table(L, gamma), th, L, False, False)
        f = _run_fast(th, L, gamma, R=min(2, (L - 1) // 2), B=3, pmax=5)
        _assert_same_process(f, d)
        _assert_audit_clean(f)
        # the end by the direct method over the intact fibers, from half of them on
        f = _run_fast(th, L, gamma, R=min(2, (L - 1) // 2), B=3, pmax=5, endgame=2)
        _assert_same_process(f, d)
        _assert_audit_clean(f)
        if gamma > 0 and L >= 11:
            assert f[6][0] > 0               # flushes happened


@pytest.mark.parametrize("gamma", [1.0, 2.2, 9.0])
@pytest.mark.parametrize("L, B, k_group", [(15, 2, 2), (23, 2, 3), (33, 3, 2), (33, 2, 9),
                                           (34, 3, 4)])
def test_same_as_direct_with_groups_of_blocks(L, B, k_group, gamma):
    """The bound two levels deep: block by block over the groups next to a failure's (here
    3 x 3 groups of k x k blocks, the last ones narrower where k does not divide the
    lattice), group by group beyond. With k = 9 at L = 33 there are two groups a side, so
    that the groups next to one are all of them; the audit checks every deferred fiber's
    exact far field against its bound after every drive and step."""
    for seed in range(2):
        th = sim.weibull_thresholds(L, 2.0, seed=11 * L + seed)
        d = run_direct(kernel_table(L, gamma), th, L, False, False)
        f = _run_fast(th, L, gamma, R=2, B=B, pmax=9, k_group=k_group)
        _assert_same_process(f, d)
        _assert_audit_clean(f)
        assert f[6][0] > 0


@pytest.mark.parametrize("gamma", [0.5, 2.2, 9.0])
@pytest.mark.parametrize("L, B, k_group", [(23, 2, 3), (33, 3, 2), (34, 3, 4), (33, 2, 9)])
def test_the_bound_tables_hold_for_every_pair_of_sites(L, B, k_group, gamma):
    """Kfar between any two sites is at most the bound the tables give their blocks: kbt for
    a block in the groups next to the source's, Tc for any other group, and Tc is zero
    exactly where kbt applies."""
    R = 2
    kmin, kfar, _, _, _, _, _, T = fast.fast_tables(L, gamma, R, B, k_group)
    k, Tc, kbt, D1, dmin, nbr, nnbr = T
    G = (L + B - 1) // B
    Gc = (G + k - 1) // k
    grid = fast.kfar_grid(kfar, L)
    y = np.arange(L)
    blk = y // B
    for src in [(0, 0), (L // 2, L - 1), (B * k, 1), (L - 1, L // 3)]:
        sy, sx = src
        by, bx = blk[sy], blk[sx]
        gy, gx = by // k, bx // k
        kf = grid[((y - sy) % L)[:, None], ((y - sx) % L)[None, :]]
        near_rows, near_cols = set(nbr[gy, :nnbr[gy]]), set(nbr[gx, :nnbr[gx]])
        for ty in range(L):
            for tx in range(L):
                rb, cb = blk[ty], blk[tx]
                tgt = (rb // k) * Gc + cb // k
                coarse = Tc[gy * Gc + gx, tgt]
                if rb in near_rows and cb in near_cols:
                    bound = kbt[dmin[by, rb] * D1 + dmin[bx, cb]]
                    assert coarse == 0.0
                else:
                    bound = coarse
                assert kf[ty, tx] <= bound


@pytest.mark.parametrize("gamma", [1.0, 2.2, 9.0, 30.0])
@pytest.mark.parametrize("L", [11, 33])
def test_the_guard_on_small_lattices_by_both_routes(L, gamma):
    """The FFT's error bound follows the intact fraction of the last flush, so the exact
    fallback of the intact sums comes late in the run: run it here with flushes every few
    failures, by both routes of the flush (above L = 1025 one complex transform), against
    the direct method and the audit (every intact sum to 1e-12 of its compensated exact
    value)."""
    for seed in range(3):
        th = sim.weibull_thresholds(L, 2.0, seed=7 * L + seed)
        d = run_direct(kernel_table(L, gamma), th, L, False, False)
        for model in (0, 1):
            f = _run_fast(th, L, gamma, R=2, B=3, pmax=7, fft_model=model)
            _assert_same_process(f, d)
            _assert_audit_clean(f)
            assert f[6][0] > 0                   # flushes happened
            if L == 33 and gamma >= 9:
                assert f[6][1] > 0               # and the exact fallback ran


def test_a_group_opens_whenever_one_of_its_blocks_would():
    """A group keeps min of nbmin - Uf (rounded once) and its test subtracts Uc; a block's
    test rounds nbmin - (Uf + Uc), as the fibers' test does. Wherever the block's test
    passes, at its very edge, the group's must too, whatever the rounding of the two."""
    rng = np.random.default_rng(0)
    n = rng.uniform(0.1, 2.0, 20000)
    f = n * 10.0 ** rng.uniform(-17, 0, n.size)
    u = n * 10.0 ** rng.uniform(-17, 0, n.size)
    limit = n - (f + u)                      # the block's test passes, just
    for a, b, c, lim in zip(n, f, u, limit):
        assert fast._group_open(a - b, c, lim, b)
    # the case that a test of the group as fl(fl(n - f) - u) <= limit misses
    n1, e = 1.0, np.nextafter(1.0, 0.0)
    assert (n1 - 0.5e-16) - 0.5e-16 > e and n1 - (0.5e-16 + 0.5e-16) <= e
    assert fast._group_open(n1 - 0.5e-16, 0.5e-16, e, 0.5e-16)


@pytest.mark.parametrize("L", [13, 33, 64])
def test_listed_sums_and_transfers_are_the_dense_ones_bit_for_bit(L):
    """The exact intact sum and transfer over a list of the intact sites (built while more
    fibers were intact: the list is a superset) give the very bits of the O(N) ones."""
    rng = np.random.default_rng(L)
    ktab = kernel_table(L, 9.0)
    earlier = rng.random(L * L) < 0.3
    intact = (earlier & (rng.random(L * L) < 0.5)).astype(np.uint8)
    rowptr = np.zeros(L + 1, dtype=np.int64)
    cols = np.empty(L * L, dtype=np.int32)
    n = fast._list_intact(earlier.astype(np.uint8), L, rowptr, cols)
    assert n == earlier.sum() and rowptr[-1] == n
    acc = np.zeros(9)
    for j in rng.choice(L * L, 6, replace=False):
        yj, xj = divmod(int(j), L)
        dense = kernels._intact_sum(ktab, intact, L, yj, xj)
        assert fast._intact_sum_listed(ktab, intact, L, yj, xj, rowptr, cols, acc) == dense
        m = np.where(intact == 1, rng.random(L * L), np.inf)
        a, b = m.copy(), m.copy()
        kernels._transfer(ktab, a, L, yj, xj, 1e7)
        fast._transfer_listed(ktab, b, L, yj, xj, 1e7, rowptr, cols)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("gamma", [0.5, 2.2, 9.0])
@pytest.mark.parametrize("L", [5, 16, 17, 34])
def test_both_layouts_of_the_far_table_hold_the_far_kernel_of_every_offset(L, gamma):
    """The far table, as its folded quarter and as its octant, read by _kf compiled (signed
    and unsigned indices) and in Python, and expanded by kfar_grid, is the direct method's
    kernel less Kmin beyond R and zero within it, value for value, at every offset on the
    torus (even L and odd). The octant holds h (h + 1) / 2 values: half the quarter, and half
    its diagonal. A table of the wrong size is refused."""
    R, B = 2, 3
    h = L // 2 + 1
    r = kernels.distance_grid(L)
    dy, dx = np.mgrid[-L:L, -L:L]
    iy, ix = (dy + L).ravel(), (dx + L).ravel()
    shapes = {False: (h, h), True: (h * (h + 1) // 2,)}
    for octant_table, shape in shapes.items():
        kmin, kfar = fast.fast_tables(L, gamma, R, B, octant_table=octant_table)[:2]
        assert kfar.shape == shape
        want = np.where(r > R, kernels.kernel_table(L, gamma)[:, :L] - kmin, 0.0)
        np.testing.assert_array_equal(fast.kfar_grid(kfar, L), want)
        want = want[dy.ravel() % L, dx.ravel() % L]
        np.testing.assert_array_equal(_kf_many(kfar, L, iy, ix, False), want)
        np.testing.assert_array_equal(_kf_many(kfar, L, iy.view(np.uint64), ix.view(np.uint64),
                                               True), want)
        table, FY, FX = fast.far_layout(kfar, L)
        assert (FY is None) == octant_table
        assert [fast._kf(table, FY, FX, a, b) for a, b in zip(iy[::7], ix[::7])] == \
            list(want[::7])
    flat_quarter = fast.fast_tables(L, gamma, R, B, octant_table=False)[1].reshape(h * h)
    for wrong in (flat_quarter, np.zeros((h + 1, h))):      # as before 2026-12-17; a wrong L
        for layout_of in (fast.far_layout, _far_layout_compiled):
            with pytest.raises(ValueError, match="h = L // 2 \\+ 1"):
                layout_of(wrong, L)


def test_the_far_table_is_an_octant_above_octant_above_l_only():
    """The layout by size (fast_tables without octant_table), and the octant of a table that
    is not symmetric refused."""
    assert fast.fast_tables(fast.OCTANT_ABOVE_L, 1.0, 2, 8)[1].ndim == 2
    assert fast.fast_tables(fast.OCTANT_ABOVE_L + 2, 1.0, 2, 8)[1].ndim == 1
    with pytest.raises(ValueError, match="not symmetric"):
        fast.octant(np.arange(9.0).reshape(3, 3))


@numba.njit
def _far_layout_compiled(kfar, L):
    return fast.far_layout(kfar, L)[0].size


def _kf_many(kfar, L, iy, ix, unsigned):
    table, FY, FX = fast.far_layout(kfar, L)
    if unsigned:
        return _kf_at(table, fast._unsigned(FY), fast._unsigned(FX), iy, ix)
    return _kf_at(table, FY, FX, iy, ix)


@numba.njit
def _kf_at(table, FY, FX, iy, ix):
    out = np.empty(iy.size)
    for i in range(iy.size):
        out[i] = fast._kf(table, FY, FX, iy[i], ix[i])
    return out


@pytest.mark.parametrize("gamma", [1.0, 2.2, 9.0, 30.0])
@pytest.mark.parametrize("L", [9, 16, 33])
def test_the_octant_gives_the_quarters_results_bit_for_bit(L, gamma):
    """A whole run with the far table as its octant (as above L = OCTANT_ABOVE_L) is the run
    with its folded quarter, bit for bit: every record, every counter and the audit of the
    assertion mode, with flushes every few failures, by both FFT routes (and the same as the
    direct method's process); so is the octant's run that asks the caches ahead for its
    values (as above L = PREFETCH_ABOVE_L), every few pending failures or one."""
    th = sim.weibull_thresholds(L, 2.0, seed=L + int(gamma))
    R, B, _ = fast.default_params(L, gamma)
    R = min(R, 2)
    for fft_model in (0, 1):
        out = [_run_fast(th, L, gamma, R=R, pmax=7, fft_model=fft_model, octant_table=o,
                         ahead=ahead) for o, ahead in ((False, -1), (True, 0), (True, 1),
                                                       (True, 3))]
        for other in out[1:]:
            for a, b in zip(out[0][:5], other[:5]):
                np.testing.assert_array_equal(a, b)
            assert out[0][5:] == other[5:]
            _assert_audit_clean(other)
        assert out[1][6][0] > 0                                  # it flushed
    _assert_same_process(out[1], run_direct(kernel_table(L, gamma), th, L, False, False))


@pytest.mark.parametrize("octant_table", [False, True])
@pytest.mark.parametrize("L", [17, 32])
def test_the_far_fields_of_candidates_four_at_a_time_are_one_at_a_time_bit_for_bit(
        L, octant_table):
    """_add_far (four candidates per pass) against each candidate's sums taken one failure at
    a time in pending order, for every count of candidates (the remainder path) and with the
    failures since the flush (zfrom) below, inside and above the range added; with the far
    table in either layout (the reference reads the whole grid), and asking the caches for
    the octant's values a few failures ahead or not (``ahead``: no effect on any value)."""
    rng = np.random.default_rng(L)
    R, B, _ = fast.default_params(L, 2.2)
    kfar = fast.fast_tables(L, 2.2, R, B, octant_table=octant_table)[1]
    grid = fast.kfar_grid(kfar, L)
    table, FY, FX = fast.far_layout(kfar, L)
    P = 2 * fast.AHEAD + 16
    psy, psx = rng.integers(0, L, P), rng.integers(0, L, P)
    pc = rng.random(P) * 10.0 ** rng.integers(-3, 4, P)
    pc[5] = 0.0                                 # a load transferred exactly
    unsigned = psy.astype(np.uint64), psx.astype(np.uint64)
    for n in range(10):
        cy = rng.integers(0, L, n).astype(np.int32)
        cx = rng.integers(0, L, n).astype(np.int32)
        for q0, q1, zfrom in [(0, P, 0), (0, P, 17), (3, 30, 31), (12, 25, 5), (0, 0, 0),
                              (1, P - 1, P // 2)]:
            far0, zs0 = rng.random(n), rng.random(n)
            for ahead in (0, 1, 7, fast.AHEAD):
                far, zs = far0.copy(), zs0.copy()
                k0 = min(2, n)                      # the slots before k0 are left alone
                fast._add_far(cy, cx, far, zs, k0, n, q0, q1, zfrom, table, L, *unsigned, pc,
                              fast._unsigned(FY), fast._unsigned(FX), ahead)
                assert (np.array_equal(far[:k0], far0[:k0])
                        and np.array_equal(zs[:k0], zs0[:k0]))
                for k in range(k0, n):
                    f, z = far0[k], zs0[k]
                    for q in range(q0, q1):
                        v = grid[(psy[q] - cy[k]) % L, (psx[q] - cx[k]) % L]
                        f += pc[q] * v
                        if q >= zfrom:
                            z += v
                    assert far[k] == f and zs[k] == z


def test_the_octant_s_passes_ask_the_caches_ahead_and_the_quarter_s_do_not():
    """_add_far compiled afresh (its cached code keeps no LLVM IR): with the octant (FY None)
    it emits LLVM's prefetch, the ``ahead`` that the tests above vary; with the folded
    quarter it emits none, its loops being the plain ones."""
    L = 17
    R, B, _ = fast.default_params(L, 2.2)
    quarter = fast.fast_tables(L, 2.2, R, B, octant_table=False)[1]
    P, n = 40, 6
    rng = np.random.default_rng(1)
    psy, psx = (rng.integers(0, L, P).astype(np.uint64) for _ in range(2))
    pc = rng.random(P)
    cy, cx = (rng.integers(0, L, n).astype(np.int32) for _ in range(2))
    add_far = numba.njit(fast._add_far.py_func)
    for table, octant in ((quarter, False), (fast.octant(quarter), True)):
        kfar, FY, FX = fast.far_layout(table, L)
        far, zs = np.zeros(n), np.zeros(n)
        add_far(cy, cx, far, zs, 0, n, 0, P, 10, kfar, L, psy, psx, pc, fast._unsigned(FY),
                fast._unsigned(FX), fast.AHEAD)
        (ir,) = [text for sig, text in add_far.inspect_llvm().items()
                 if isinstance(sig[14], numba.types.NoneType) == octant]
        assert ("llvm.prefetch" in ir) == octant


@pytest.mark.parametrize("L", [16, 17])
def test_the_endgame_sums_and_transfers_are_the_plain_loops_bit_for_bit(L):
    """The endgame reads the kernel from its folded quarter and takes four failing fibers per
    pass: the same bits as plain loops over ktab, one failing fiber after the other, for
    every count of failing fibers (the remainder path)."""
    rng = np.random.default_rng(L)
    ktab = kernel_table(L, 2.2)
    h = L // 2 + 1
    kfold = np.ascontiguousarray(ktab[:h, :h]).reshape(h * h)
    FY, FX = fast.fold_tables(L)
    alive = np.flatnonzero(rng.random(L * L) < 0.4)
    ay, ax = alive // L, alive % L
    FYu, FXu, ayu, axu = (a.astype(np.uint64) for a in (FY, FX, ay, ax))
    for n in range(10):
        failing = rng.choice(L * L, n, replace=False)
        fy, fx = failing // L, failing % L
        z = np.empty(n)
        fast._endgame_sums(kfold, FYu, FXu, L, ayu, axu, alive.size, fy, fx, n, z)
        c = rng.random(n) * 10.0 ** rng.integers(-3, 4, n)
        ma0 = rng.random(alive.size)
        ma = ma0.copy()
        fast._endgame_transfers(kfold, FYu, FXu, L, ayu, axu, ma, alive.size, fy, fx, c, n)
        ref = ma0.copy()
        for a in range(n):
            s = 0.0
            for t in range(alive.size):
                s += ktab[(ay[t] - fy[a]) % L, L - fx[a] + ax[t]]
            assert z[a] == s
            for t in range(alive.size):
                ref[t] -= c[a] * ktab[(ay[t] - fy[a]) % L, L - fx[a] + ax[t]]
        np.testing.assert_array_equal(ma, ref)


@pytest.mark.parametrize("L, gamma", [(33, 9.0), (45, 9.0), (45, 30.0)])
def test_the_listed_path_changes_no_bit(L, gamma):
    """Failures deep inside broken regions: the exact sums and transfers over the list of
    intact sites (listed=1: always) or over the whole lattice (never) give the same bits."""
    th = sim.weibull_thresholds(L, 2.0, seed=3)
    a = _run_fast(th, L, gamma, R=2, B=3, pmax=9, check=False, listed=1)
    b = _run_fast(th, L, gamma, R=2, B=3, pmax=9, check=False, listed=10 ** 9)
    for x, y in zip(a[:5], b[:5]):
        np.testing.assert_array_equal(x, y)
    assert a[6][:3] == b[6][:3]
    assert a[6][1] > 0 and a[6][2] > 0       # exact sums and transfers ran


@pytest.mark.parametrize("L", [17, 32, 33])
def test_one_complex_flush_is_the_two_real_ones(L):
    """The large sizes' flush (given Kfar's whole spectrum: one complex transform of the
    pending loads and the intact map, by ducc0) against the two real ones (as at
    L <= 1025): the same convolutions to the FFT's rounding, whatever the loads' scale. Where
    only one of the two is due, the loads are all zero, or one load stands far above the
    others (its rounding would swamp the intact sums), each route gives the very bits of the
    real convolution (convolve_far, ducc0's), and both agree with the exact sums within the
    guard's bound."""
    N = L * L
    rng = np.random.default_rng(L)
    kmin, kfar, kf_hat, far_scale, *_ = fast.fast_tables(L, 2.2, 2, 3)
    k_full = fast.full_spectrum(kf_hat, L)
    grid = fast.kfar_grid(kfar, L)
    np.testing.assert_allclose(k_full, np.fft.fft2(grid).real, rtol=0, atol=1e-14 * far_scale)
    np.testing.assert_array_equal(k_full[:, 1:], k_full[:, :0:-1])      # Kfar is even
    dense = [np.roll(grid, (y, x), (0, 1)).reshape(N) for y in range(L) for x in range(L)]
    routes = (("complex", k_full), ("real", np.empty((0, 0))))

    def exact(v):                                        # the sums at every site, rounded once
        return np.array([math.fsum(row * v) for row in dense])

    def real_pair(v):                                    # the real convolution, either route
        return fast.convolve_far(v.reshape(L, L), kf_hat, L).reshape(N)

    probe = rng.random((L, L))                           # the real convolution is ducc0's
    probe_hat = ducc0.fft.r2c(probe, axes=(0, 1), forward=True, nthreads=1) * kf_hat
    np.testing.assert_array_equal(fast.convolve_far(probe, kf_hat, L), ducc0.fft.c2r(
        probe_hat, axes=(0, 1), forward=False, lastsize=L, inorm=2, nthreads=1))

    for scale in (1e-9, 1.0, 1e6):
        intact = (rng.random(N) > 0.4).astype(np.uint8)
        imap = intact.astype(np.float64)
        cgrid = np.where(intact == 0, scale * rng.random(N), 0.0)
        bound = fast._FFT_REL_ERR * math.sqrt(intact.mean()) * far_scale
        exact_far = exact(cgrid)
        exact_z = exact(imap)
        out = {}
        for route, kf in routes:
            for margins, sums in ((True, True), (True, False), (False, True)):
                m, zbase = np.zeros(N), np.full(N, -1.0)
                fast._flush_py(cgrid, intact, m, zbase, kf_hat, L, margins, sums, kf)
                out[route, margins, sums] = m, zbase
            # one due: that convolution alone, by convolve_far, the very same bits
            m, zbase = out[route, True, False]
            np.testing.assert_array_equal(m, -real_pair(cgrid))
            np.testing.assert_array_equal(zbase, np.full(N, -1.0))
            m, zbase = out[route, False, True]
            np.testing.assert_array_equal(m, np.zeros(N))
            np.testing.assert_array_equal(zbase, real_pair(imap))
            assert np.abs(zbase - exact_z).max() <= bound
            assert np.abs(real_pair(cgrid) - exact_far).max() <= (
                1e-14 * np.abs(exact_far).max())
        m, zbase = out["complex", True, True]
        mr, zr = out["real", True, True]
        assert not np.array_equal(zbase, zr)          # the complex route did run
        work = np.full((L, L), np.nan, dtype=np.complex128)   # run_fast's kept array: what
        for _ in range(2):                                     # it held before does not count
            mw, zw = np.zeros(N), np.full(N, -1.0)
            fast._flush_py(cgrid, intact, mw, zw, kf_hat, L, True, True, k_full, work)
            np.testing.assert_array_equal(mw, m)
            np.testing.assert_array_equal(zw, zbase)
        assert not np.isnan(work).any()                        # and it held the transform
        assert not np.array_equal(zbase, real_pair(imap))
        assert np.abs(m + exact_far).max() <= 1e-14 * np.abs(exact_far).max()
        assert np.abs(zbase - exact_z).max() <= bound
        assert np.abs(zr - exact_z).max() <= bound
        one = cgrid.copy()
        one[np.flatnonzero(intact == 0)[0]] = 1e3 * scale     # one load far above the rest
        for route, kf in routes:                                # falls back to two real ones
            m, zbase = np.zeros(N), np.full(N, -1.0)
            fast._flush_py(one, intact, m, zbase, kf_hat, L, True, True, kf)
            np.testing.assert_array_equal(m, -real_pair(one))
            np.testing.assert_array_equal(zbase, real_pair(imap))
    zero, m0 = np.zeros(N), rng.random(N)
    for route, kf in routes:
        m, zbase = m0.copy(), np.full(N, -1.0)
        fast._flush_py(zero, intact, m, zbase, kf_hat, L, True, True, kf)
        np.testing.assert_array_equal(m, m0 - real_pair(zero))
        np.testing.assert_array_equal(zbase, real_pair(intact.astype(np.float64)))


@pytest.mark.parametrize("L", list(range(2, 18)) + [32, 64, 65, 89, 97, 128, 129, 191, 257])
def test_the_real_convolution_in_kept_arrays_is_the_fresh_one(L):
    """convolve_far given the flush's kept arrays (its spectrum's and its map's) gives the
    very bits it gives in arrays of its own, whatever they held: odd and even sizes, and
    primes (89, 97, 191 and 257 among them). A wrong shape is refused, not written past."""
    rng = np.random.default_rng(L)
    h = L // 2 + 1
    kf_hat = rng.standard_normal((L, h)) + 1j * rng.standard_normal((L, h))
    a = rng.random((L, L))
    a0 = a.copy()
    fresh = fast.convolve_far(a, kf_hat, L)
    for fill in (np.nan, 0.0):
        spec = np.full((L, h), fill, dtype=np.complex128)
        out = np.full((L, L), fill)
        assert fast.convolve_far(a, kf_hat, L, spec, out) is out
        np.testing.assert_array_equal(out, fresh)
        np.testing.assert_array_equal(a, a0)                 # the map is left as it was
    with pytest.raises(Exception, match="mismatch"):
        fast.convolve_far(a, kf_hat, L, np.empty((L, h + 1), dtype=np.complex128), out)
    with pytest.raises(Exception, match="mismatch"):
        fast.convolve_far(a, kf_hat, L, spec, np.empty((L + 1, L)))


@pytest.mark.parametrize("L", [17, 32, 65])
def test_the_small_sizes_flush_in_kept_arrays(L):
    """Up to L = 1025 the flush runs its real transforms in run_fast's kept arrays (the
    spectrum's and the map's): the same margins and intact sums, bit for bit, as with arrays
    of their own, whichever of the two convolutions is due."""
    N = L * L
    rng = np.random.default_rng(L)
    kmin, kfar, kf_hat, far_scale, *_ = fast.fast_tables(L, 2.2, 2, 3)
    none = np.empty((0, 0))
    intact = (rng.random(N) > 0.4).astype(np.uint8)
    cgrid = np.where(intact == 0, rng.random(N), 0.0)
    m0 = np.where(intact == 1, rng.random(N), np.inf)
    for margins, sums in ((True, True), (True, False), (False, True)):
        m, zbase = m0.copy(), np.full(N, -1.0)
        fast._flush_py(cgrid, intact, m, zbase, kf_hat, L, margins, sums, none)
        assert margins == (not np.array_equal(m, m0)) and sums == (zbase[0] != -1.0)
        for _ in range(2):                                   # what they held does not count
            work = np.full((L, L // 2 + 1), np.nan, dtype=np.complex128)
            rbuf = np.full((L, L), np.nan)
            mk, zk = m0.copy(), np.full(N, -1.0)
            fast._flush_py(cgrid, intact, mk, zk, kf_hat, L, margins, sums, none, work, rbuf)
            np.testing.assert_array_equal(mk, m)
            np.testing.assert_array_equal(zk, zbase)
            assert not np.isnan(work).any() and not np.isnan(rbuf).any()   # they were used


def test_run_fast_gives_the_flush_its_kept_arrays(monkeypatch):
    """run_fast keeps the real transforms' arrays for the run: without Kfar's whole spectrum
    (fft_model=0, the route up to L = 1025) every convolution of every flush runs in them,
    none in arrays of its own; with it (fft_model=1) none runs in them."""
    calls = {"kept": 0, "fresh": 0}
    convolve = fast.convolve_far

    def counted(a, kf_hat, L, spec=None, out=None):
        calls["fresh" if spec is None or out is None else "kept"] += 1
        return convolve(a, kf_hat, L, spec, out)

    monkeypatch.setattr(fast, "convolve_far", counted)
    L = 33
    th = sim.weibull_thresholds(L, 2.0, seed=5)
    two = _run_fast(th, L, 2.2, R=2, B=3, pmax=7, fft_model=0, check=False)
    assert calls["kept"] >= two[6][0] > 0 and calls["fresh"] == 0
    calls["kept"] = 0
    one = _run_fast(th, L, 2.2, R=2, B=3, pmax=7, fft_model=1, check=False)
    assert one[6][0] > 0 and calls["kept"] == 0


def test_the_large_sizes_flush_by_one_complex_transform():
    """fft_model=1 (the sizes above L = 1025) takes the complex route in run_fast: where
    no intact sum is recomputed exactly, the route is all that differs from fft_model=0,
    and it shows in the last bits of the stresses, not in the process."""
    L, gamma = 33, 2.2
    th = sim.weibull_thresholds(L, 2.0, seed=5)
    one = _run_fast(th, L, gamma, R=2, B=3, pmax=7, fft_model=1)
    two = _run_fast(th, L, gamma, R=2, B=3, pmax=7, fft_model=0)
    assert one[6][1] == two[6][1] == 0 and one[6][0] == two[6][0] > 0
    _assert_same_process(one, two)
    assert not np.array_equal(one[2], two[2])
    # and at L <= 1025 the default (fft_model=-1) is the two real transforms, bit for bit
    default = _run_fast(th, L, gamma, R=2, B=3, pmax=7)
    for a, b in zip(default[:5], two[:5]):
        np.testing.assert_array_equal(a, b)


def test_the_guard_follows_the_intact_fraction():
    g = fast._zguard
    assert fast._FFT_REL_ERR == 6e-15
    assert g(10.0, 33, 33 * 33) == pytest.approx(10.0 * 6e-15 / 1e-12)
    assert g(10.0, 33, 33 * 33 // 4) == pytest.approx(g(10.0, 33, 33 * 33) / 2, rel=1e-3)
    assert g(10.0, 33, 0) == 0.0


@pytest.mark.parametrize("gamma", [0.0, 1.0, 2.2, 3.0, 9.0])
@pytest.mark.parametrize("L", [33, 89])
def test_same_as_direct_default_parameters(L, gamma):
    # L = 89 is prime: the flush's transforms are of a prime length along both axes, as
    # 683 is a factor of L = 2049 (67, here before, took no Bluestein transform in
    # pocketfft, which served then).
    for seed in range(2):
        th = sim.weibull_thresholds(L, 2.0, seed=seed)
        d = run_direct(kernel_table(L, gamma), th, L, False, False)
        f = _run_fast(th, L, gamma, check=seed == 0)
        _assert_same_process(f, d)
        if seed == 0:
            _assert_audit_clean(f)


@pytest.mark.parametrize("gamma", [0.0, 2.2, 9.0])
def test_matches_reference(gamma):
    for L in (5, 8, 15):
        th = sim.weibull_thresholds(L, 2.0, seed=L)
        real = sim.simulate(L, gamma, thresholds=th, method="fast", check=True)
        ref = reference.simulate(th, L, gamma)
        assert real.method == "fast"
        np.testing.assert_array_equal(real.avalanche_sizes, ref["sizes"][:-1])
        np.testing.assert_array_equal(real.avalanche_lifetimes, ref["lifetimes"][:-1])
        assert real.sigma_c == pytest.approx(ref["stress"][-1], rel=1e-10, abs=0)
        np.testing.assert_array_equal(real.broken, ref["broken"])


@pytest.mark.parametrize("L", [65, 129])
def test_gls_exact_formula(L):
    th = sim.weibull_thresholds(L, 2.0, seed=4)
    real = sim.simulate(L, 0.0, thresholds=th, method="fast")
    assert real.sigma_c == pytest.approx(reference.gls_sigma_c(th), rel=1e-10, abs=0)


@pytest.mark.parametrize("gamma", [9.0, 30.0])
def test_large_gamma_against_compensated_direct(gamma):
    """Where intact sums are tiny: the guard must recompute them exactly."""
    L = 97
    th = sim.weibull_thresholds(L, 2.0, seed=1)
    table = kernel_table(L, gamma)
    exact = run_direct(table, th, L, False, True)
    f = _run_fast(th, L, gamma, check=False)
    _assert_same_process(f, exact)
    assert 0.1 < f[2][-1] < 0.5


def test_ties_fail_in_the_same_step():
    L = 6
    th = np.full(L * L, 0.75)
    real = sim.simulate(L, 1.0, thresholds=th, method="fast")
    assert real.sigma_c == 0.75 and real.n_avalanches == 0
    assert real.final_avalanche_size == L * L


def test_method_choice():
    assert sim.resolve_method(17, 2.2) == "direct"
    assert sim.resolve_method(sim.limits.AUTO_MIN_L, 2.2) == "fast"
    assert sim.resolve_method(17, 2.2, "fast") == "fast"
    assert sim.simulate(9, 2.2, seed=1).method == "direct"
    with pytest.raises(ValueError, match="method must be one of"):
        sim.simulate(9, 2.2, seed=1, method="fft")


def test_fast_is_reproducible_bit_for_bit():
    a = sim.simulate(33, 2.2, seed=5, method="fast")
    b = sim.simulate(33, 2.2, seed=5, method="fast")
    assert a.sigma_c == b.sigma_c
    np.testing.assert_array_equal(a.avalanche_stress, b.avalanche_stress)
    np.testing.assert_array_equal(a.broken, b.broken)


@pytest.mark.parametrize("L", [2, 3, 8, 17, 65])
def test_the_uniform_path_is_the_general_one_bit_for_bit(L):
    """gamma = 0 runs by its own O(N log N) path (_run_uniform): the same sizes, lifetimes,
    stresses, failure order and start of every avalanche, bit for bit, as the general path
    of blocks and candidates, with and without ties, the check mode and the certain stop."""
    R, B, pmax = fast.default_params(L, 0.0)
    kmin, kfar, kf_hat, far_scale, ndy, ndx, nw, T = fast.fast_tables(L, 0.0, R, B)
    table = kernel_table(L, 0.0)

    def run(th, check, stop, uniform):
        if uniform:
            return fast._run_uniform(th, L, kmin, check, stop)
        return fast.run_fast(th, L, table, kfar, kf_hat, kmin, ndy, ndx, nw, R, B, T, pmax,
                             far_scale, check, stop_when_certain=stop, uniform=False)

    assert fast.uniform_kernel(far_scale, nw)          # run_fast takes the path at gamma = 0
    for gamma in (1e-3, 1.0, 9.0):                     # and nowhere else
        R1, B1, _ = fast.default_params(L, gamma)
        tables = fast.fast_tables(L, gamma, R1, B1)
        assert not fast.uniform_kernel(tables[3], tables[6])
    for seed in range(3):
        for dist in ("weibull", "uniform"):
            th = sim.draw_thresholds(L, seed, sim.Disorder(dist, 2.0, 1.0, 0.0, 1.0))
            for t in (th, np.round(th, 1)):                 # rounded: many ties
                for check in (False, True):
                    for stop in (False, True):
                        a, b = run(t, check, stop, True), run(t, check, stop, False)
                        for x, y in zip(a[:5], b[:5]):
                            np.testing.assert_array_equal(x, y)
                        assert a[5] == b[5] and a[6] == b[6]
                        if not stop:
                            assert len(a[0]) > 1 or L <= 3     # more than one avalanche


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1e-300, 2e100])
def test_the_kernels_refuse_a_threshold_they_cannot_run(bad):
    """run_direct, run_fast and gamma = 0's own path refuse a threshold that is not finite,
    below 0 or above THRESHOLD_MAX, and thresholds not one per site. sim.simulate checks
    first; this is for their direct callers: a NaN made both methods write past their
    arrays (heap corruption or a segfault; the direct method first reported avalanches of
    2684 fibers in all at L = 17, N = 289)."""
    L = 11
    good = sim.weibull_thresholds(L, 2.0, seed=3)
    th = good.copy()
    th[57] = bad
    for gamma in (0.0, 2.2):
        with pytest.raises(ValueError, match="finite, >= 0 and <= THRESHOLD_MAX"):
            run_direct(kernel_table(L, gamma), th, L, False, False)
        with pytest.raises(ValueError, match="finite, >= 0 and <= THRESHOLD_MAX"):
            _run_fast(th, L, gamma)
    with pytest.raises(ValueError, match="finite, >= 0 and <= THRESHOLD_MAX"):
        fast._run_uniform(th, L, 1.0 / (L * L - 1), False, False)
    for gamma in (0.0, 2.2):
        with pytest.raises(ValueError, match="one value per site"):
            run_direct(kernel_table(L, gamma), good[:-1], L, False, False)
        with pytest.raises(ValueError, match="one value per site"):
            _run_fast(good[:-1], L, gamma)
    # the bounds themselves are fine
    edge = good.copy()
    edge[[3, 4]] = 0.0, sim.disorder.THRESHOLD_MAX
    for gamma in (0.0, 2.2):
        d = run_direct(kernel_table(L, gamma), edge, L, False, False)
        _assert_same_process(_run_fast(edge, L, gamma), d)
