"""The campaign file: HDF5 layout, result rows, checksums (see docs/FORMAT.md).

Every task owns fixed rows, chosen when the task is added to the file: row ``row`` of
``/tasks`` and row ``lrow`` of the datasets of its group ``/L{L}``. Every dataset is chunked one
task row per chunk and allocated in full when created or resized, so writing a result only
writes raw data into space that already exists: no metadata changes after the layout is
flushed, which keeps the file readable after a kill at any moment, and lets parallel workers
write their own rows independently.
"""
from __future__ import annotations

import hashlib
import math
import os

import h5py
import numpy as np
from numba import njit

from .trace import trace

FORMAT = "fbmsweep-campaign"
FORMAT_VERSION = 2  # 2: the task table gained `method`

PENDING, DONE, FAILED = 0, 1, 2
STATUS_NAMES = {PENDING: "pending", DONE: "done", FAILED: "failed"}

#: Fields of /tasks. The identity and result fields enter the checksum; the last ones
#: (timing, placement, error) do not, and are the only ones that differ between two runs
#: (a non-empty `error` in a finished row does enter it: see :func:`checksum`).
TASK_DTYPE = np.dtype([
    ("id", "S48"), ("gamma", "f8"), ("L", "i4"), ("realization", "i4"), ("seed", "u8"),
    ("lrow", "i8"), ("map_row", "i8"), ("status", "i1"),
    ("sigma_c", "f8"), ("broken_fraction", "f8"), ("n_avalanches", "i8"),
    ("final_avalanche_size", "i8"), ("largest_avalanche", "i8"),
    ("m0", "i8"), ("m1", "i8"), ("m2", "i8"), ("largest_cluster", "i8"), ("method", "S8"),
    ("checksum", "S16"),
    ("wall_time", "f8"), ("rank", "i4"), ("host", "S64"), ("finished", "f8"), ("error", "S256"),
])
VOLATILE_FIELDS = ("checksum", "wall_time", "rank", "host", "finished", "error")
_CHECKED_FIELDS = [n for n in TASK_DTYPE.names if n not in VOLATILE_FIELDS]

HISTOGRAMS = ("avalanche_size_hist", "avalanche_lifetime_hist", "cluster_size_hist")


def hist_capacity(N: int) -> int:
    """Most distinct values a histogram of one task can hold.

    Avalanche sizes, lifetimes (T <= s) and cluster sizes each sum to at most N, and k distinct
    positive integers sum to at least k(k+1)/2, so k <= sqrt(2N).
    """
    return int(math.isqrt(2 * N)) + 1


def sparse_histogram(values, capacity):
    """(value, count) pairs of a histogram of positive integers, ascending, zero-padded."""
    return _sparse_histogram(np.ascontiguousarray(values, dtype=np.int64), capacity)


@njit(cache=True)
def _sparse_histograms(a, b, c, capacity):
    """The sparse histograms of three arrays in one call (one dispatch instead of three)."""
    return (_sparse_histogram(a, capacity), _sparse_histogram(b, capacity),
            _sparse_histogram(c, capacity))


@njit(cache=True)
def _sparse_histogram(values, capacity):
    # Sorting a copy and counting runs: one pass, no Python in the loop (a worker encodes
    # thousands of short tasks a second).
    out = np.zeros((capacity, 2), dtype=np.int64)
    if len(values) == 0 or capacity == 0:
        if len(values):
            raise ValueError("more distinct values than the histogram can hold")
        return out
    v = np.sort(values)
    k = 0
    out[0, 0] = v[0]
    out[0, 1] = 1
    for i in range(1, len(v)):
        if v[i] == out[k, 0]:
            out[k, 1] += 1
        else:
            k += 1
            if k == capacity:
                raise ValueError("more distinct values than the histogram can hold")
            out[k, 0] = v[i]
            out[k, 1] = 1
    return out


def _dcpl():
    # Early allocation: the whole dataset exists on disk from creation (parallel HDF5 needs it,
    # and it keeps later writes free of metadata changes in the serial file too).
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
    return dcpl


def _create(parent, name, shape, dtype, fill):
    shape = tuple(shape)
    return parent.create_dataset(
        name, shape=shape, dtype=dtype, maxshape=(None,) + shape[1:],
        chunks=(1,) + shape[1:], fillvalue=fill, dcpl=_dcpl(), track_times=False)


def group_name(L: int) -> str:
    return f"L{int(L)}"


