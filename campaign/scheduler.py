"""The manager: dynamic, longest-first hand-out of bundles of tasks, and what stops it.

Rank 0 manages: it hands each idle worker a *bundle* (the longest pending task, and when tasks
are short, as many more as fill about ``bundle_seconds`` by the cost model), records every
outcome, and reports progress. Results that have arrived are confirmed together: one write of
their rows (funnel store) and one sync, then one manifest append and one fsync for all of them
(group commit), never before their rows are durable. Both sides poll with ``iprobe`` and a short
sleep, because a blocking receive spins a core at 100 % under MPICH, which oversubscribed ranks
cannot afford. With one rank, the manager runs the tasks itself, in a thread, so that it still
answers signals while a task computes.

Suspects (tasks in flight when an earlier run died, or that timed out) go first, isolated
(:mod:`campaign.worker`). A bundle that runs past its limit is given up: its worker counts as
lost and its tasks go out again, isolated, to the others; the run then ends by aborting the
job, since a hung rank can join no collective operation.
"""
from __future__ import annotations

import signal
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from .signals import STOP_SIGNALS, early_reason
from .tasks import expected_cost, expected_seconds, zero_apart
from .worker import TAG_RESULT, TAG_TASK, run_bundle

# Polling: the first checks come quickly (a reply is often on its way), then the pauses
# double up to a cap, so an idle rank costs next to no CPU. The manager's cap is short: every
# worker waits on it, and a result it sees late is time lost on that worker; but not shorter
# than a hundredth of the shortest bundle in flight, since its wake-ups take CPU from the
# workers on a shared node.
POLL_MIN, WORKER_POLL_MAX, MANAGER_POLL_MAX = 1e-4, 5e-3, 1e-3
MANAGER_POLL_CAP = 0.02

#: The most tasks a bundle holds, however short they are.
MAX_BUNDLE = 1000
#: The default work in a bundle of short tasks, seconds by the cost model.
BUNDLE_SECONDS = 1.0


