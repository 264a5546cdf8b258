"""The completion manifest: an append-only journal beside the campaign file, and resume.

One JSON object a line, fsync'd before the manager goes on: ``{"event": "done", "task": id,
"checksum": ...}`` after the task's rows are in the file, ``{"event": "failed", "task": id,
"error": ..., "traceback": ...}`` for a task that raised, and ``{"event": "run", ...}`` at the
start and end of every run. A torn last line (a kill mid-write) is ignored. The manifest, not
the file, is what says a task is finished: a row in the file that the manifest does not
confirm, or whose checksum no longer matches, is done again.
"""
from __future__ import annotations

import fcntl
import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .store import DONE, checksum, read_result, read_table


def manifest_path(output: str) -> str:
    return output + ".manifest"


class Manifest:
    """Appends events to the journal; every append is flushed and fsync'd."""

    def __init__(self, path: str):
        self.path = path
        self._fh = open(path, "a", encoding="utf-8")
        try:  # one manager per campaign; a dead manager's lock goes with its process
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.close()
            raise RuntimeError(f"{path} is locked: another fbm-campaign run is using this "
                               "campaign") from None
        except OSError:
            pass  # file systems without flock: run anyway
        # A kill mid-append can leave a torn last line: end it, so the next event stands alone.
        with open(path, "rb") as fh:
            size = fh.seek(0, os.SEEK_END)
            torn = False
            if size:
                fh.seek(size - 1)
                torn = fh.read(1) != b"\n"
        if torn:
            self._fh.write("\n")
            self._fh.flush()

    def append(self, event: str, **fields):
        fields = {"event": event, "time": time.time(), **fields}
        self._fh.write(json.dumps(fields, default=str) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self):
        self._fh.close()


def read_events(path: str) -> list[dict]:
    """Every complete event of a manifest, in order (none when the file does not exist)."""
    events = []
    try:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                try:
                    ev = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a torn line from a kill mid-write
                if isinstance(ev, dict) and "event" in ev:
                    events.append(ev)
    except FileNotFoundError:
        pass
    return events


def task_events(events) -> dict:
    """{task id: its last done/failed event}."""
    out = {}
    for ev in events:
        if ev["event"] in ("done", "failed") and "task" in ev:
            out[ev["task"]] = ev
    return out


@dataclass
class Verdict:
    """What resume makes of every task row of a campaign file."""

    done: list = field(default_factory=list)      # row indices confirmed finished
    failed: list = field(default_factory=list)    # row indices whose last attempt raised
    redo: dict = field(default_factory=dict)      # row index -> why a finished row is redone
    pending: list = field(default_factory=list)   # row indices never finished


def judge(f, events) -> Verdict:
    """Check every row of an open campaign file against the manifest and its checksum."""
    verdict = Verdict()
    table = read_table(f)
    last = task_events(events)
    for i, row in enumerate(table):
        ev = last.get(row["id"].decode())
        if ev is None:
            if row["status"] == DONE:
                verdict.redo[i] = "written but not confirmed in the manifest (in flight?)"
            else:
                verdict.pending.append(i)
        elif ev["event"] == "failed":
            if row["status"] == DONE:   # a retry wrote its row, then was killed unconfirmed
                verdict.redo[i] = "written by a retry but not confirmed in the manifest"
            else:
                verdict.failed.append(i)
        elif row["status"] != DONE:
            verdict.redo[i] = "confirmed in the manifest but its row is not in the file"
        else:
            stored = row["checksum"].decode()
            actual = checksum(*read_result(f, i, row))
            if stored != ev["checksum"] or actual != ev["checksum"]:
                verdict.redo[i] = (f"checksum mismatch (manifest {ev['checksum']}, "
                                   f"row {stored}, data {actual})")
            else:
                verdict.done.append(i)
    return verdict


def status_counts(table, verdict):
    """Per (gamma, L): counts of done / failed / pending (redo counts as pending)."""
    state = np.full(len(table), "pending", dtype=object)
    state[verdict.done] = "done"
    state[verdict.failed] = "failed"
    out = {}
    for row, s in zip(table, state):
        key = (float(row["gamma"]), int(row["L"]))
        c = out.setdefault(key, {"done": 0, "failed": 0, "pending": 0})
        c[s] += 1
    return out


