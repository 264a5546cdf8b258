"""The signals that stop a run, caught from the first line of ``fbm-campaign run``.

Under Slurm the warning before the time limit (``--signal=USR1@LEAD``) may come up to a minute
earlier than asked ("due to the resolution of event handling", sbatch(1)), so a short or
requeued allocation can be signalled while the ranks are still starting: importing numba,
MPI_Init, reading the spec. SIGUSR1 and SIGTERM would kill a process then (exit 138 or 143)
and the batch script would see a crash. :func:`catch_early` notes them instead; the run's
:class:`campaign.scheduler.StopFlag` takes the note over and stops at once, cleanly.
Kept free of heavy imports so that it can run first.
"""
import signal

#: Signals that stop a run gracefully: Ctrl-C, a kill or a cluster's time-limit teardown, and
#: SIGUSR1, the warning jobs/slurm.sbatch asks Slurm for before the limit (Slurm's notice of a
#: SIGTERM to a step reads "*** STEP ... CANCELLED ***", which the step is not).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)

_early = []


def _note(signum, frame):
    _early.append(signal.Signals(signum).name)


def catch_early():
    """Note the stop signals that arrive before the run installs its own handlers."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _note)


def early_reason():
    """The name of the first stop signal caught early, or None (and forget it)."""
    reason = _early[0] if _early else None
    _early.clear()
    return reason
