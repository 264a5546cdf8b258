"""The completion manifest: an append-only journal beside the campaign file, the campaign's
lock, and resume.

One JSON object a line. ``{"event": "done", "task": id, "checksum": ...}`` after the task's rows
are in the file and synced, ``{"event": "failed", "task": id, "error": ..., "kind": ...}`` for a
task that raised, timed out, or whose process died, ``{"event": "run", "phase": "start"|"end"}``
around every run; these are fsync'd before the manager goes on. ``{"event": "started", "task":
id}`` when a task is handed out is only flushed (it survives the death of the process, which is
what it is for, not necessarily that of the machine).

A kill mid-append leaves a torn last line; the next run ends it and writes a ``{"event":
"torn"}`` line after it, so a torn line is never mistaken for damage. Any other line that is not
a complete event is damage, and every reader refuses the manifest with one line naming it: the
manifest, not the file, is what says a task is finished, and a row in the file that it does not
confirm, or whose checksum no longer matches, is done again.

The lock is a separate file, ``NAME.h5.lock``, never renamed or removed, and taken before
anything else is read or renamed: one run per campaign.
"""
from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import CampaignError
from .trace import trace

#: Runs that may end abnormally with a task in flight before the task is recorded as failed.
MAX_DEATHS = 2


def manifest_path(output: str) -> str:
    return output + ".manifest"


def lock_path(output: str) -> str:
    return output + ".lock"


class ManifestError(CampaignError):
    """A manifest line that is neither a complete event nor a torn last line."""


