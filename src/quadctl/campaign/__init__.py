"""Monte Carlo robustness campaigns: a scenario, distributions over what is uncertain and a list of controllers,
flown in chunks of vehicles with the batched engine on Dask, written to a resumable Parquet dataset.

::

    from quadctl.campaign import load_campaign, run_campaign, read_results, summarize
    c = load_campaign("robustness.toml")
    run_campaign(c, "out/")                      # LocalCluster on all cores; scheduler="serial" for no Dask
    print(summarize(read_results("out/"), c).text())

See ``docs/campaigns.md`` and :mod:`quadctl.campaign.spec` for the file layout.
"""

from quadctl.campaign.runner import (
    CampaignIncompleteError,
    CampaignRun,
    compare_rows,
    read_results,
    rerun_sample,
    run_campaign,
    run_chunk,
)
from quadctl.campaign.sampling import build_chunk, build_vehicle, noise_seed, sample_parameters
from quadctl.campaign.spec import (
    PARAMETERS,
    Campaign,
    CampaignError,
    CampaignSpec,
    campaign_from_dict,
    load_campaign,
)
from quadctl.campaign.summary import CampaignSummary, summarize, wilson_interval, write_summary

__all__ = [
    "PARAMETERS",
    "Campaign",
    "CampaignError",
    "CampaignIncompleteError",
    "CampaignRun",
    "CampaignSpec",
    "CampaignSummary",
    "build_chunk",
    "build_vehicle",
    "campaign_from_dict",
    "compare_rows",
    "load_campaign",
    "noise_seed",
    "read_results",
    "rerun_sample",
    "run_campaign",
    "run_chunk",
    "sample_parameters",
    "summarize",
    "wilson_interval",
    "write_summary",
]
