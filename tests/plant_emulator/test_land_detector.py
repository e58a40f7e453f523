"""land_detector: PX4's multicopter land detector and the landed state (plant_emulator.land_detector)."""

from __future__ import annotations

from plant_emulator.px4 import (
    LANDED_IN_AIR,
    LANDED_ON_GROUND,
)

from .conftest import (
    ACC,
    ARM,
    RATES_ONLY,
    TMP,
    armed_offboard,
)

# --------------------------------------------------------------------------------------------------
# Land detection
# --------------------------------------------------------------------------------------------------


def test_land_detection_delay_after_thrust_cut(harness) -> None:
    h = harness()
    armed_offboard(h)
    h.run(0.5, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.3))  # on the ground, not enough to lift
    assert h.px4.landed_state == LANDED_IN_AIR  # PX4's land detector: thrust above "low" -> not landed
    assert h.command(ARM, 0) == TMP
    t_cut = h.t
    while h.px4.landed_state != LANDED_ON_GROUND and h.t < t_cut + 5:
        h.run(0.02, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.0))
    delay = h.t - t_cut
    assert 0.8 <= delay <= 1.6
    assert h.command(ARM, 0) == ACC
