"""The worker's side: run a bundle of tasks, write their rows (parallel store), report back.

A task runs in the worker's own process, or, when it is *isolated*, in a child forked for it
alone. Isolation is for suspects: tasks that were in flight when a run died (a crash, an exit,
the out-of-memory killer) or that ran past their time limit. In a child, a task that kills its
process kills only the child, and one that hangs is killed at its limit; the worker reports
what happened ("the process running it died: SIGSEGV", "timeout") and goes on, so the culprit
is recorded as failed at once and the other suspects, its innocent neighbours, finish.

The child never touches MPI or the campaign file: it computes, pickles its outcome into a pipe
and leaves with ``os._exit``. Rows are written by the worker (parallel store) or the manager.
"""
from __future__ import annotations

import dataclasses
import os
import pickle
import select
import signal
import socket
import time
import traceback

import sim

from .inject import inject
from .store import encode, encode_failure, encode_many

TAG_TASK, TAG_RESULT = 11, 12


HOST = socket.gethostname()


def simulate_task(row, spec):
    """The Realization of one task row (``FBMSWEEP_INJECT`` may make it raise, crash, hang or
    sleep first: :mod:`campaign.inject`; a sleep counts in its ``wall_time``)."""
    slept = inject(row["id"].decode())
    d = spec.disorder
    real = sim.simulate(int(row["L"]), float(row["gamma"]), seed=int(row["seed"]),
                        method=spec.method, distribution=d.distribution, rho=d.rho,
                        sigma0=d.sigma0, low=d.low, high=d.high)
    return dataclasses.replace(real, wall_time=real.wall_time + slept) if slept else real


def run_task(row, spec, layout, rank):
    """Simulate one task row. Returns ("done", row, arrays) or ("failed", row, traceback)."""
    try:
        real = simulate_task(row, spec)
    # A failing task is recorded and the campaign goes on; a stray sys.exit() is a failure too.
    except (Exception, SystemExit) as exc:  # noqa: BLE001
        return failure(row, f"{type(exc).__name__}: {exc}", rank, traceback.format_exc())
    out, arrays = encode(row, real, layout, rank=rank, host=HOST)
    out["finished"] = time.time()
    return "done", out, arrays


def warm_up(spec):
    """Load (or compile) the kernels this spec's tasks will run, before the first task: on a
    cold start that takes a second per process, which would otherwise stall the first bundles
    of every worker at once."""
    for method in sorted({sim.resolve_method(int(L), 1.0, spec.method) for L in spec.Ls}):
        sim.simulate(9, 1.0, seed=0, method=method)


def failure(row, message, rank, detail=None):
    """("failed", the task's row marking it failed with ``message``, ``detail``)."""
    out = encode_failure(row, message, rank=rank, host=HOST)
    out["finished"] = time.time()
    return "failed", out, detail or message


def _describe_death(status):
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        name = signal.Signals(sig).name if sig in signal.valid_signals() else f"signal {sig}"
        why = {signal.SIGKILL: " (the out-of-memory killer sends it)",
               signal.SIGSEGV: " (a crash)"}.get(sig, "")
        return f"killed by {name}{why}"
    return f"exited with code {os.WEXITSTATUS(status)}"


def run_isolated(row, spec, layout, rank, timeout):
    """:func:`run_task` in a child process of its own, killed after ``timeout`` seconds."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:                                   # the child: compute, report, vanish
        os.close(read_end)
        try:
            data = pickle.dumps(run_task(row, spec, layout, rank))
            with os.fdopen(write_end, "wb") as fh:
                fh.write(data)
        finally:
            os._exit(0)
    os.close(write_end)
    chunks, deadline, timed_out = [], time.time() + timeout, False
    with os.fdopen(read_end, "rb") as fh:
        while True:
            left = deadline - time.time()
            if left <= 0:
                timed_out = True
                os.kill(pid, signal.SIGKILL)
                break
            ready, _, _ = select.select([fh], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(fh.fileno(), 1 << 20)
                if not chunk:
                    break
                chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if timed_out:
        return failure(row, f"timeout: ran more than {timeout:.0f} s, its limit (the task "
                            "was isolated and killed; --task-timeout sets the limit)", rank)
    if chunks and os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0:
        return pickle.loads(b"".join(chunks))
    return failure(row, f"the process running it died: {_describe_death(status)}; the task "
                        "was isolated, so nothing else was lost", rank)


def run_bundle(bundle, spec, layout, rank, write=None, sync=None):
    """Run the tasks of a bundle; write their rows with ``write([(index, row, arrays)])`` and
    make them durable with one ``sync`` (parallel store), or leave that to the manager
    (``write`` None).

    Returns the message for the manager: {"outcomes": [(kind, index, row, extra)], "ioerror":
    None or why the rows could not be written (then nothing of this bundle is confirmed)}.
    """
    outcomes, finished = [], []
    for index, row in bundle["tasks"]:
        if bundle.get("isolate"):
            outcomes.append((index,) + run_isolated(row, spec, layout, rank, bundle["timeout"]))
            continue
        try:
            finished.append((index, row, simulate_task(row, spec)))
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - recorded, as in run_task
            outcomes.append((index,) + failure(row, f"{type(exc).__name__}: {exc}", rank,
                                               traceback.format_exc()))
    if finished:        # encoded together: a bundle of short tasks is thousands of rows
        rows, arrays = encode_many([row for _, row, _ in finished],
                                   [real for _, _, real in finished], layout, rank=rank,
                                   host=HOST)
        rows["finished"] = time.time()
        outcomes += [(index, "done", rows[k], arrays[k])
                     for k, (index, _, _) in enumerate(finished)]
    outcomes = [(kind, index, out, extra) for index, kind, out, extra in outcomes]
    ioerror = None
    if write is not None:
        try:
            write([(index, out, extra if kind == "done" else None)
                   for kind, index, out, extra in outcomes])
            sync()                            # durable before the manager confirms them
        except OSError as exc:
            ioerror = f"{exc.strerror or exc} ({getattr(exc, 'filename', None) or 'file'})"
        outcomes = [(kind, index, out, None if kind == "done" else extra)
                    for kind, index, out, extra in outcomes]
    return {"outcomes": outcomes, "ioerror": ioerror}


def _poll(comm, source, tag, cap):
    """Receive without spinning: iprobe, sleep (doubling up to ``cap``), repeat."""
    from .scheduler import Backoff
    backoff = Backoff(cap)
    while not comm.iprobe(source=source, tag=tag):
        backoff.sleep()
    return comm.recv(source=source, tag=tag)


def worker_loop(comm, spec, layout, write=None, sync=None, poll_cap=5e-3):
    """Ranks 1..: run bundles until told to stop (a None message)."""
    while True:
        bundle = _poll(comm, 0, TAG_TASK, poll_cap)
        if bundle is None:
            return
        comm.send(run_bundle(bundle, spec, layout, comm.rank, write, sync), dest=0,
                  tag=TAG_RESULT)
