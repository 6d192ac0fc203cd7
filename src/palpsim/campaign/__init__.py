"""Indentation and palpation campaigns: TOML spec -> trials (own seeds) -> HDF5 dataset.

Public API:

- :func:`load_campaign`, :class:`CampaignSpec`, :class:`RecordSpec`, :class:`Campaign`,
  :class:`TrialSpec`, :class:`CampaignConfigError`, :data:`ExistingFile`;
- :func:`register_trial_kind`, :class:`TrialParams`, :class:`TrialResult`,
  :class:`TrialContext`, :func:`get_trial_kind`, :func:`trial_kinds`;
- :func:`run_campaign`, :class:`RunReport`;
- :class:`Dataset` (``Dataset.from_campaign(path)``: the one loader of campaign results),
  :class:`TrialRecord`;
- :func:`read_trial`, :class:`TrialData`, :func:`read_index`, :func:`read_manifest`;
- :func:`trial_seed`.
"""

from .dataset import Dataset, TrialRecord
from .seeding import trial_seed
from .spec import Campaign, CampaignConfigError, CampaignSpec, ExistingFile, RecordSpec, TrialSpec, load_campaign
from .store import TrialData, read_index, read_manifest, read_trial
from .trials import TrialContext, TrialParams, TrialResult, get_trial_kind, register_trial_kind, trial_kinds


def __getattr__(name):  # the runner pulls in concurrent.futures/tqdm only when used
    if name in ("run_campaign", "RunReport"):
        from . import runner

        return getattr(runner, name)
    raise AttributeError(name)


__all__ = [
    "Campaign", "CampaignConfigError", "CampaignSpec", "ExistingFile", "RecordSpec", "TrialSpec", "load_campaign",
    "TrialContext", "TrialParams", "TrialResult", "get_trial_kind", "register_trial_kind", "trial_kinds",
    "run_campaign", "RunReport", "Dataset", "TrialRecord", "TrialData", "read_index", "read_manifest", "read_trial", "trial_seed",
]
