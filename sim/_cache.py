"""numba's compiled-code cache, kept in step with every source file of ``sim``.

``cache=True`` checks only the file a function is defined in: a kernel of ``fast.py`` that
calls into ``kernels.py`` keeps its cached machine code, with the old callee compiled in, after
``kernels.py`` alone changes (a ``git pull`` on an editable install does exactly that). So the
cache of ``sim`` is keyed by a hash of all its sources (and of the numba and Python versions):
when the hash changes, every cached function of ``sim`` is dropped and compiled afresh.

In a writable package folder the cache lives where numba puts it (``sim/__pycache__``) with the
hash in a stamp file beside it, checked under a lock so that MPI ranks starting together agree.
Where the package folder is read-only, or ``NUMBA_CACHE_DIR`` is set, numba is pointed at a
folder named by the hash (``~/.cache/fbmsweep/numba-HASH``, or ``$NUMBA_CACHE_DIR/numba-HASH``),
which must happen before numba meets the first kernel: numba picks a function's cache folder
when the function is decorated. So every module of ``sim`` that defines a kernel calls
:func:`before_kernels` above its first decorator (``import sim`` alone loads no kernel).
"""
from __future__ import annotations

import fcntl
import glob
import hashlib
import os
import platform

_HERE = os.path.dirname(os.path.abspath(__file__))


def sources_digest() -> str:
    """SHA-256 of every source file of sim (name and text), numba and Python versions."""
    import numba
    h = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(_HERE, "*.py"))):
        h.update(os.path.basename(path).encode())
        with open(path, "rb") as fh:
            h.update(fh.read())
    h.update(numba.__version__.encode())
    h.update(platform.python_version().encode())
    return h.hexdigest()


_in_step = False


def before_kernels():
    """:func:`keep_cache_in_step`, once a process."""
    global _in_step
    if not _in_step:
        keep_cache_in_step()
        _in_step = True


def keep_cache_in_step():
    """Drop numba's cached code of sim if any source of sim changed since it was compiled."""
    digest = sources_digest()
    if os.environ.get("NUMBA_CACHE_DIR"):
        _elsewhere(digest)          # the user's cache folder, one subfolder per hash
        return
    folder = os.path.join(_HERE, "__pycache__")
    try:
        os.makedirs(folder, exist_ok=True)
        lock = open(os.path.join(folder, "fbmsweep-numba.lock"), "a")
    except OSError:
        _elsewhere(digest)
        return
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        stamp = os.path.join(folder, "fbmsweep-numba.sha256")
        try:
            with open(stamp, encoding="ascii") as fh:
                if fh.read().strip() == digest:
                    return
        except OSError:
            pass
        for path in glob.glob(os.path.join(folder, "*.nbi")) + glob.glob(
                os.path.join(folder, "*.nbc")):
            try:
                os.remove(path)
            except OSError:
                pass
        with open(stamp + ".tmp", "w", encoding="ascii") as fh:
            fh.write(digest + "\n")
        os.replace(stamp + ".tmp", stamp)


def _elsewhere(digest):
    from numba.core import config
    if os.environ.get("NUMBA_CACHE_DIR"):
        base = os.environ["NUMBA_CACHE_DIR"]
    else:
        base = os.path.join(os.path.expanduser("~"), ".cache", "fbmsweep")
    config.CACHE_DIR = os.path.join(base, f"numba-{digest[:16]}")
