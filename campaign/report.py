"""What `plan`, `status` and `verify` report: read-only views of a spec, a file, a manifest."""
from __future__ import annotations

import json
import os
import socket
import time

import numpy as np

from .format import open_campaign_file, reading
from .manifest import Verdict, judge, lock_is_held, manifest_path, read_events, status_counts
from .progress import format_duration, progress_path
from .run import ASK_BYTES, ASK_CORE_HOURS, make_plan, new_cost
from .scheduler import BUNDLE_SECONDS, bundle_size
from .space import PER_ROW, bytes_text
from .store import TASK_DTYPE, Layout, read_table
from .tasks import (cost_model_text, expected_cost, expected_seconds, n_tasks, spec_grid,
                    zero_apart)
from .totals import completion_code, resolve, totals


def file_size_estimate(spec) -> int:
    """Bytes of the campaign file of a spec once every task exists (datasets are allocated
    in full when created), plus a small allowance for metadata."""
    layout = Layout(spec.maps, spec.stress)
    n_maps = len(spec.gammas) * spec.maps
    total = n_tasks(spec) * (TASK_DTYPE.itemsize + PER_ROW)
    total += sum(layout.nbytes(L, len(spec.gammas) * spec.realizations_at(L), n_maps)
                 for L in spec.Ls)
    return total + 32 * 1024                               # headers (measured)


def plan_text(spec) -> str:
    """The dry run: tasks total / done / pending, core-hours, file size, bundles."""
    plan = make_plan(spec)
    pending = len(plan.todo)
    cost = expected_cost(plan.todo.rows, spec.method)
    if spec.realizations_by_L:
        per_L = ", ".join(f"{R} at L = {L}" for L, R in zip(spec.Ls, spec.realizations_by_L))
        grid = f"{len(spec.gammas)} gamma x realizations ({per_L})"
    else:
        grid = f"{len(spec.gammas)} gamma x {len(spec.Ls)} L x {spec.realizations} realizations"
    lines = [
        f"campaign {spec.name}: {spec.output}",
        f"  grid: {grid} = {plan.total} tasks",
        f"  thresholds: {spec.disorder.describe()}",
        f"  done {plan.done}, failed {plan.failed}, pending {pending}"
        + (f" (of which {len(plan.redo)} to redo)" if plan.redo else ""),
        f"  estimated cost of the pending tasks: {cost / 3600:.3g} core-hours "
        f"({format_duration(cost)} on one core; cost model per realization: "
        f"{cost_model_text(spec.method)}, measured on a 2-core Xeon/EPYC)",
        f"  tasks per bundle (short tasks go out together, about {BUNDLE_SECONDS:g} s of work "
        "each; fewer near the end):",
    ]
    L, zero = plan.todo.rows["L"], plan.todo.rows["gamma"] == 0.0
    for size in np.unique(L)[::-1].tolist():
        at = L == size
        each, each0 = expected_seconds(size, spec.method), expected_seconds(size, spec.method, 0.0)
        # A line a size; two where gamma = 0 costs less (the fast method's own path).
        groups = ([(at & ~zero, each, ""), (at & zero, each0, " (gamma = 0)")]
                  if zero_apart(size, spec.method) else [(at, each, "")])
        for mask, c, note in groups:
            n = int(np.count_nonzero(mask))
            if n:
                lines.append(f"    L = {size:4d}: {n:6d} tasks x {c:8.3f} s = {n * c / 3600:.3g} "
                             f"core-hours, up to {bundle_size(c)} a bundle{note}")
    lines.append(f"  file size when complete: about {bytes_text(file_size_estimate(spec))}")
    cost, size = new_cost(spec, plan)
    if cost > ASK_CORE_HOURS * 3600 or size > ASK_BYTES:
        lines.append(f"  run asks for --yes: it adds {cost / 3600:.3g} core-hours and "
                     f"{bytes_text(size)} (more than {ASK_CORE_HOURS:g} core-hours or "
                     f"{bytes_text(ASK_BYTES)})")
    return "\n".join(lines)