class Layout:
    """Which datasets a campaign file holds, from the spec's record options."""

    def __init__(self, maps: int, stress: bool):
        self.maps = int(maps)
        self.stress = bool(stress)

    def group_datasets(self, L, n_rows, n_maps):
        """(name, shape, dtype, fill) of the datasets of group /L{L}."""
        N = L * L
        K = hist_capacity(N)
        out = [(h, (n_rows, K, 2), "i8", 0) for h in HISTOGRAMS]
        if self.stress:
            out.append(("avalanche_stress", (n_rows, N), "f8", np.nan))
        if self.maps:
            out.append(("broken_maps", (n_maps, L, L), "u1", 0))
        return out

    def nbytes(self, L, n_rows, n_maps):
        """Bytes the group's datasets take on disk (they are allocated in full)."""
        return sum(int(np.prod(s)) * np.dtype(d).itemsize
                   for _, s, d, _ in self.group_datasets(L, n_rows, n_maps))


def read_table(f):
    """The rows of /tasks that hold a task (a kill while the table was being extended can
    leave empty rows at its end; they are reused)."""
    if "tasks" not in f:
        return np.zeros(0, TASK_DTYPE)
    table = f["tasks"][:]
    used = table["id"] != b""
    n = int(np.argmin(used)) if not used.all() else len(table)
    return table[:n]


def resize_table(f, n_rows):
    """Make /tasks exactly ``n_rows`` long (creating it). Collective with mpio."""
    if "tasks" not in f:
        _create(f, "tasks", (n_rows,), TASK_DTYPE, blank_rows(1)[0])
    else:
        f["tasks"].resize((n_rows,))


def grow_groups(f, layout, sizes):
    """Create or enlarge the groups /L{L} to ``sizes[L] = (rows, map rows)``, creating any
    dataset a kill left missing. Collective with mpio: same ``sizes`` on every rank."""
    for L in sorted(sizes):
        n_rows, n_maps = sizes[L]
        name = group_name(L)
        if name not in f:
            g = f.create_group(name)
            g.attrs["L"] = L
            g.attrs["N"] = L * L
            g.attrs["hist_capacity"] = hist_capacity(L * L)
        g = f[name]
        for dname, shape, dtype, fill in layout.group_datasets(L, n_rows, n_maps):
            if dname not in g:
                _create(g, dname, shape, dtype, fill)
            elif g[dname].shape[0] < shape[0]:
                g[dname].resize(shape)


_IDENTITY = ("id", "gamma", "L", "realization", "seed", "lrow", "map_row")
#: What a task is and where its rows are: the first fields of TASK_DTYPE, kept alone while a
#: run plans and hands out tasks (88 bytes a task instead of the table's 530).
IDENTITY_DTYPE = np.dtype([(name, TASK_DTYPE[name]) for name in _IDENTITY])


def blank_rows(n):
    """n pending rows with every result field at its 'not computed' value."""
    rows = np.zeros(n, dtype=TASK_DTYPE)
    rows["status"] = PENDING
    for name in ("sigma_c", "broken_fraction", "wall_time", "finished"):
        rows[name] = np.nan
    rows["rank"] = -1
    rows["map_row"] = -1
    return rows


def full_rows(identity):
    """Table rows (TASK_DTYPE, pending) of identity rows."""
    rows = blank_rows(len(identity))
    for name in _IDENTITY:
        rows[name] = identity[name]
    return rows


def identity_rows(grid, seeds, counts, maps):
    """Identity rows of new tasks, with their lrow and map_row assigned, and the sizes after.

    ``grid`` holds arrays ``id``, ``gamma``, ``L``, ``realization`` of the new tasks (as from
    ``tasks.spec_grid``), ``seeds`` their threshold seeds. ``counts[L] = (rows, map rows)``
    already in the file; new rows follow them in the order given, so earlier tasks never move.
    Returns (IDENTITY_DTYPE rows, {L: (rows, map rows)} with the new).
    """
    n = len(grid["id"])
    rows = np.zeros(n, dtype=IDENTITY_DTYPE)
    for name in ("id", "gamma", "L", "realization"):
        rows[name] = grid[name]
    rows["seed"] = seeds
    rows["map_row"] = -1
    counts = dict(counts)
    has_map = rows["realization"] < maps
    for L in np.unique(rows["L"]):
        at = np.flatnonzero(rows["L"] == L)
        n_rows, n_maps = counts.get(int(L), (0, 0))
        rows["lrow"][at] = n_rows + np.arange(len(at))
        mine = has_map[at]
        rows["map_row"][at[mine]] = n_maps + np.arange(int(mine.sum()))
        counts[int(L)] = (n_rows + len(at), n_maps + int(mine.sum()))
    return rows, counts


def existing_counts(table):
    """{L: (rows, map rows)} of a task table."""
    Ls, inverse, n_rows = np.unique(table["L"], return_inverse=True, return_counts=True)
    n_maps = np.bincount(inverse, weights=table["map_row"] >= 0, minlength=len(Ls))
    return {int(L): (int(a), int(b)) for L, a, b in zip(Ls, n_rows, n_maps)}


