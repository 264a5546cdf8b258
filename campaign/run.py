"""Running a campaign: check the spec against the file, lay it out, schedule, close cleanly.

The order of events is what makes a run safe to kill at any moment:

1. rank 0 takes the campaign's lock (before anything is read or renamed), reads the existing
   file (if any) and the manifest, refuses a spec of another campaign or one that changes what
   finished tasks mean, checks the free space, and decides which tasks to run; nothing is
   written before this but the lock file;
2. the file's new task rows and groups are created in full, provenance is written, and the file
   is flushed. A new campaign file is laid out under a temporary name and renamed into place
   only once whole, so a kill or a full disk never leaves a half-made file under its name;
3. tasks run; each result is written into its own fixed rows and synced, then confirmed in the
   manifest (results that arrive together are confirmed together: one sync, one fsync);
4. the final provenance is written and the file closed, collectively.
"""
from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass

import h5py
import numpy as np

from .errors import EXIT_FAILED_TASKS, EXIT_INCOMPLETE, EXIT_OK, EXIT_TOO_LONG, CampaignError
from .format import (check_format_version, check_identity, check_structure, open_campaign_file,
                     reading)
from .manifest import (MAX_DEATHS, CampaignLock, Manifest, Verdict, deaths, judge,
                       manifest_path, read_events)
from .progress import Progress, format_duration
from .provenance import now_iso, versions
from .scheduler import Manager, StopFlag, ignore_stop_signals
from .space import (MARGIN, PER_TASK, bytes_text, free_bytes, is_no_space, no_space_message,
                    rows_bytes)
from .store import (FORMAT, FORMAT_VERSION, TASK_DTYPE, Layout, encode_failure,
                    existing_counts, full_rows, grow_groups, identity_of, identity_rows,
                    open_datasets, read_table, resize_table, sync_to_disk, write_results)
from .tasks import expected_cost, spec_grid, task_seeds
from .worker import TAG_TASK, warm_up, worker_loop

#: A run that adds more than this much work or disk asks for --yes first.
ASK_CORE_HOURS = 100.0
ASK_BYTES = 10 << 30

__all__ = ["CampaignError", "Plan", "RunOptions", "make_plan", "run_campaign"]


@dataclass
class RunOptions:
    """How to run (not what: that is the spec). The defaults are the CLI's."""

    store: str = "auto"            # "auto", "parallel" or "funnel"
    time_limit: float = None       # seconds, or None
    retry_failed: bool = False
    grace: float = 300.0           # seconds in-flight tasks may finish after a stop signal
    bundle_seconds: float = 1.0    # a bundle of short tasks lasts about this long
    task_timeout: float = 600.0    # a bundle may run max(task_timeout, factor x estimate)
    timeout_factor: float = 20.0
    yes: bool = False              # start a run past the ASK_* thresholds


class Todo:
    """The tasks a run will do, the largest L first: aligned arrays of their table row indices
    and identity rows. (The manager hands them out by estimated cost, the longest first, so
    that no large task starts last while the others idle.)"""

    def __init__(self, index, rows):
        order = np.lexsort((rows["realization"], rows["gamma"], -rows["L"].astype(np.int64)))
        self.index = np.asarray(index, dtype=np.int64)[order]
        self.rows = rows[order]

    def __len__(self):
        return len(self.index)

    def __iter__(self):
        """(row index, identity row) pairs, in order."""
        return ((int(i), row) for i, row in zip(self.index, self.rows))

    def item(self, k):
        return int(self.index[k]), self.rows[k]


@dataclass
class Plan:
    """What a run will do, decided by rank 0 before anything is written."""

    new_rows: object          # identity rows of tasks the file does not have yet
    n_existing: int           # rows already in the file (new rows follow them)
    sizes: dict               # L -> (rows, map rows) of every group once the new rows exist
    todo: Todo                # what to run, longest first
    total: int                # tasks in the spec
    done: int                 # of those, confirmed finished
    failed: int               # of those, whose last attempt failed (and are not retried)
    redo: dict                # row index -> why a finished row is done again
    suspects: dict            # row index -> why it runs isolated (in flight when a run died)
    died: dict                # row index -> (row, why): recorded as failed by this run