def _running_eta(output):
    """One line on the current or last run, from its progress file and the lock."""
    try:
        with open(progress_path(output), encoding="utf-8") as fh:
            state = json.load(fh)
        age = time.time() - float(state["updated"])
        done, total = int(state["done"]), int(state["total"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not os.path.exists(output):
        return None                 # the file is gone: its last run says nothing of it now
    held = lock_is_held(output)
    if not state.get("running", False) or held is False:
        how = "ended" if not state.get("running", False) else "died"
        return f"not running (last run {how} {format_duration(age)} ago with {done}/{total} done)"
    if state.get("host") == socket.gethostname() and not _alive(state.get("pid")):
        return (f"not running (the run, pid {state.get('pid')} on this host, has died "
                f"{format_duration(age)} ago with {done}/{total} done)")
    if age > 120 and held is not True:
        return (f"not running (a run on {state['host']} stopped reporting "
                f"{format_duration(age)} ago)")
    return (f"running on {state['host']} (pid {state['pid']}): {done}/"
            f"{total} done, {state['tasks_per_minute']:.1f} tasks/min, ETA "
            f"{format_duration(state['eta_seconds'])} (updated {age:.0f} s ago)")


def _alive(pid):
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, TypeError, ValueError):
        return True
    return True


def counts_per_cell(target):
    """(campaign file path, {(gamma, L): {done, failed, pending}})."""
    spec, path = resolve(target)
    if spec is not None and not os.path.exists(path):
        grid = spec_grid(spec)
        return path, status_counts(grid["gamma"], grid["L"], Verdict())
    events = read_events(manifest_path(path))
    with open_campaign_file(path, "r", locking=False) as f:
        verdict = judge(f, events, path)
        with reading(path):
            table = read_table(f)
        return path, status_counts(table["gamma"], table["L"], verdict)


def completion(target) -> int:
    """Exit code of `status --check`: 0 complete, 3 tasks pending, 4 tasks failed.

    For a SPEC, the tasks of that spec, checked as a run would check them (checksums)."""
    spec, _ = resolve(target)
    if spec is not None:
        plan = make_plan(spec)
        return completion_code(plan.done, plan.failed, len(plan.todo), plan.total)
    return completion_code(*totals(target))


def status_text(target) -> str:
    """Per (gamma, L): done / failed / pending, and the ETA of a running campaign."""
    path, counts = counts_per_cell(target)
    Ls = sorted({L for _, L in counts})
    gammas = sorted({g for g, _ in counts})
    lines = [f"{path}: tasks done/total per (gamma, L); 'f' counts failed tasks",
             f"{'gamma':>8}" + "".join(f"{'L=' + str(L):>14}" for L in Ls)]
    tot = {"done": 0, "failed": 0, "pending": 0}
    for g in gammas:
        cells = []
        for L in Ls:
            c = counts.get((g, L))
            if c is None:
                cells.append(f"{'-':>14}")
                continue
            n = c["done"] + c["failed"] + c["pending"]
            cell = f"{c['done']}/{n}" + (f" {c['failed']}f" if c["failed"] else "")
            cells.append(f"{cell:>14}")
            for k in tot:
                tot[k] += c[k]
        lines.append(f"{g:8.4g}" + "".join(cells))
    lines.append(f"total: {tot['done']} done, {tot['failed']} failed, {tot['pending']} pending")
    eta = _running_eta(path)
    lines.append(eta if eta else "not running")
    return "\n".join(lines)


def verify_text(path):
    """Check every finished row against its checksum and the manifest. Returns (text, ok)."""
    events = read_events(manifest_path(path))
    with open_campaign_file(path, "r", locking=False) as f:
        verdict = judge(f, events, path)
        with reading(path):
            ids = f["tasks"]["id"][:]
    lines = [f"{path}: {len(verdict.done)} finished task(s) verified "
             f"(checksum and manifest agree), {len(verdict.failed)} failed, "
             f"{len(verdict.pending)} never run"]
    if verdict.redo:
        lines.append(f"{len(verdict.redo)} task(s) would be redone:")
        for i, why in sorted(verdict.redo.items()):
            lines.append(f"  {ids[i].decode('utf-8', 'replace')} (row {i}): {why}")
    else:
        lines.append("no task would be redone")
    return "\n".join(lines), not verdict.redo