def identity_of(table):
    """The identity rows (IDENTITY_DTYPE) of table rows."""
    out = np.zeros(len(table), dtype=IDENTITY_DTYPE)
    for name in _IDENTITY:
        out[name] = table[name]
    return out


_BLANK = None
# The identity fields open both dtypes, in the same order and places, so they copy as bytes.
_IDENTITY_BYTES = IDENTITY_DTYPE.itemsize
assert all(TASK_DTYPE.fields[n][1] == IDENTITY_DTYPE.fields[n][1] for n in _IDENTITY)


def _fresh(row):
    """A writable pending copy of a row: its identity, every result field reset."""
    global _BLANK
    if _BLANK is None:
        _BLANK = blank_rows(1)
    out = _BLANK.copy()
    if row.dtype in (TASK_DTYPE, IDENTITY_DTYPE):
        out.view(np.uint8)[:_IDENTITY_BYTES] = np.frombuffer(
            np.asarray(row).tobytes()[:_IDENTITY_BYTES], dtype=np.uint8)
    else:
        for name in _IDENTITY:
            out[0][name] = row[name]
    return out[0]


def encode(row, real, layout, *, rank=0, host=""):
    """Fill a task's row with a Realization's results; return (row, arrays) to write."""
    rows, arrays = encode_many([row], [real], layout, rank=rank, host=host)
    return rows[0], arrays[0]


def encode_many(rows, reals, layout, *, rank=0, host=""):
    """Rows (a TASK_DTYPE array) and arrays (a dict per task) of several finished tasks.

    Column by column, since a worker encodes thousands of short tasks a second: the fields of
    the identity rows ``rows`` (IDENTITY_DTYPE or TASK_DTYPE), the results of the
    Realizations ``reals``, then each task's histograms, stress, map and checksum.
    """
    n = len(rows)
    if _BLANK is None:
        _fresh(rows[0])
    out = np.repeat(_BLANK, n)
    if n:
        given = np.array(list(rows))
        for name in _IDENTITY:
            out[name] = given[name]
    sizes = [real.avalanche_sizes for real in reals]
    out["status"] = DONE
    out["sigma_c"] = [real.sigma_c for real in reals]
    out["broken_fraction"] = [real.broken_fraction for real in reals]
    out["n_avalanches"] = [len(s) for s in sizes]
    out["final_avalanche_size"] = [real.final_avalanche_size for real in reals]
    out["largest_avalanche"] = [int(s.max()) if len(s) else 0 for s in sizes]
    out["m0"] = [real.m0 for real in reals]
    out["m1"] = [real.m1 for real in reals]
    out["m2"] = [real.m2 for real in reals]
    out["largest_cluster"] = [int(real.cluster_sizes[0]) if len(real.cluster_sizes) else 0
                              for real in reals]
    out["method"] = [real.method.encode() for real in reals]
    out["wall_time"] = [real.wall_time for real in reals]
    out["rank"] = rank
    out["host"] = _fit(host, 64)
    all_arrays = []
    for k, real in enumerate(reals):
        L = real.L
        hists = _sparse_histograms(np.ascontiguousarray(sizes[k], dtype=np.int64),
                                   np.ascontiguousarray(real.avalanche_lifetimes,
                                                        dtype=np.int64),
                                   np.ascontiguousarray(real.cluster_sizes, dtype=np.int64),
                                   hist_capacity(L * L))
        arrays = dict(zip(HISTOGRAMS, hists))
        if layout.stress:
            stress = np.full(L * L, np.nan)
            stress[:len(sizes[k])] = real.avalanche_stress
            arrays["avalanche_stress"] = stress
        if out["map_row"][k] >= 0:
            arrays["broken_maps"] = real.broken.astype(np.uint8)
        out["checksum"][k] = checksum(out[k], arrays).encode()
        all_arrays.append(arrays)
    return out, all_arrays


def encode_failure(row, message, *, rank=0, host=""):
    """A task's row marking it failed, with its error (one line, at most 256 bytes)."""
    row = _fresh(row)
    row["status"] = FAILED
    row["rank"] = rank
    row["host"] = _fit(host, 64)
    row["error"] = _fit(" ".join(message.split()), 256)
    return row


def _fit(text, n):
    """UTF-8 bytes of text, cut to n bytes on a character boundary."""
    return text.encode("utf-8", "replace")[:n].decode("utf-8", "ignore").encode()


_SLICES = {}
_PREFIXES = {}


