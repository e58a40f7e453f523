"""Campaign files: validation naming the field, sampling determinism, expansion."""

from __future__ import annotations

import pytest
import yaml

from offboard import cli
from offboard.campaign.runner import make_tasks
from offboard.campaign.spec import NOMINAL_SAMPLE, CampaignError, load_campaign, parse_campaign

BASE = {"name": "t", "seed": 3, "missions": ["hover"], "controllers": ["l1", "pid"], "samples": 4,
        "parameters": {"mass_ratio": {"uniform": [0.8, 1.2]}}}


def _err(**changes) -> CampaignError:
    data = {**BASE, **changes}
    with pytest.raises(CampaignError) as e:
        parse_campaign(data, "x.yaml")
    return e.value


@pytest.mark.parametrize("changes,field,words", [
    ({"seed": "one"}, "seed", "integer"),
    ({"controllers": ["l1", "lqr"]}, "controllers[1]", "lqr"),
    ({"missions": ["no_such_mission"]}, "missions[0]", "no_such_mission"),
    ({"mode": "hardware"}, "mode", "simulate"),
    ({"parameters": {"mass_ratio": {"uniform": [1.2, 0.8]}}}, "parameters.mass_ratio.uniform", "low < high"),
    ({"parameters": {"mass_ratio": {"uniform": [0.1, 1.2]}}}, "parameters.mass_ratio.uniform[0]", "0.2"),
    ({"parameters": {"mass_ratio": {"gauss": [1, 0.1]}}}, "parameters.mass_ratio.gauss", "unknown distribution"),
    ({"parameters": {"mass_rato": 1.1}}, "parameters.mass_rato", "unknown parameter"),
    ({"parameters": {"loss": 0.1}}, "parameters.loss", "loopback"),
    ({"parameters": {"rate_hz": {"grid": []}}}, "parameters.rate_hz.grid", "non-empty"),
    ({"samples": 0}, "samples", ">= 1"),
    ({"failure": {"saturation_share": 2.0}}, "failure.saturation_share", "<= 1"),
    ({"sample": 4}, "sample", "unknown field"),
])
def test_broken_campaign_is_refused_naming_the_field(changes, field, words):
    e = _err(**changes)
    assert e.field == field
    assert words in str(e) and "x.yaml" in str(e)


def test_a_parameter_the_plant_cannot_take_is_refused(tmp_path):
    c = parse_campaign({**BASE, "parameters": {"kappa_omega_coupling": 0.1}}, "x.yaml")  # hover flies the SIH twin
    with pytest.raises(CampaignError) as e:
        make_tasks(c)
    assert e.value.field == "parameters.kappa_omega_coupling" and "px4_sih" in str(e.value)


def test_cli_refuses_a_broken_file_with_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({**BASE, "parameters": {"wind_mps": {"uniform": [0, 99]}}}))
    assert cli.main(["campaign", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "parameters.wind_mps.uniform[1]" in err and "30" in err
    assert not (tmp_path / "out").exists()
    p.write_text("name: [unclosed\n")
    assert cli.main(["campaign", str(p)]) == 2
    assert "not valid YAML" in capsys.readouterr().err


def test_samples_depend_on_seed_and_index_only():
    a = parse_campaign({**BASE, "parameters": {"mass_ratio": {"uniform": [0.8, 1.2]}, "wind_mps": {"uniform": [0, 5]}}})
    b = parse_campaign({**BASE, "parameters": {"wind_mps": {"uniform": [0, 5]}, "mass_ratio": {"uniform": [0.8, 1.2]}}})
    c = parse_campaign({**BASE, "seed": 4, "parameters": {"mass_ratio": {"uniform": [0.8, 1.2]},
                                                          "wind_mps": {"uniform": [0, 5]}}})
    assert [a.sample_values(s) for s in range(4)] == [b.sample_values(s) for s in range(4)]  # file order
    assert a.sample_values(2) != c.sample_values(2)
    assert a.sample_seed(2) == b.sample_seed(2) != a.sample_seed(3)
    assert a.sample_values(NOMINAL_SAMPLE) == {}
    # every controller flies the same sample with the same seed
    runs = a.runs()
    by_sample = {}
    for r in runs:
        by_sample.setdefault(r.sample, set()).add((tuple(sorted(r.values.items())), r.seed))
    assert all(len(v) == 1 for v in by_sample.values())


def test_grids_expand_as_a_product_times_samples():
    c = parse_campaign({**BASE, "samples": 2, "parameters": {
        "rate_hz": {"grid": [50, 100, 250]}, "A_t": {"linspace": [-40, -5, 4]}, "mass_ratio": {"uniform": [0.9, 1.1]}}})
    assert c.n_samples == 3 * 4 * 2 + 1 and c.n_runs == c.n_samples * 2
    pts = {(c.sample_values(s)["rate_hz"], c.sample_values(s)["A_t"]) for s in range(24)}
    assert len(pts) == 12
    assert len({r.run_id for r in c.runs()}) == c.n_runs


def test_shipped_campaigns_load_and_size():
    for name, lo, hi in (("tiny", 2, 20), ("paper_table1_mc", 200, 5000), ("envelope_sih", 200, 20000),
                         ("stability_sih", 20, 2000)):
        c = load_campaign(name)
        assert lo <= c.n_runs <= hi, (name, c.n_runs)
        make_tasks(c)  # every parameter applies to the missions' plants
