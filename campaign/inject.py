"""Fault injection, for the tests of failure handling (and for trying it out by hand).

``FBMSWEEP_INJECT`` holds ``KIND:TASKS`` items separated by ``;``, where TASKS is a comma list
of task ids or ``*`` for every task. Each task that a worker is about to run looks up its
kind, in the worker's own process, before the simulator starts:

=============  ===============================================================================
raise          RuntimeError (the task fails; the campaign goes on)
systemexit     SystemExit(3), as a stray ``sys.exit`` in a library would
exit           ``os._exit(77)``: the process vanishes without a word
crash          SIGSEGV to the process, as a crashing C extension would
kill           SIGKILL to the process, as the kernel's out-of-memory killer would
hang           sleeps for ever
sleepSECONDS   sleeps SECONDS (a float), then runs the task as usual; the sleep counts in the
               task's ``wall_time``, as a task that long would (the run scales its cost
               model, and so its bundles, by what tasks took)
=============  ===============================================================================

Example: ``FBMSWEEP_INJECT="raise:L9-g0.0-r0;sleep0.2:*"``. A malformed value is ignored with a
warning on stderr, so that a typo cannot change a real campaign's results.
"""
from __future__ import annotations

import os
import re
import signal
import sys
import time

ENV = "FBMSWEEP_INJECT"
_KINDS = ("raise", "systemexit", "exit", "crash", "kill", "hang")
_SLEEP = re.compile(r"^sleep(\d+(?:\.\d*)?|\.\d+)$")
_warned = set()


def _rules(text):
    rules = []
    for item in filter(None, (part.strip() for part in text.split(";"))):
        kind, _, tasks = item.partition(":")
        if (kind not in _KINDS and not _SLEEP.match(kind)) or not tasks:
            if item not in _warned:
                _warned.add(item)
                print(f"fbm-campaign: warning: {ENV}: ignoring {item!r} (expected KIND:TASKS "
                      f"with KIND one of {', '.join(_KINDS)}, sleepSECONDS)", file=sys.stderr)
            continue
        rules.append((kind, {t.strip() for t in tasks.split(",")}))
    return rules


def inject(task_id, environ=None):
    """Do to the calling process what ``FBMSWEEP_INJECT`` asks for ``task_id``, if anything.
    Returns the seconds it slept (0.0 if it did not)."""
    slept = 0.0
    text = (os.environ if environ is None else environ).get(ENV, "")
    for kind, tasks in _rules(text):
        if task_id not in tasks and "*" not in tasks:
            continue
        m = _SLEEP.match(kind)
        if m:
            time.sleep(float(m.group(1)))
            slept += float(m.group(1))
        elif kind == "raise":
            raise RuntimeError(f"failure injected by {ENV}")
        elif kind == "systemexit":
            raise SystemExit(3)
        elif kind == "exit":
            os._exit(77)
        elif kind in ("crash", "kill"):
            os.kill(os.getpid(), signal.SIGSEGV if kind == "crash" else signal.SIGKILL)
            time.sleep(60)                # the signal is delivered at once; never reached
        elif kind == "hang":
            while True:
                time.sleep(3600)
    return slept