def _checked_slices(dtype):
    """(start, stop, is text) byte ranges of a row's checked fields, in field order: numbers
    side by side in one range, and each string alone, since numpy hands a string field over
    without its trailing NULs (what the checksum has always hashed)."""
    if dtype not in _SLICES:
        out = []
        for name in dtype.names:
            if name not in _CHECKED_FIELDS:
                continue
            ftype, offset = dtype.fields[name][:2]
            text = ftype.kind == "S"
            if out and not text and not out[-1][2] and out[-1][1] == offset:
                out[-1] = (out[-1][0], offset + ftype.itemsize, False)
            else:
                out.append((offset, offset + ftype.itemsize, text))
        _SLICES[dtype] = out
    return _SLICES[dtype]


def checksum(row, arrays) -> str:
    """16 hex digits over a task's identity and results and every array it owns."""
    h = hashlib.blake2b(digest_size=8)
    raw = np.asarray(row).tobytes()
    for start, stop, text in _checked_slices(row.dtype):
        h.update(raw[start:stop].rstrip(b"\0") if text else raw[start:stop])
    # `error` is empty in every finished row, so something there is damage: it enters the
    # checksum when not empty (and the checksums of every row ever written stand).
    if "error" in row.dtype.names:
        ftype, offset = row.dtype.fields["error"][:2]
        error = raw[offset:offset + ftype.itemsize].rstrip(b"\0")
        if error:
            h.update(b"error")
            h.update(error)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        key = (name, a.dtype)
        if key not in _PREFIXES:
            _PREFIXES[key] = name.encode() + str(a.dtype).encode()
        h.update(_PREFIXES[key])          # = name, then dtype: two updates in one
        h.update(a.data)
    return h.hexdigest()


def open_datasets(f):
    """{path: h5py.Dataset} of every dataset of the file, opened in one fixed order.

    With mpio, every rank opens the same datasets together once, right after the layout, and
    writes through these handles: parallel HDF5 wants object opens and closes collective,
    and a rank that opened (and closed) datasets on its own could leave its metadata cache,
    and the file's end of allocation, different from the other ranks'.
    """
    paths = []
    f.visititems(lambda name, obj: paths.append(name) if isinstance(obj, h5py.Dataset)
                 else None)
    return {p: f[p] for p in sorted(paths)}


def write_result(datasets, index, row, arrays=None):
    """Write one task's row and arrays into their fixed places (independent I/O with mpio).

    ``datasets`` is :func:`open_datasets`' dict; ``arrays`` None writes the row alone (a
    failed task).
    """
    write_results(datasets, [(index, row, arrays)])


def _runs(places):
    """Split sorted row numbers into runs of consecutive ones: [(first, count, positions)]."""
    order = np.argsort(places, kind="stable")
    runs, start = [], 0
    for k in range(1, len(order) + 1):
        if k == len(order) or places[order[k]] != places[order[k - 1]] + 1:
            runs.append((int(places[order[start]]), k - start, order[start:k]))
            start = k
    return runs


def write_results(datasets, items):
    """Write the rows and arrays of several tasks, ``items`` = [(index, row, arrays or None)],
    each run of consecutive rows of a dataset in one write (a bundle's tasks mostly own
    consecutive rows): every array first, the table rows last, so that a row that says "done"
    implies its arrays were written before it."""
    by_dataset = {}
    for index, row, arrays in items:
        group = group_name(int(row["L"]))
        for name, a in (arrays or {}).items():
            place = int(row["map_row"]) if name == "broken_maps" else int(row["lrow"])
            by_dataset.setdefault(f"{group}/{name}", []).append((place, a))
    for path, entries in by_dataset.items():
        places = np.array([p for p, _ in entries])
        for first, count, at in _runs(places):
            block = np.stack([entries[k][1] for k in at])
            datasets[path][first:first + count] = block
    indices = np.array([index for index, _, _ in items])
    for first, count, at in _runs(indices):
        block = np.empty(count, dtype=TASK_DTYPE)
        for j, k in enumerate(at):
            block[j] = items[k][1]
        datasets["tasks"][first:first + count] = block
    for index, _, _ in items:
        trace("row", index)


def read_result(f, index, row=None):
    """(row, arrays) of one task as stored, for verification."""
    if row is None:
        row = f["tasks"][index]
    g = f[group_name(int(row["L"]))]
    arrays = {h: g[h][int(row["lrow"])] for h in HISTOGRAMS}
    if "avalanche_stress" in g:
        arrays["avalanche_stress"] = g["avalanche_stress"][int(row["lrow"])]
    if row["map_row"] >= 0 and "broken_maps" in g:
        arrays["broken_maps"] = g["broken_maps"][int(row["map_row"])]
    return row, arrays


def sync_to_disk(path):
    """fsync the file at ``path`` (all its dirty pages, whichever descriptor wrote them)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    trace("sync", path)