def _locate(table_ids, ids):
    """Row index in the table of each id (-1 where the table has none)."""
    if not len(table_ids):
        return np.full(len(ids), -1, dtype=np.int64)
    order = np.argsort(table_ids)
    ranked = table_ids[order]
    at = np.clip(np.searchsorted(ranked, ids), 0, len(ranked) - 1)
    return np.where(ranked[at] == ids, order[at], -1)


def make_plan(spec, retry_failed=False) -> Plan:
    """Read the file and manifest (if any) and decide what to run. Writes nothing."""
    path = spec.output
    events = read_events(manifest_path(path))
    if os.path.exists(path):
        with open_campaign_file(path, "r", locking=False) as f:
            with reading(path):
                check_identity(f, spec)
                verdict = judge(f, events, path)
                table = read_table(f)
    else:
        check_output_folder(path)
        events = []                         # an orphaned manifest confirms nothing
        verdict = Verdict()
        table = read_table({})
    grid = spec_grid(spec)
    where = _locate(table["id"], grid["id"])
    new = where < 0
    grid_new = {key: value[new] for key, value in grid.items()}
    seeds = task_seeds(spec.seed, grid_new["L"], grid_new["realization"])
    new_rows, sizes = identity_rows(grid_new, seeds, existing_counts(table), spec.maps)
    wanted = set(where[~new].tolist())
    rerun = set(verdict.pending) | set(verdict.redo)
    if retry_failed:
        rerun |= set(verdict.failed)
    rerun &= wanted
    suspects, died = {}, {}
    ids = {row_id.decode("utf-8", "replace"): i for i, row_id in enumerate(table["id"])}
    for task, (n, ev) in deaths(events).items():
        i = ids.get(task)
        if i is None or i not in rerun:
            continue
        at = f"rank {ev.get('rank', '?')} of {ev.get('host') or 'its host'}"
        if n >= MAX_DEATHS:
            died[i] = (table[i], f"the process running it died: {n} runs ended abnormally "
                                 f"while it was in flight (last on {at}); a crash, an exit "
                                 "or the out-of-memory killer; see the job's output")
        else:
            suspects[i] = f"in flight on {at} when the last run ended abnormally"
    again = np.array(sorted(rerun - set(died)), dtype=np.int64)
    todo = Todo(np.concatenate([again, len(table) + np.arange(len(new_rows))]),
                np.concatenate([identity_of(table[again]), new_rows]))
    failed = 0 if retry_failed else len(set(verdict.failed) & wanted)
    return Plan(new_rows=new_rows, n_existing=len(table), sizes=sizes, todo=todo,
                total=len(grid["id"]), done=len(set(verdict.done) & wanted), failed=failed,
                redo={i: why for i, why in verdict.redo.items() if i in wanted},
                suspects=suspects, died=died)


def new_cost(spec, plan):
    """(core-seconds, bytes) that the tasks new to the file add."""
    cost = expected_cost(plan.new_rows, spec.method)
    return cost, rows_bytes(Layout(spec.maps, spec.stress), plan.new_rows, TASK_DTYPE.itemsize)