class CampaignLock:
    """The lock of one campaign (flock on ``NAME.h5.lock``), held by a run from its start to
    its end; a dead run's lock goes with its process."""

    def __init__(self, output: str):
        self.path = lock_path(output)
        self._fh = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.seek(0)
            holder = self._fh.read().strip() or "another process"
            self._fh.close()
            raise CampaignError(f"{output} is locked: another fbm-campaign run ({holder}) is "
                                "using this campaign; wait for it, or stop it") from None
        except OSError:
            pass  # file systems without flock: run anyway (docs/CLUSTER.md)
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(f"pid {os.getpid()} on {socket.gethostname()} since "
                       f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n")
        self._fh.flush()

    def release(self):
        self._fh.close()


def lock_is_held(output: str):
    """True if a run holds the campaign's lock, False if not, None if it cannot be told."""
    try:
        with open(lock_path(output), encoding="utf-8") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
            return False
    except OSError:
        return None


class Manifest:
    """Appends events to the journal; every essential append is flushed and fsync'd."""

    def __init__(self, path: str):
        self.path = path
        self._fh = open(path, "ab")
        # A kill mid-append can leave a torn last line: end it, and say so, so that the next
        # event stands alone and readers know the line before is not damage.
        with open(path, "rb") as fh:
            size = fh.seek(0, os.SEEK_END)
            torn = False
            if size:
                fh.seek(size - 1)
                torn = fh.read(1) != b"\n"
        if torn:
            self._fh.write(b"\n")
            self.append("torn", note="the line above was cut short by a kill and is ignored")

    def append(self, event: str, sync=True, **fields):
        self.append_many([(event, fields)], sync=sync)

    def append_many(self, events, sync=True):
        """Append (event, fields) pairs in one write and (with ``sync``) one fsync."""
        now = time.time()
        text = "".join(json.dumps({"event": event, "time": now, **fields}, default=str) + "\n"
                       for event, fields in events)
        for event, fields in events:
            if event == "done":
                trace("confirm", fields.get("row"))
        self._fh.write(text.encode())
        self._fh.flush()
        if sync:
            os.fsync(self._fh.fileno())

    def close(self):
        self._fh.close()


_REQUIRED = {"done": ("task", "checksum"), "failed": ("task",), "run": ("phase",)}


def _parse(raw):
    """The event of one line, or the reason it is not one."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"not UTF-8 (byte 0x{raw[exc.start]:02x} at column {exc.start + 1})"
    try:
        ev = json.loads(text)
    except ValueError:
        return None, "not a JSON object"
    if not isinstance(ev, dict) or not isinstance(ev.get("event"), str):
        return None, "not an event (no \"event\" field)"
    for key in _REQUIRED.get(ev["event"], ()):
        if not isinstance(ev.get(key), str):
            return None, f"a {ev['event']!r} event without a {key!r} string"
    if ev["event"] == "started" and not (isinstance(ev.get("tasks"), list) and all(
            isinstance(t, str) for t in ev["tasks"])):
        return None, "a 'started' event without a 'tasks' list"
    return ev, None


def read_events(path: str) -> list[dict]:
    """Every complete event of a manifest, in order (none when the file does not exist).

    Raises ManifestError for a damaged line: one that is not a complete event and is neither
    the last line nor a torn line that a later run ended (marked by a "torn" event after it).
    """
    try:
        with open(path, "rb") as fh:
            lines = fh.read().split(b"\n")
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise ManifestError(f"{path}: cannot read the manifest ({exc.strerror})") from None
    if lines and lines[-1] == b"":
        lines.pop()
    parsed = [_parse(raw) for raw in lines]
    events = []
    for k, (ev, why) in enumerate(parsed):
        if ev is not None:
            events.append(ev)
            continue
        last = k == len(parsed) - 1
        marked = not last and parsed[k + 1][0] is not None and parsed[k + 1][0]["event"] == "torn"
        if not (last or marked):
            raise ManifestError(
                f"{path}:{k + 1}: damaged manifest line ({why}). The manifest records which "
                "tasks are finished: restore it from a copy, or delete that line (a task it "
                "confirmed is then done again); nothing was changed")
    return events


def task_events(events) -> dict:
    """{task id: its last done/failed event}."""
    out = {}
    for ev in events:
        if ev["event"] in ("done", "failed"):
            out[ev["task"]] = ev
    return out


def deaths(events, last_run_over=True) -> dict:
    """{task id: (n, started event)}: how many runs ended abnormally (a start event without
    an end) while the task was in flight, since its last outcome, and where it last ran.

    ``last_run_over``: whether the last run in the manifest is over (a run holding the lock
    knows it is); if not, it may still be running and does not count.
    """
    count = {}
    in_flight = None          # task id -> started event, for the run being read

    def died():
        for task, ev in in_flight.items():
            n, _ = count.get(task, (0, None))
            count[task] = (n + 1, ev)

    for ev in events:
        kind = ev["event"]
        if kind == "run" and ev.get("phase") == "start":
            if in_flight is not None:
                died()
            in_flight = {}
        elif kind == "run" and ev.get("phase") == "end":
            in_flight = None
        elif kind == "started" and in_flight is not None:
            for task in ev["tasks"]:
                in_flight[task] = ev
        elif kind in ("done", "failed"):
            count.pop(ev["task"], None)
            if in_flight is not None:
                in_flight.pop(ev["task"], None)
    if in_flight is not None and last_run_over:
        died()
    return count


@dataclass
class Verdict:
    """What resume makes of every task row of a campaign file."""

    done: list = field(default_factory=list)      # row indices confirmed finished
    failed: list = field(default_factory=list)    # row indices whose last attempt failed
    redo: dict = field(default_factory=dict)      # row index -> why a finished row is redone
    pending: list = field(default_factory=list)   # row indices never finished


def judge(f, events, path="campaign file") -> Verdict:
    """Check every row of an open campaign file against the manifest and its checksum."""
    # Here, not at the top: the rest of this module reads the manifest alone, and a batch
    # script's `status --counts` imports it without h5py and numba (campaign/totals.py).
    from .format import reading
    from .store import DONE, checksum, read_result, read_table
    verdict = Verdict()
    last = task_events(events)
    with reading(path):
        table = read_table(f)
        for i, row in enumerate(table):
            ev = last.get(row["id"].decode("utf-8", "replace"))
            if ev is None:
                if row["status"] == DONE:
                    verdict.redo[i] = "written but not confirmed in the manifest (in flight?)"
                else:
                    verdict.pending.append(i)
            elif ev["event"] == "failed":
                if row["status"] == DONE:  # a retry wrote its row, then was killed unconfirmed
                    verdict.redo[i] = "written by a retry but not confirmed in the manifest"
                else:
                    verdict.failed.append(i)
            elif row["status"] != DONE:
                verdict.redo[i] = "confirmed in the manifest but its row is not in the file"
            else:
                stored = row["checksum"].decode("utf-8", "replace")
                actual = checksum(*read_result(f, i, row))
                if stored != ev["checksum"] or actual != ev["checksum"]:
                    verdict.redo[i] = (f"checksum mismatch (manifest {ev['checksum']}, "
                                       f"row {stored}, data {actual})")
                else:
                    verdict.done.append(i)
    return verdict


def status_counts(gamma, L, verdict):
    """Per (gamma, L): counts of done / failed / pending (redo counts as pending), for rows
    with these gamma and L arrays."""
    state = np.zeros(len(L), dtype=np.int8)          # 0 pending, 1 done, 2 failed
    state[verdict.done] = 1
    state[verdict.failed] = 2
    cells, inverse = np.unique(np.stack([np.asarray(gamma, float), np.asarray(L, float)]),
                               axis=1, return_inverse=True)
    inverse = inverse.reshape(-1)
    out = {}
    for c, (g, size) in enumerate(cells.T):
        n = np.bincount(state[inverse == c], minlength=3)
        out[(float(g), int(size))] = {"done": int(n[1]), "failed": int(n[2]),
                                      "pending": int(n[0])}
    return out