def bundle_size(cost, bundle_seconds=BUNDLE_SECONDS):
    """Tasks of ``cost`` seconds a full bundle holds (fewer near the end of a run)."""
    return max(1, min(MAX_BUNDLE, int(bundle_seconds // cost) if cost > 0 else MAX_BUNDLE))


class StopFlag:
    """Set by SIGINT, SIGTERM or SIGUSR1 (a cluster's time limit): hand out nothing more."""

    def __init__(self):
        self.reason = None
        self._previous = {}

    def install(self):
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handler)
        # A signal that came while the process was starting (campaign.signals) stops it now.
        self.reason = self.reason or early_reason()

    def uninstall(self):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handler(self, signum, frame):
        self.reason = signal.Signals(signum).name


def ignore_stop_signals():
    """Workers: the manager decides when to stop, and a worker finishes the bundle it has."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


class Backoff:
    """Sleeps between polls: POLL_MIN at first, doubling up to ``cap``; reset on a message."""

    def __init__(self, cap):
        self.cap = cap
        self.pause = POLL_MIN

    def sleep(self):
        time.sleep(self.pause)
        self.pause = min(self.cap, 2 * self.pause)

    def reset(self):
        self.pause = POLL_MIN


def _message(bundle):
    """What a worker needs of a bundle."""
    return {key: bundle[key] for key in ("tasks", "isolate", "timeout")}


class _Lane:
    """The pending tasks of one kind (positions into the todo), in order, and their cost."""

    def __init__(self, kind, cost, positions):
        self.kind, self.cost = kind, cost
        self.positions = positions
        self.next = 0

    def __len__(self):
        return len(self.positions) - self.next

    def take(self):
        k = int(self.positions[self.next])
        self.next += 1
        return k


class Manager:
    """Rank 0: hands out bundles, records outcomes, stops cleanly.

    Parameters
    ----------
    todo : run.Todo, the tasks to run, by size; they go out by cost, the longest first.
    record : callable(outcomes) storing a list of (kind, index, row, extra) outcomes at once
        (in the funnel path writing their rows first); raises OSError when it cannot.
    started : callable(tasks, rank) noting that the (index, row) tasks went to ``rank``.
    progress : Progress
    stop : StopFlag, installed by the caller for the whole run.
    deadline : time.time() by which every task must be finished, or None. No task is started
        that the cost model says would not finish in time, and once it has passed the tasks
        still in flight get ``grace`` to finish, as after a stop signal: the run ends by
        deadline + grace whether or not a signal reaches it (under Slurm, a launcher whose
        ranks are outside every job step, as Open MPI's mpirun on one node, gets none).
    grace : seconds in-flight tasks get to finish after a stop signal or the deadline.
    suspects : row indices to run first, isolated.
    bundle_seconds : a bundle holds tasks for about this long (0: one task per bundle).
    task_timeout, timeout_factor : a bundle may run ``max(task_timeout, timeout_factor x its
        estimate)`` seconds, the estimate scaled by the speed seen so far.
    """

    def __init__(self, todo, record, started, progress, stop, *, deadline=None,
                 grace=300.0, method="auto", suspects=(), bundle_seconds=BUNDLE_SECONDS,
                 task_timeout=600.0, timeout_factor=20.0):
        self.method = method
        self.todo = todo
        L, zero = todo.rows["L"], todo.rows["gamma"] == 0.0
        suspect = np.isin(todo.index, np.fromiter(suspects, dtype=np.int64))
        self.suspects = deque(int(k) for k in np.flatnonzero(suspect))
        # gamma = 0 has lanes of its own where the model gives it its own figure (the fast
        # method's uniform path), so that its tasks are neither costed nor timed as the others.
        self._apart = {}          # L: whether gamma = 0 has a figure of its own there
        lanes = []
        for size in np.unique(L)[::-1]:
            for uniform in (False, True) if self._zero_apart(int(size)) else (None,):
                mask = (L == size) & ~suspect
                if uniform is not None:
                    mask &= zero == uniform
                positions = np.flatnonzero(mask)
                if len(positions):
                    cost = expected_seconds(int(size), method, 0.0 if uniform else None)
                    lanes.append(_Lane((int(size), bool(uniform)), cost, positions))
        self.lanes = sorted(lanes, key=lambda lane: -lane.cost)     # the longest first
        self.record = record
        self.started = started
        self.progress = progress
        self.deadline = deadline
        self.grace = grace
        self.stop = stop
        self.bundle_seconds = bundle_seconds
        self.task_timeout = task_timeout
        self.timeout_factor = timeout_factor
        self.stopped_by = None
        self.abandoned = False    # a task was left running (grace over, or it hung)
        self.n_started = 0        # tasks handed out by this run
        self.too_long = None      # why not even one task fitted in the time limit, or None
        self.storage_error = None
        self.hung = []            # task ids of bundles given up as hung
        self._announced = False
        self._speed = {}          # kind: observed seconds per estimated second, of this run
        self._remaining = expected_cost(todo.rows, method)
        self._queued = self._remaining      # estimated seconds of the tasks not handed out
        self._spent = 0.0
        self._confirmed = set()   # row indices recorded by this run
        self.workers = 1

    # -- choices ---------------------------------------------------------------------------
    def _zero_apart(self, L):
        """campaign.tasks.zero_apart, once a size."""
        if L not in self._apart:
            self._apart[L] = zero_apart(L, self.method)
        return self._apart[L]

    def _kind(self, L, gamma):
        """What a task's estimate goes by: its size, and whether it is gamma = 0 where the
        model has a figure of its own for that (campaign.tasks.expected_seconds)."""
        return int(L), bool(gamma == 0.0) and self._zero_apart(int(L))

    def _cost(self, k):
        """Estimated seconds of todo position k."""
        row = self.todo.rows[k]
        return expected_seconds(int(row["L"]), self.method, float(row["gamma"]))

    def _speed_factor(self, kind=None):
        """Observed over estimated seconds for tasks of a kind (_kind: size, gamma = 0 or
        not): the median of this run's tasks of that kind. A kind not seen yet gets 1 (the
        cost model), or more where the kinds seen ran slower than it: tiny tasks that ran
        faster than the model's floor say nothing of a large one, and under a time limit a
        task started on a guess too low would not finish. None: the median over every kind
        seen (1 before any)."""
        seen = self._speed.get(kind) if kind is not None else None
        if seen:
            s = sorted(seen)
            return s[len(s) // 2]
        every = sorted(x for v in self._speed.values() for x in v)
        if not every:
            return 1.0
        median = every[len(every) // 2]
        return median if kind is None else max(1.0, median)

    def pending(self):
        return len(self.suspects) + sum(len(lane) for lane in self.lanes)

    def _next_bundle(self, bundle_seconds=None):
        """The next bundle to start ({"tasks", "isolate", "timeout", ...}), or None (and why).

        Suspects go first, isolated; then the longest tasks that fit the time left, followed
        by as many shorter ones as fill the bundle's share of the work.
        """
        left = None if self.deadline is None else self.deadline - time.time()
        if self.stop.reason:
            self.stopped_by = self.stopped_by or f"signal {self.stop.reason}"
            # A stop before the first hand-out (Slurm's warning may come while the ranks
            # start up) does not hide that no pending task would have fitted anyway.
            if left is not None and not self.n_started and self.pending():
                shortest = min(self._expect(k) for k in self._heads())
                if shortest > left:
                    self._no_fit(shortest, left)
            return None
        if self.storage_error:
            self.stopped_by = self.stopped_by or "the campaign's files cannot be written"
            return None
        if not self.pending():
            return None

        def fits(cost):
            return left is None or cost <= left

        target = self.bundle_seconds if bundle_seconds is None else bundle_seconds
        # Guided: never more than a share of what is left, so the last bundles spread over
        # every worker instead of one taking them all.
        target = min(target, self._queued * self._speed_factor() / (2 * self.workers))
        positions, cost = [], 0.0
        isolate = bool(self.suspects)
        if isolate:
            ready = [k for k in self.suspects if fits(self._expect(k))]
            if not ready:
                self._no_fit(min(self._expect(k) for k in self.suspects), left)
                return None
            positions = [ready[0]]
            self.suspects.remove(ready[0])
            cost = self._expect(ready[0])
        else:
            lanes = [lane for lane in self.lanes if len(lane)]
            each = {lane.kind: lane.cost * self._speed_factor(lane.kind) for lane in lanes}
            first = next((n for n, lane in enumerate(lanes) if fits(each[lane.kind])), None)
            if first is None:
                self._no_fit(min(each.values()), left)
                return None
            for lane in lanes[first:]:
                while len(lane) and len(positions) < MAX_BUNDLE:
                    more = each[lane.kind]
                    if positions and (cost + more > target or not fits(cost + more)):
                        break
                    positions.append(lane.take())
                    cost += more
                else:
                    continue
                break
        self._queued -= sum(self._cost(k) for k in positions)
        self.n_started += len(positions)
        timeout = max(self.task_timeout, self.timeout_factor * cost)
        bundle = {"tasks": [self.todo.item(k) for k in positions], "isolate": isolate,
                  "timeout": timeout, "positions": positions, "limit": timeout, "cost": cost}
        if isolate:
            # The worker kills each isolated task at its own limit: give it time to.
            bundle["limit"] = len(positions) * (timeout + 10.0)
        return bundle

    def _expect(self, k):
        """Expected seconds of todo position k, by the cost model and this run's speed."""
        row = self.todo.rows[k]
        return self._cost(k) * self._speed_factor(self._kind(row["L"], row["gamma"]))

    def _heads(self):
        """The todo positions that could go next: every suspect while there are any (they go
        first), else each lane's next."""
        if self.suspects:
            return list(self.suspects)
        return [lane.positions[lane.next] for lane in self.lanes if len(lane)]

    def _no_fit(self, shortest, left):
        self.stopped_by = self.stopped_by or "time limit (no pending task would finish in time)"
        if not self.n_started and not self.too_long:
            # Nothing fits even at the start: running again with the same time cannot help.
            k = min(self._heads(), key=self._cost)
            _, row = self.todo.item(k)
            self.too_long = (f"no pending task fits in the time limit ({max(0.0, left):.0f} s "
                             f"left): the shortest, {row['id'].decode()}, is estimated at "
                             f"{shortest:.2g} s; give the run more time (under Slurm, a "
                             "longer --time)")

    def record_outcomes(self, outcomes, **how):
        """Record a batch of outcomes at once; on a storage failure, stop handing out.
        ``how`` goes to the ``record`` callable (``write=True``: rows written here)."""
        fresh = [o for o in outcomes if o[1] not in self._confirmed]
        if not fresh or self.storage_error:
            return
        try:
            self.record(fresh, **how)
        except OSError as exc:
            self.storage_failed(exc)
            return
        for kind, index, row, _ in fresh:
            self._confirmed.add(index)
            est = expected_seconds(int(row["L"]), self.method, float(row["gamma"]))
            self._remaining -= est
            self._spent += est
            if kind == "done" and row["wall_time"] > 0:
                self._speed.setdefault(self._kind(row["L"], row["gamma"]), []).append(
                    float(row["wall_time"]) / est)
            self.progress.update(finished=kind == "done", failed=kind == "failed",
                                 remaining_cost=self._remaining, spent_cost=self._spent)

    def storage_failed(self, exc):
        """A result could not be made durable: stop handing out (a run again resumes)."""
        if not self.storage_error:
            why = exc if isinstance(exc, str) else f"{exc.strerror or exc} ({exc.filename})"
            self.storage_error = f"cannot write the campaign's files: {why}"
            self.progress.message(f"stopping: {self.storage_error}; the results not yet "
                                  "confirmed will be redone")

    def _stop_began(self, now):
        """Whether the run must stop handing out and wind down: a stop signal came, or the
        deadline has passed (which is noted as the reason, if nothing else was)."""
        if self.stop.reason:
            return True
        if self.deadline is not None and now >= self.deadline:
            self.stopped_by = self.stopped_by or "time limit reached"
            self._announce_stop()
            return True
        return False

    def _announce_stop(self):
        if self.stopped_by and not self._announced:
            self._announced = True
            self.progress.message(f"stopping: {self.stopped_by}; handing out no more tasks")

    def _started(self, bundle, rank):
        try:
            self.started(bundle["tasks"], rank)
        except OSError as exc:
            self.storage_failed(exc)

    # -- loops -----------------------------------------------------------------------------
    def run_inline(self, spec, layout):
        """One process: run every task here, in a thread, answering signals meanwhile.

        If the grace period runs out with a task still computing, or a task hangs, sets
        ``abandoned``: the caller must then close its files and leave with ``os._exit`` (the
        thread cannot be stopped, and a normal exit would wait for it).
        """
        pool = ThreadPoolExecutor(max_workers=1)
        try:
            while True:
                bundle = self._next_bundle(bundle_seconds=0.0)
                self._announce_stop()
                if bundle is None:
                    break
                self._started(bundle, 0)
                fut = pool.submit(run_bundle, _message(bundle), spec, layout, 0)
                began, stop_seen = time.time(), None
                while not wait([fut], timeout=0.2).done:
                    if stop_seen is None and self._stop_began(time.time()):
                        stop_seen = time.time()
                        self._next_bundle()  # records why we stop
                        self._announce_stop()
                    if stop_seen is not None and time.time() - stop_seen > self.grace:
                        self.progress.message(
                            f"grace period of {self.grace:g} s over; abandoning the task in "
                            "flight (it will be redone on resume)")
                        self.abandoned = True
                        return self.stopped_by
                    if time.time() - began > bundle["limit"] and not bundle["isolate"]:
                        self._give_up(bundle)
                        pool.shutdown(wait=False)       # its thread cannot be stopped
                        pool = ThreadPoolExecutor(max_workers=1)
                        self.abandoned = True
                        break
                    self.progress.tick()
                else:
                    self.record_outcomes(fut.result()["outcomes"])
        finally:
            pool.shutdown(wait=not self.abandoned)
        return self.stopped_by

    def _give_up(self, bundle):
        """A bundle ran past its limit: its tasks go out again, isolated (the culprit is then
        killed at its limit and recorded; its neighbours finish)."""
        ids = [row["id"].decode() for _, row in bundle["tasks"]]
        self.hung.extend(ids)
        self._queued += sum(self._cost(k) for k in bundle["positions"])
        shown = ", ".join(ids[:3]) + (", ..." if len(ids) > 3 else "")
        self.progress.message(
            f"a bundle of {len(ids)} task(s) ({shown}) "
            f"ran past its limit of {bundle['limit']:.0f} s; giving it up and running its "
            "tasks again, isolated")
        self.suspects.extend(bundle["positions"])

    def run_mpi(self, comm):
        """Rank 0 of several: feed the workers until the queue is empty or a stop.

        Returns why it stopped (None: the queue is done). Sets ``abandoned`` when a worker is
        left computing (a hung bundle, or the grace period over): the caller must then abort
        the job after recording the run's end, since that worker cannot join the close.
        """
        from mpi4py import MPI
        workers = list(range(1, comm.size))
        self.workers = len(workers)
        idle = list(workers)
        in_flight = {}            # worker -> (bundle, started at)
        lost = set()
        stop_seen = None
        status = MPI.Status()
        backoff = Backoff(MANAGER_POLL_MAX)
        outcomes = []
        while True:
            while idle:
                bundle = self._next_bundle()
                if bundle is None:
                    break
                w = idle.pop(0)
                comm.send(_message(bundle), dest=w, tag=TAG_TASK)
                in_flight[w] = (bundle, time.time())
                self._started(bundle, w)
            # Record outcomes only after the workers have their next bundles: the fsyncs
            # (and, in the funnel path, the writes) are then off their critical path.
            if outcomes:
                self.record_outcomes(outcomes)
                outcomes = []
            self._announce_stop()
            busy = [w for w in in_flight if w not in lost]
            if not busy and (self.stopped_by or not self.pending() or not idle):
                if self.pending() and not idle:
                    self.stopped_by = self.stopped_by or "every worker is stuck in a hung task"
                    self._announce_stop()
                break
            got = False
            while comm.iprobe(source=MPI.ANY_SOURCE, tag=TAG_RESULT, status=status):
                w = status.Get_source()
                msg = comm.recv(source=w, tag=TAG_RESULT)
                got = True
                in_flight.pop(w, None)
                lost.discard(w)
                idle.append(w)
                if msg["ioerror"]:
                    self.storage_failed(msg["ioerror"])
                else:
                    outcomes.extend(msg["outcomes"])
            if got:
                backoff.reset()
                continue
            if in_flight:
                shortest = min(b["cost"] for b, _ in in_flight.values())
                backoff.cap = min(MANAGER_POLL_CAP, max(MANAGER_POLL_MAX, shortest / 100))
            now = time.time()
            for w, (bundle, began) in list(in_flight.items()):
                if now - began > bundle["limit"] and w not in lost:
                    lost.add(w)
                    self._give_up(bundle)
            if stop_seen is None and self._stop_began(now):
                stop_seen = now
            if stop_seen is not None and now - stop_seen > self.grace and busy:
                self.progress.message(
                    f"grace period of {self.grace:g} s over with {len(busy)} bundle(s) "
                    "in flight; ending the run (they will be redone on resume)")
                self.abandoned = True
                return self.stopped_by
            backoff.sleep()
            self.progress.tick()
        for w in workers:
            if w not in lost:
                comm.send(None, dest=w, tag=TAG_TASK)
        if lost:
            self.abandoned = True
        return self.stopped_by
