"""What a batch script asks between a time limit and the kill: how many tasks are done.

``fbm-campaign status SPEC --counts`` reads the spec and the manifest alone, and this module
imports neither h5py nor numba nor the simulator's kernels: a Python start and a read of the
manifest. jobs/slurm.sbatch decides from it in the time-limit teardown whether to requeue,
in the half of KillWait that its wait for the launcher leaves (docs/CLUSTER.md).
tests/test_launch.py checks what it imports.
"""
from __future__ import annotations

import os

from .errors import EXIT_FAILED_TASKS, EXIT_INCOMPLETE, EXIT_OK
from .manifest import manifest_path, read_events, task_events
from .spec import load_spec
from .tasks import spec_grid


def resolve(target):
    """(spec or None, campaign file path) from a SPEC.yaml or a FILE.h5 argument."""
    if target.endswith((".yaml", ".yml")):
        spec = load_spec(target)
        return spec, spec.output
    return None, target


def totals(target):
    """(done, failed, pending, total) of a SPEC's tasks (those the file does not have yet
    included) or of a FILE's rows.

    For a SPEC this reads the manifest alone, without checking a single checksum, so that it
    takes a moment even for a campaign of many gigabytes; a run verifies every row before it
    trusts it. A FILE is read, and its rows judged, as `status` judges them.
    """
    spec, path = resolve(target)
    if spec is None:
        from .report import counts_per_cell
        _, per_cell = counts_per_cell(target)
        done, failed, pending = (sum(c[k] for c in per_cell.values())
                                 for k in ("done", "failed", "pending"))
        return done, failed, pending, done + failed + pending
    last = task_events(read_events(manifest_path(path))) if os.path.exists(path) else {}
    kinds = [last.get(t.decode(), {}).get("event") for t in spec_grid(spec)["id"]]
    done, failed = kinds.count("done"), kinds.count("failed")
    return done, failed, len(kinds) - done - failed, len(kinds)


def completion_code(done, failed, pending, total):
    """The exit code of `status --check`: 0 complete, 3 tasks pending, 4 tasks failed."""
    return EXIT_INCOMPLETE if pending else (EXIT_FAILED_TASKS if failed else EXIT_OK)


def counts(target):
    """('DONE FAILED PENDING TOTAL', the matching exit code of `status --check`), for batch
    scripts; for a SPEC, from the manifest alone (see :func:`totals`)."""
    numbers = totals(target)
    return " ".join(str(n) for n in numbers), completion_code(*numbers)
