"""Shared helpers of the campaign tests: a copy of the tiny campaign that can be edited."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from offboard.campaign.spec import CAMPAIGN_DIR

TIMING = ("cpu_s", "wall_s", "worker")


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Rows equal in everything but the timing and worker columns."""
    if [r["run_id"] for r in a] != [r["run_id"] for r in b]:
        return False
    return all(x[k] == y[k] for x, y in zip(a, b) for k in x if k not in TIMING)


@pytest.fixture
def tiny_file(tmp_path: Path):
    """Write a campaign file (tiny's content updated with ``changes``) next to a copy of its mission."""

    def make(**changes) -> Path:
        data = yaml.safe_load((CAMPAIGN_DIR / "tiny.yaml").read_text())
        data.update(changes)
        (tmp_path / "hop_sih.yaml").write_text((CAMPAIGN_DIR / "hop_sih.yaml").read_text())
        p = tmp_path / "campaign.yaml"
        p.write_text(yaml.safe_dump(data))
        return p

    return make
