"""Reading campaign files (plain h5py, never MPI) into pandas and numpy."""
from __future__ import annotations

import numpy as np
import pandas as pd

from campaign.format import open_campaign_file, reading
from campaign.store import DONE

_COLUMNS = ["gamma", "L", "N", "realization", "seed", "sigma_c", "broken_fraction",
            "n_avalanches", "final_avalanche_size", "largest_avalanche", "m0", "m1", "m2",
            "largest_cluster", "method", "lrow", "map_row", "wall_time"]
HISTOGRAMS = {"avalanche_size": "avalanche_size_hist",
              "avalanche_lifetime": "avalanche_lifetime_hist",
              "cluster_size": "cluster_size_hist"}


class CampaignFileError(ValueError):
    """A file that cannot be analysed: not a campaign file, unreadable, or without results."""


def open_campaign(path):
    """Open a campaign file read-only, with one clear error for anything else."""
    return open_campaign_file(path, "r", error=CampaignFileError, locking=False)


def campaign_attr(path, key, default=None):
    """One root attribute of a campaign file (e.g. ``rho``), or ``default``."""
    with open_campaign(path) as f, reading(path, CampaignFileError):
        value = f.attrs.get(key, default)
    return value.item() if isinstance(value, np.generic) else value


def campaign_disorder(path):
    """The threshold distribution of a campaign file (``sim.Disorder``), from its root
    attributes; files made before uniform thresholds existed are Weibull."""
    import sim
    with open_campaign(path) as f, reading(path, CampaignFileError):
        attrs = {k: f.attrs[k] for k in ("distribution", "rho", "sigma0", "low", "high")
                 if k in f.attrs}
    attrs = {k: v.item() if isinstance(v, np.generic) else v for k, v in attrs.items()}
    dist = attrs.get("distribution", "weibull")
    dist = dist.decode() if isinstance(dist, bytes) else dist
    try:
        return sim.Disorder(dist, **{k: float(attrs[k]) for k in sim.disorder.PARAMETERS.get(
            dist, ()) if k in attrs})
    except ValueError as exc:
        raise CampaignFileError(f"{path}: its threshold distribution cannot be read: {exc}") \
            from None


def load_realizations(path) -> pd.DataFrame:
    """One row per finished task: gamma, L, N, realization, seed, sigma_c, broken_fraction,
    n_avalanches, final_avalanche_size, largest_avalanche, m0, m1, m2, largest_cluster,
    method (and lrow, map_row, wall_time, which locate and time the task). Sorted by (L, gamma,
    realization). Raises CampaignFileError if no task is finished."""
    with open_campaign(path) as f, reading(path, CampaignFileError):
        table = f["tasks"][:]
    done = table[table["status"] == DONE]
    if len(done) == 0:
        raise CampaignFileError(f"{path}: no finished task yet (run `fbm-campaign status`)")
    have = done.dtype.names
    df = pd.DataFrame({c: done[c] for c in _COLUMNS if c in have})
    # files written before the fast method existed have no method column: all direct
    df["method"] = (df["method"].str.decode("ascii") if "method" in have else "direct")
    df["N"] = df["L"].astype(np.int64) ** 2
    df["L"] = df["L"].astype(np.int64)
    df["realization"] = df["realization"].astype(np.int64)
    return df[_COLUMNS].sort_values(["L", "gamma", "realization"]).reset_index(drop=True)


def _merge_pairs(pairs):
    """(values, counts) of a stack of (value, count) pairs, zero-count padding dropped."""
    pairs = pairs.reshape(-1, 2)
    pairs = pairs[pairs[:, 1] > 0]
    values, inverse = np.unique(pairs[:, 0], return_inverse=True)
    return values, np.bincount(inverse, weights=pairs[:, 1]).astype(np.int64)


def load_histograms(path, kind="avalanche_size", df=None) -> dict:
    """{(gamma, L): (values, counts)} summed over the finished realizations of each (gamma, L).

    ``kind`` is ``avalanche_size`` (s, the catastrophic avalanche excluded),
    ``avalanche_lifetime`` (T) or ``cluster_size`` (s_c just before failure: n(s_c)).
    """
    if kind not in HISTOGRAMS:
        raise ValueError(f"kind must be one of {sorted(HISTOGRAMS)}, got {kind!r}")
    df = load_realizations(path) if df is None else df
    out = {}
    with open_campaign(path) as f, reading(path, CampaignFileError):
        for (gamma, L), group in df.groupby(["gamma", "L"]):
            rows = np.sort(group["lrow"].to_numpy())
            pairs = f[f"L{L}/{HISTOGRAMS[kind]}"][rows]
            out[(float(gamma), int(L))] = _merge_pairs(pairs)
    return out


def load_maps(path, gamma, L, df=None) -> list:
    """The broken-fiber maps (bool, [y, x]) kept for (gamma, L), by realization."""
    df = load_realizations(path) if df is None else df
    sel = df[(df["gamma"] == gamma) & (df["L"] == L) & (df["map_row"] >= 0)]
    with open_campaign(path) as f, reading(path, CampaignFileError):
        if f"L{L}/broken_maps" not in f:
            return []
        return [f[f"L{L}/broken_maps"][int(r)].astype(bool)
                for r in sel.sort_values("realization")["map_row"]]
