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

import h5py
import numpy as np

FORMAT = "fbmsweep-campaign"
FORMAT_VERSION = 1

PENDING, DONE, FAILED = 0, 1, 2
STATUS_NAMES = {PENDING: "pending", DONE: "done", FAILED: "failed"}

#: Fields of /tasks. The identity and result fields enter the checksum; the last five
#: (timing, placement, error) do not, and are the only ones that differ between two runs.
TASK_DTYPE = np.dtype([
    ("id", "S48"), ("gamma", "f8"), ("L", "i4"), ("realization", "i4"), ("seed", "u8"),
    ("lrow", "i8"), ("map_row", "i8"), ("status", "i1"),
    ("sigma_c", "f8"), ("broken_fraction", "f8"), ("n_avalanches", "i8"),
    ("final_avalanche_size", "i8"), ("largest_avalanche", "i8"),
    ("m0", "i8"), ("m1", "i8"), ("m2", "i8"), ("largest_cluster", "i8"),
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
    out = np.zeros((capacity, 2), dtype=np.int64)
    if len(values):
        v, c = np.unique(np.asarray(values, dtype=np.int64), return_counts=True)
        out[:len(v), 0] = v
        out[:len(v), 1] = c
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


def grow(f, layout, new_rows):
    """Append the rows of new tasks: resize or create every dataset. Collective with mpio.

    ``new_rows`` is a structured array of TASK_DTYPE with the identity fields filled (status
    pending). Every rank of a parallel file must call this with the same arguments; only the
    table's contents are written, by whichever rank the caller lets write (``write_rows``).
    """
    n_new = len(new_rows)
    if "tasks" not in f:
        tasks = _create(f, "tasks", (n_new,), TASK_DTYPE, np.zeros((), TASK_DTYPE))
        start = 0
    else:
        tasks = f["tasks"]
        start = tasks.shape[0]
        tasks.resize((start + n_new,))
    for L in np.unique(new_rows["L"]) if n_new else []:
        L = int(L)
        mine = new_rows[new_rows["L"] == L]
        n_rows = int(mine["lrow"].max()) + 1
        n_maps = int(mine["map_row"].max()) + 1
        name = group_name(L)
        if name not in f:
            g = f.create_group(name)
            g.attrs["L"] = L
            g.attrs["N"] = L * L
            g.attrs["hist_capacity"] = hist_capacity(L * L)
            for dname, shape, dtype, fill in layout.group_datasets(L, n_rows, max(n_maps, 0)):
                _create(g, dname, shape, dtype, fill)
        else:
            g = f[name]
            for dname, shape, _, _ in layout.group_datasets(L, n_rows, max(n_maps, 0)):
                if g[dname].shape[0] < shape[0]:
                    g[dname].resize(shape)
    return start


def identity_rows(tasks, seeds, existing_counts, maps):
    """Structured rows (TASK_DTYPE) of new tasks, with their lrow and map_row assigned.

    ``existing_counts[L] = (rows, map rows)`` already in the file; new rows follow them in the
    order given, so earlier tasks never move.
    """
    rows = np.zeros(len(tasks), dtype=TASK_DTYPE)
    counts = dict(existing_counts)
    for i, (t, seed) in enumerate(zip(tasks, seeds)):
        n_rows, n_maps = counts.get(t.L, (0, 0))
        has_map = t.realization < maps
        rows[i] = (t.id.encode(), t.gamma, t.L, t.realization, seed, n_rows,
                   n_maps if has_map else -1, PENDING, np.nan, np.nan, 0, 0, 0, 0, 0, 0, 0,
                   b"", np.nan, -1, b"", np.nan, b"")
        counts[t.L] = (n_rows + 1, n_maps + has_map)
    return rows


def existing_counts(f):
    """{L: (rows, map rows)} of a campaign file's groups."""
    out = {}
    if "tasks" not in f:
        return out
    table = f["tasks"].fields(["L", "map_row"])[:]
    for L in np.unique(table["L"]):
        mine = table[table["L"] == L]
        out[int(L)] = (len(mine), int((mine["map_row"] >= 0).sum()))
    return out


def _own(row):
    """A writable copy of a table row (a numpy.void viewing its own 0-d array)."""
    return np.array(row, dtype=TASK_DTYPE)[()]


def encode(row, real, layout, *, rank=0, host=""):
    """Fill a task's row with a Realization's results; return (row, arrays) to write."""
    row = _own(row)
    L = int(row["L"])
    K = hist_capacity(L * L)
    sizes = real.avalanche_sizes
    row["status"] = DONE
    row["sigma_c"] = real.sigma_c
    row["broken_fraction"] = real.broken_fraction
    row["n_avalanches"] = len(sizes)
    row["final_avalanche_size"] = real.final_avalanche_size
    row["largest_avalanche"] = int(sizes.max()) if len(sizes) else 0
    row["m0"], row["m1"], row["m2"] = real.m0, real.m1, real.m2
    row["largest_cluster"] = int(real.cluster_sizes[0]) if len(real.cluster_sizes) else 0
    row["wall_time"] = real.wall_time
    row["rank"] = rank
    row["host"] = host.encode()[:64]
    arrays = {
        "avalanche_size_hist": sparse_histogram(sizes, K),
        "avalanche_lifetime_hist": sparse_histogram(real.avalanche_lifetimes, K),
        "cluster_size_hist": sparse_histogram(real.cluster_sizes, K),
    }
    if layout.stress:
        stress = np.full(L * L, np.nan)
        stress[:len(sizes)] = real.avalanche_stress
        arrays["avalanche_stress"] = stress
    if row["map_row"] >= 0:
        arrays["broken_maps"] = real.broken.astype(np.uint8)
    row["checksum"] = checksum(row, arrays).encode()
    return row, arrays


def encode_failure(row, message, *, rank=0, host=""):
    """A task's row marking it failed, with the last line of its error."""
    row = _own(row)
    row["status"] = FAILED
    row["rank"] = rank
    row["host"] = host.encode()[:64]
    row["error"] = message.encode("utf-8", "replace")[:256]
    return row


def checksum(row, arrays) -> str:
    """16 hex digits over a task's identity and results and every array it owns."""
    h = hashlib.blake2b(digest_size=8)
    for name in _CHECKED_FIELDS:
        h.update(np.asarray(row[name]).tobytes())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_result(f, index, row, arrays):
    """Write one task's row and arrays into their fixed places (independent I/O with mpio)."""
    g = f[group_name(int(row["L"]))]
    for name, a in arrays.items():
        place = int(row["map_row"]) if name == "broken_maps" else int(row["lrow"])
        g[name][place] = a
    # The table row last: a row that says "done" implies its arrays were written before it.
    f["tasks"][index] = row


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


def stored_checksum_ok(f, index, row=None) -> bool:
    """Whether a finished task's stored rows still match the checksum in its row."""
    row, arrays = read_result(f, index, row)
    return row["status"] == DONE and checksum(row, arrays) == row["checksum"].decode()
