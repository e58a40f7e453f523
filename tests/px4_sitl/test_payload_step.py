"""The paper's claim on a real autopilot: a payload step on PX4 v1.15.2 SITL SIH (SIH_MASS 1.0 -> 1.3 kg mid-hover,
set by PARAM_SET on PX4's GCS link), flown by the L1 law, by the nonadaptive backstepping law and by PX4's own
position controller on the same flight plan (tests/px4_sitl/payload_step.py, one PX4 boot per flight).

What must hold: L1's peak error after the step is at most 0.4x PX4's own and at most 0.3x the nonadaptive
law's; from 3 s after the step its RMS (to 8 s) is back within 1.5x its RMS over the 5 s before. The figures go to
build/px4_sitl/payload-<controller>/result.json and are printed; ``bench/plot_payload_step.py`` draws them.

The last test here is not a PX4 test: it checks the figures' arithmetic on a made-up series (it runs in CI).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import RESULTS, Px4Sitl, run_in_sitl
from .payload_step import step_figures

SCRIPT = Path(__file__).with_name("payload_step.py")
_CACHE: dict[str, dict] = {}


def flight(px4_sitl: Px4Sitl, controller: str) -> dict:
    if controller in _CACHE:
        return _CACHE[controller]
    out = RESULTS / f"payload-{controller}"
    res = run_in_sitl(px4_sitl, out, [sys.executable, str(SCRIPT), controller, "--out", str(out)], timeout_s=420.0)
    f = res.get("figures") or {}

    def cm(k: str) -> str:
        v = f.get(k)
        return f"{100 * v:.1f}" if isinstance(v, float) else "-"

    print(f"\npayload-{controller}: rc {res.get('rc')}, errors {res['errors']}, RMS before {cm('pre_rms_m')} cm, "
          f"peak {cm('peak_m')} cm at {f.get('t_peak_s')} s, RMS 3-8 s after {cm('late_rms_m')} cm, "
          f"recovered at {f.get('recovery_s')} s, echo after {_echo_s(res)} s, summary {res.get('summary')}")
    _CACHE[controller] = res
    return res


def _echo_s(res: dict) -> float | None:
    a, b = res.get("t_step_s"), res.get("t_echo_s")
    return round(b - a, 3) if isinstance(a, float) and isinstance(b, float) else None


@pytest.mark.px4_sitl
@pytest.mark.parametrize("controller", ["l1", "backstepping", "px4"])
def test_each_flies_the_step(px4_sitl, controller):
    res = flight(px4_sitl, controller)
    assert res["errors"] == [] and res["rc"] == 0, res["errors"]
    assert _echo_s(res) is not None and _echo_s(res) <= 0.5, res  # SIH_MASS applied at once, echoed at once
    assert res["figures"]["peak_m"] is not None


@pytest.mark.px4_sitl
def test_l1_peak_against_px4_and_the_nonadaptive_law(px4_sitl):
    peaks = {c: flight(px4_sitl, c)["figures"]["peak_m"] for c in ("l1", "backstepping", "px4")}
    assert peaks["l1"] <= 0.4 * peaks["px4"], peaks
    assert peaks["l1"] <= 0.3 * peaks["backstepping"], peaks


@pytest.mark.px4_sitl
def test_l1_back_within_1_5x_its_rms_within_3_s(px4_sitl):
    """From 3 s after the step (to 8 s), L1's RMS is at most 1.5x its RMS over the 5 s before. The stricter
    figure, when every trailing 1-s RMS stays under that bound, is printed (``recovery_s``), not asserted: the
    hover's own 1-s RMS wanders by 2x with EKF2 on SIH (2.3-5.1 cm in half-second windows before the step)."""
    f = flight(px4_sitl, "l1")["figures"]
    assert f["late_rms_m"] is not None and f["late_rms_m"] <= 1.5 * f["pre_rms_m"], f


def test_step_figures_on_a_made_up_series():
    t = np.arange(0.0, 20.0, 0.01)
    t_step = 10.0
    # 2 cm of noise-free error before; a 30 cm bump peaking 0.5 s after the step, decaying with 0.4 s
    e = 0.02 + np.where(t >= t_step, 0.3 * np.exp(-((t - t_step - 0.5) ** 2) / 0.08), 0.0)
    f = step_figures(t, e, t_step)
    assert f["pre_rms_m"] == pytest.approx(0.02, abs=1e-9)
    assert f["peak_m"] == pytest.approx(0.32, abs=1e-3)
    assert f["t_peak_s"] == pytest.approx(0.5, abs=0.011)
    assert f["late_rms_m"] == pytest.approx(0.02, abs=1e-6)
    # the trailing 1-s RMS falls under 3 cm once the bump has left its window: about 1.5 s after the step
    assert 1.3 < f["recovery_s"] < 2.0, f
    # an error that never comes back has no recovery time
    f2 = step_figures(t, np.where(t >= t_step, 0.2, 0.02), t_step)
    assert f2["recovery_s"] is None and f2["late_rms_m"] == pytest.approx(0.2)
    # no samples before the step: no figures
    assert step_figures(t[t >= t_step], e[t >= t_step], t_step)["peak_m"] is None