def check_output_folder(output):
    folder = os.path.dirname(output)
    if not os.path.isdir(folder):
        raise CampaignError(f"output folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise CampaignError(f"output folder {folder} is not writable")


def choose_store(store, comm):
    """'parallel' or 'funnel' from the user's choice and what h5py was built with."""
    mpi = h5py.get_config().mpi
    if store == "parallel" and not mpi:
        raise CampaignError("--store parallel needs h5py built with MPI (h5py.get_config().mpi "
                            "is False); use --store funnel, or run `make setup`")
    if store == "auto":
        return "parallel" if mpi and comm.size > 1 else "funnel"
    return store


def _root_attrs(spec, store, comm_size, created):
    attrs = {"format": FORMAT, "format_version": FORMAT_VERSION, "name": spec.name,
             "spec": spec.text, "spec_sha256": spec.sha256, "created": created,
             "last_run_started": now_iso(), "last_run_ranks": comm_size,
             "last_run_store": store, "last_run_host": socket.gethostname(),
             "complete": False}      # until this run ends complete
    attrs.update(spec.meaning())
    attrs.update(versions())
    return attrs


def run_campaign(spec, comm, options=None, *, stream=None, **kwargs) -> int:
    """Run (or resume) a campaign on every rank of ``comm``; returns the exit code.

    ``options`` is a :class:`RunOptions` (or its fields as keywords). Must be called by every
    rank, with the same spec and options. Raises CampaignError (on every rank alike) when the
    spec cannot run; nothing is written then. SIGINT, SIGTERM and SIGUSR1 stop the run
    gracefully from the moment this is called until the file is closed.
    """
    options = options or RunOptions(**kwargs)
    deadline = None if options.time_limit is None else time.time() + options.time_limit
    stop = StopFlag()
    if comm.rank == 0:
        stop.install()
    else:
        ignore_stop_signals()
    try:
        return _run(spec, comm, options, deadline, stream, stop)
    finally:
        if comm.rank == 0:
            stop.uninstall()


def _layout_name(output):
    return output + ".layout"


def _prepare(spec, comm, options):
    """Rank 0: lock the campaign, read what is there, decide. Writes nothing but the lock."""
    lock = None
    try:
        store = choose_store(options.store, comm)
        check_output_folder(spec.output)
        lock = CampaignLock(spec.output)       # first: one run per campaign
        if os.path.exists(_layout_name(spec.output)):
            os.remove(_layout_name(spec.output))       # a layout a kill or a full disk cut
        created = now_iso()
        if os.path.exists(spec.output):
            with open_campaign_file(spec.output, "r", locking=False) as f:
                check_structure(f, spec.output)
                with reading(spec.output):
                    check_format_version(f, spec.output)
                    check_identity(f, spec)
                    created = f.attrs.get("created", created)
        elif os.path.exists(manifest_path(spec.output)):
            # The manifest of a campaign file that is gone: keep it, out of the way.
            os.replace(manifest_path(spec.output),
                       manifest_path(spec.output) + f".orphaned-{int(time.time())}")
        plan = make_plan(spec, options.retry_failed)
        cost, size = new_cost(spec, plan)
        if not options.yes and (cost > ASK_CORE_HOURS * 3600 or size > ASK_BYTES):
            raise CampaignError(
                f"this run adds {len(plan.new_rows)} tasks of about {cost / 3600:.3g} "
                f"core-hours and {bytes_text(size)} on disk, more than the "
                f"{ASK_CORE_HOURS:g} core-hours or {bytes_text(ASK_BYTES)} it starts without "
                f"asking; check `fbm-campaign plan {spec.path}`, then run again with --yes")
        need = size + MARGIN + PER_TASK * len(plan.todo)
        if need > free_bytes(spec.output):
            raise CampaignError(no_space_message(spec.output, need=need))
        attrs = _root_attrs(spec, store, comm.size, created)
        return lock, (store, plan, attrs, None)
    except (CampaignError, OSError) as exc:
        if lock is not None:
            lock.release()
        text = no_space_message(spec.output, exc) if is_no_space(exc) else str(exc)
        return None, (None, None, None, text)


def _lay_out(f, layout, plan, attrs):
    """Add the new task rows and groups, write provenance, flush.

    The table's new rows are written and flushed before the groups are allocated (which can
    take a while), so a kill in between leaves identity rows a later run finds and uses.
    """
    resize_table(f, plan.n_existing + len(plan.new_rows))
    step = 100_000                 # full table rows take 530 bytes each: a slice at a time
    for start in range(0, len(plan.new_rows), step):
        rows = full_rows(plan.new_rows[start:start + step])
        f["tasks"][plan.n_existing + start:plan.n_existing + start + len(rows)] = rows
    f.flush()
    grow_groups(f, layout, plan.sizes)
    for key, value in attrs.items():
        f.attrs[key] = value
    f.flush()


def _layout(spec, comm, store, layout, plan, attrs):
    """Lay the file out and open it for the run, on every rank; raises CampaignError on
    every rank alike if the layout fails.

    Rank 0 lays out alone, with plain h5py, whatever the store: every structural change of an
    ``mpio`` file is collective, and one that fails on one rank only (a full disk) would leave
    the others waiting for ever. A new file is laid out under a temporary name and renamed into
    place once whole and synced. Then every rank opens the file for the run.
    """
    output = spec.output
    error = None
    if comm.rank == 0:
        new = not os.path.exists(output)
        path = _layout_name(output) if new else output
        try:
            with h5py.File(path, "w" if new else "a") as f:
                _lay_out(f, layout, plan, attrs)
            sync_to_disk(path)
            if new:
                os.replace(path, output)
                _sync_folder(output)
        except (OSError, ValueError, RuntimeError) as exc:   # h5py's I/O errors are all three
            error = no_space_message(output, exc) if is_no_space(exc) else (
                f"cannot lay out {output}: {' '.join(str(exc).split())[:300]}")
            if new and os.path.exists(path):
                os.remove(path)     # a new file that never was whole: nothing is lost
    error = comm.bcast(error, root=0)
    if error:
        raise CampaignError(error)
    return _open(output, "a", store, comm)


def _open(path, mode, store, comm):
    """The campaign file for the run: every rank with ``mpio``, or rank 0 alone (None
    elsewhere)."""
    if store == "parallel":
        return h5py.File(path, mode, driver="mpio", comm=comm, rdcc_nbytes=0)
    return h5py.File(path, mode, rdcc_nbytes=0) if comm.rank == 0 else None


def _sync_folder(path):
    fd = os.open(os.path.dirname(path) or ".", os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _run(spec, comm, options, deadline, stream, stop):
    rank = comm.rank
    lock, result = _prepare(spec, comm, options) if rank == 0 else (None, None)
    store, plan, attrs, error = comm.bcast(result, root=0)
    if error:
        raise CampaignError(error)
    layout = Layout(spec.maps, spec.stress)
    try:
        f = _layout(spec, comm, store, layout, plan, attrs)
    except CampaignError:
        if lock is not None:
            lock.release()
        raise
    datasets = open_datasets(f) if f is not None else None
    if rank != 0 or comm.size == 1:
        warm_up(spec)
    comm.Barrier()

    if rank != 0:
        if store == "parallel":
            def write(items):
                write_results(datasets, items)

            def sync():
                sync_to_disk(spec.output)       # durable before the manager confirms them
        else:
            write = sync = None
        worker_loop(comm, spec, layout, write, sync)
        code = None
    else:
        code, abandoned = _manage(spec, comm, f, datasets, store, plan, layout, lock, stop,
                                  deadline, options, stream)
        if abandoned:
            # A worker (or, in one process, a thread) is still computing and can join
            # nothing: the run's end is recorded; leave without the collective close.
            if f is not None and store == "funnel":
                _final_attrs(f, spec.output, code)
                f.close()
            if comm.size == 1:
                os._exit(code)
            comm.Abort(code)
    code = comm.bcast(code, root=0)
    ok = comm.bcast(_space_for_attrs(spec.output) if rank == 0 else None, root=0)
    if not ok and store == "parallel" and comm.size > 1:
        # A collective close on a full disk can spin for ever in MPI-IO. Every result is
        # already synced and the run's end recorded: end the job without it.
        if rank == 0:
            comm.Abort(code)
        comm.Barrier()               # never returns: the abort ends every rank
    if f is not None:
        try:
            if ok:
                _final_attrs(f, spec.output, code)
            f.close()
        except (OSError, ValueError, RuntimeError):
            pass                     # a full disk: the manifest holds the run's end
    return code


def _space_for_attrs(path):
    """Whether the end-of-run attributes can be written safely (their metadata writes need a
    little space; a failure there could damage the file)."""
    try:
        return free_bytes(path) > MARGIN
    except OSError:
        return False


def _final_attrs(f, path, code):
    f.attrs["last_run_ended"] = now_iso()
    f.attrs["complete"] = code == EXIT_OK


def _manage(spec, comm, f, datasets, store, plan, layout, lock, stop, deadline, options,
            stream):
    """Rank 0's part of a run; returns (exit code, abandoned)."""
    workers = max(1, comm.size - 1)
    progress = Progress(spec.output, plan.total, plan.done, workers, stream=stream,
                        todo=len(plan.todo))
    for i, why in sorted(plan.redo.items()):
        progress.message(f"redoing row {i}: {why}")
    for i, why in sorted(plan.suspects.items()):
        progress.message(f"task {plan_id(plan, i)} runs isolated first: {why}")
    # Rank 0 writes results itself in the funnel path, and when it is the only rank.
    writes_here = store == "funnel" or comm.size == 1
    manifest = None
    failed_ids = []

    def record(outcomes, write=writes_here):
        if write:
            write_results(datasets, [(index, row, extra if kind == "done" else None)
                                     for kind, index, row, extra in outcomes])
            f.flush()
            sync_to_disk(spec.output)           # durable before the manifest confirms it
        lines = []
        for kind, index, row, extra in outcomes:
            task = row["id"].decode()
            if kind == "done":
                lines.append(("done", dict(task=task, row=index,
                                           checksum=row["checksum"].decode())))
            else:
                error = row["error"].decode("utf-8", "replace")
                lines.append(("failed", dict(task=task, row=index, error=error,
                                             traceback=extra)))
                progress.message(f"task {task} failed: {error}")
                failed_ids.append(task)
        manifest.append_many(lines)

    def started(tasks, rank):
        manifest.append("started", sync=False, tasks=[row["id"].decode() for _, row in tasks],
                        rank=rank, host=socket.gethostname() if rank == 0 else None)

    manager = Manager(plan.todo, record, started, progress, stop, deadline=deadline,
                      grace=options.grace, method=spec.method, suspects=plan.suspects,
                      bundle_seconds=options.bundle_seconds,
                      task_timeout=options.task_timeout, timeout_factor=options.timeout_factor)
    try:
        manifest = Manifest(manifest_path(spec.output))
        manifest.append("run", phase="start", spec_sha256=spec.sha256, ranks=comm.size,
                        store=store, todo=len(plan.todo), host=socket.gethostname())
    except OSError as exc:
        manager.storage_failed(exc)
    if plan.died and not manager.storage_error:
        # Written here whatever the store: no worker ran these.
        manager.record_outcomes([("failed", i, encode_failure(row, why, rank=-1), why)
                                 for i, (row, why) in sorted(plan.died.items())], write=True)
    if manager.storage_error:
        stopped = manager.stopped_by = "the campaign's files cannot be written"
        for w in range(1, comm.size):
            comm.send(None, dest=w, tag=TAG_TASK)
    elif comm.size == 1:
        stopped = manager.run_inline(spec, layout)
    else:
        stopped = manager.run_mpi(comm)

    failed = progress.failed + plan.failed
    left = plan.total - progress.done - failed
    if manager.storage_error:
        code = EXIT_INCOMPLETE
        text = f"run stopped: {manager.storage_error}; free space and run again to resume"
    elif left and manager.too_long:
        code = EXIT_TOO_LONG
        text = f"run ended with nothing done: {manager.too_long}"
    elif left:
        code = EXIT_INCOMPLETE
        text = (f"run ended incomplete ({stopped or 'stopped'}): {left} task(s) left; "
                "run the same command again to resume")
    elif failed:
        code = EXIT_FAILED_TASKS
        names = ", ".join(failed_ids[:5]) + (", ..." if len(failed_ids) > 5 else "")
        text = (f"run ended: {failed} task(s) failed{f' ({names})' if names else ''}; see "
                "`fbm-campaign status`, then `fbm-campaign run --retry-failed`")
    else:
        code = EXIT_OK
        text = (f"campaign complete: {plan.total} tasks, this run "
                f"{format_duration(time.time() - progress.start)}")
    if manager.hung:
        text += (f" ({len(manager.hung)} task(s) of a hung bundle were run again isolated; "
                 "the job ends without its closing steps)")
    try:
        if manifest is not None:
            # Why the run stopped early: none where nothing was left (a time limit that came
            # while the last tasks ran, which then finished, ends a complete campaign).
            manifest.append("run", phase="end", exit_code=code, reason=stopped if left else None)
            manifest.close()
    except OSError:
        pass                               # the next run sees a run without an end
    progress.close(text)
    lock.release()
    return code, manager.abandoned


def plan_id(plan, index):
    at = np.flatnonzero(plan.todo.index == index)
    return plan.todo.rows[at[0]]["id"].decode() if len(at) else f"row {index}"
