"""Robustness campaigns: many flights over an uncertainty set, on one machine or a Dask cluster.

    offboard campaign CAMPAIGN.yaml [--workers N] [--scheduler tcp://HOST:PORT] [--out DIR] [--resume]

Floor 4 of the layout: it drives :mod:`offboard.simulate` (and, in loopback mode, the ``offboard fly``
command as a subprocess) and reads missions with :mod:`offboard.mission`; the report's stability region
uses :mod:`offboard.design`. See docs/campaigns.md. Needs the ``campaign`` extra (pyarrow; distributed
for ``--scheduler``); the names below are imported on first use, so ``offboard --help`` works without it.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CampaignResult": "campaign", "CampaignStateError": "campaign", "run_campaign": "campaign",
    "write_report": "report", "load_frame": "results", "load_rows": "results",
    "PARAMETERS": "spec", "Campaign": "spec", "CampaignError": "spec", "load_campaign": "spec",
    "parse_campaign": "spec",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{mod}", __name__), name)
