"""The report's table of where the 2x criterion fails, with the derived thrust demand."""

from __future__ import annotations

from offboard.campaign.report import where_it_fails, with_thrust_demand


def _run(i: int, mass: float, kv: float | None) -> dict:
    return {"run_id": f"m/{i:05d}/l1", "p_mass_ratio": mass, "p_kappa_v_ratio": kv}


def test_thrust_demand_is_mass_over_kappa_v_and_only_when_both_vary():
    runs = [_run(0, 1.2, 0.6), _run(1, 0.8, 1.0), _run(2, 1.0, None)]
    out, cols = with_thrust_demand(runs, ["p_mass_ratio", "p_kappa_v_ratio"])
    assert cols[-1] == "thrust_demand"
    assert [r["thrust_demand"] for r in out] == [2.0, 0.8, None]
    assert "thrust_demand" not in runs[0]  # the inputs are not modified
    same, cols1 = with_thrust_demand(runs, ["p_mass_ratio"])
    assert same is runs and cols1 == ["p_mass_ratio"]


def test_the_failing_bins_include_the_thrust_demand_row():
    # eight runs; the four with the highest mass / kappa_v fail
    runs = [_run(i, m, k) for i, (m, k) in enumerate([(0.7, 1.3), (0.8, 1.2), (0.9, 1.1), (1.0, 1.0),
                                                      (1.1, 0.9), (1.2, 0.8), (1.3, 0.7), (1.4, 0.6)])]
    failing = runs[4:]
    lines = where_it_fails(failing, runs, ["p_mass_ratio", "p_kappa_v_ratio"], bins=2)
    assert len(lines) == 3
    demand = lines[-1]
    assert demand.startswith("| thrust_demand (mass_ratio / kappa_v_ratio) |")
    lo, hi = demand.split(" · ")
    assert lo.endswith(": 0/4") and hi.rstrip(" |").endswith(": 4/4")
