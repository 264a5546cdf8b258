"""Analysis of campaign files: the paper's figures and numbers, with honest error bars.

Reads files with plain h5py (never MPI).
"""
from .fits import (PeakFit, PowerLawFit, fit_powerlaw, fit_sigma_lnN, gls_strength,
                   peak_position, tau_mle)
from .fss import Collapse, collapse, quality
from .load import (CampaignFileError, load_histograms, load_maps, load_realizations,
                   open_campaign)
from .stats import bootstrap_ratio, summary

__all__ = ["CampaignFileError", "Collapse", "PeakFit", "PowerLawFit", "bootstrap_ratio",
           "collapse", "fit_powerlaw", "fit_sigma_lnN", "gls_strength", "load_histograms",
           "load_maps", "load_realizations", "open_campaign", "peak_position", "quality",
           "summary", "tau_mle"]
