"""What a campaign file is: its format marker and version, the campaign it belongs to, and one
clear error for a file that is not one, or is damaged.

Plain h5py, no MPI: ``analysis`` reads files through these too. Every check here only reads;
a run calls them before it writes anything, so a refused file is left exactly as it was.
"""
from __future__ import annotations

from contextlib import contextmanager

import h5py
import numpy as np

from .errors import CampaignError
from .store import FORMAT, FORMAT_VERSION


# What h5py raises when a file's metadata is damaged: a missing or unreadable object
# (KeyError, OSError), a bad header or type (ValueError, TypeError, RuntimeError), a short
# read (IndexError), a mangled string attribute (UnicodeDecodeError, a ValueError).
_DAMAGE = (OSError, KeyError, ValueError, TypeError, RuntimeError, IndexError)


@contextmanager
def reading(path, error=CampaignError):
    """Turn what h5py raises while reading a damaged file into one ``error`` naming it."""
    try:
        yield
    except error:
        raise
    except _DAMAGE as exc:
        raise error(f"{path}: the campaign file is damaged and cannot be read "
                    f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); nothing "
                    "was changed. Restore it from a copy, or move it aside to start the "
                    "campaign afresh") from None


def open_campaign_file(path, mode="r", error=CampaignError, **kwargs):
    """Open a campaign file, with a clear error for anything that is not one."""
    try:
        f = h5py.File(path, mode, **kwargs)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: not a readable HDF5 file ({exc})") from None
    try:
        with reading(path, error):
            marked = f.attrs.get("format") == FORMAT
            marked = marked and isinstance(f.get("tasks"), h5py.Dataset)
    except error:
        f.close()
        raise
    if not marked:
        f.close()
        raise error(f"{path}: not an fbmsweep campaign file (no format={FORMAT!r} "
                    "attribute or no task table)")
    return f


def check_structure(f, path):
    """Read every object header, dataset shape and root attribute of the file, so that damage
    anywhere in its metadata is found before a run writes to it."""
    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            obj.shape, obj.dtype, obj.chunks
        dict(obj.attrs)

    with reading(path):
        dict(f.attrs)
        f.visititems(visit)


def check_format_version(f, path):
    """Refuse to add to a file of another format version (status and verify read all)."""
    version = f.attrs.get("format_version")
    if version != FORMAT_VERSION:
        raise CampaignError(
            f"{path}: written in campaign format version {version}, this fbmsweep writes "
            f"version {FORMAT_VERSION}; finish it with the fbmsweep that started it, or "
            "write to a new output file (status, verify and the analysis read both)")


def _attr(f, key):
    have = f.attrs.get(key)
    if isinstance(have, np.generic):
        have = have.item()
    if isinstance(have, bytes):
        have = have.decode("utf-8", "replace")
    return have


def check_identity(f, spec):
    """Refuse a spec of another campaign, or one whose seed, model or record options differ
    from the file's: its finished tasks would mean something else."""
    name = _attr(f, "name")
    if name is not None and name != spec.name:
        raise CampaignError(
            f"{spec.output} belongs to campaign {name!r}, and this spec is {spec.name!r}: "
            "write to a new output file, or give the spec the file's name")
    diffs = []
    for key, want in spec.meaning().items():
        have = _attr(f, key)
        if have != want:
            diffs.append(f"{key}: file {have!r}, spec {want!r}")
    if diffs:
        raise CampaignError(
            f"{spec.output} was made with other settings ({'; '.join(diffs)}). Its finished "
            "tasks would mean something else under this spec: write to a new output file, "
            "or restore those settings.")
