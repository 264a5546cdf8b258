"""The command line's contract: its exit codes, and the error of a campaign that cannot run.

Nothing but the standard library, so that what a batch script asks between a time limit and
the kill (``status --counts``) and what ``main`` needs before it knows the command cost no
imports of weight.
"""

EXIT_OK = 0            # every task of the spec is done
EXIT_ERROR = 1         # the run itself broke
EXIT_USAGE = 2         # bad spec or arguments; nothing was written
EXIT_INCOMPLETE = 3    # stopped early (signal, time limit, storage): run again to resume
EXIT_FAILED_TASKS = 4  # finished, but some tasks failed: see status, run --retry-failed
EXIT_TOO_LONG = 5      # no pending task fits in --time-limit, so none started: needs more time


class CampaignError(RuntimeError):
    """A campaign that cannot run as asked (the message says why); nothing was written."""
